"""rpdstore: a normalised SQL store for robot fleets' RPD descriptors.

``import rpdstore`` is cheap: SQLAlchemy, Alembic and the legacy codec load
only when a call needs them (``benchmarks/bench_startup.py``).

>>> with rpdstore.open_store("fleet.sqlite") as store:   # doctest: +SKIP
...     store.import_file("roboticPlatformDescriptors.db")
...     store.settings_for_module("HAD_GPS")
"""

from rpdstore.errors import (
    ConflictError,
    ExportError,
    InputError,
    NotFoundError,
    OutputError,
    RpdstoreError,
    ShapeError,
    StoreError,
    StoreVersionError,
    UsageError,
)
from rpdstore.model import Shape2D
from rpdstore.store import Store, open_store

__all__ = [
    "ConflictError",
    "ExportError",
    "InputError",
    "NotFoundError",
    "OutputError",
    "RpdstoreError",
    "Shape2D",
    "ShapeError",
    "Store",
    "StoreError",
    "StoreVersionError",
    "UsageError",
    "open_store",
]
