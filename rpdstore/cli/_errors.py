"""The CLI's error boundary: our errors become one line on stderr and exit 1 (2: usage)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import typer

from rpdstore.errors import RpdstoreError, UsageError


def fail(message: str, code: int = 1) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


@contextmanager
def cli_errors() -> Iterator[None]:
    """Put inside each command (Typer's CliRunner bypasses a wrapper around the app).

    Only rpdstore's own errors are caught: anything else is a bug and keeps its
    traceback.
    """
    try:
        yield
    except UsageError as e:  # asked wrongly (exit 2, like a bad option)
        raise fail(str(e), 2) from None
    except RpdstoreError as e:
        raise fail(str(e)) from None
