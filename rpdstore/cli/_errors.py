"""The CLI's error boundary: our errors become one line on stderr and exit 1."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import typer

from rpdstore.errors import RpdstoreError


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
    except RpdstoreError as e:
        raise fail(str(e)) from None
