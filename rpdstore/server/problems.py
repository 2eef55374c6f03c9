"""How the server answers an error: its status, and one shape for every error body."""

from __future__ import annotations

from rpdstore.errors import (
    ConflictError,
    NotFoundError,
    RpdstoreError,
    ShapeError,
    StaleError,
    StoreError,
)


def status_of(e: RpdstoreError) -> int:
    """The HTTP status of an error rpdstore raised on purpose."""
    if isinstance(e, StaleError):
        return 412
    if isinstance(e, NotFoundError):
        return 404
    if isinstance(e, ConflictError):
        return 409
    if isinstance(e, ShapeError):
        return 422
    if isinstance(e, StoreError):
        return 503
    return 400  # UsageError, EditError, InputError...
