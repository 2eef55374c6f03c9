"""The CLI's error boundary: our errors become one line on stderr and exit 1 (2: usage).

Ctrl-C and SIGTERM end a command with one line and exit 130 (SIGINT) or 143
(SIGTERM), the shells' 128 + signal number: every transaction in progress has
rolled back by then, and whatever had been committed stays.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

import typer

from rpdstore.errors import Interrupted, RpdstoreError, UsageError


def fail(message: str, code: int = 1) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C's KeyboardInterrupt would be, so the same cleanup runs."""


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


def stop_on_sigterm() -> None:
    """Make SIGTERM stop the command as Ctrl-C does (Python's default kills it unwound)."""
    signal.signal(signal.SIGTERM, _terminate)


def _interrupted(what: str, cause: BaseException | None) -> typer.Exit:
    typer.echo(f"interrupted: {what}", err=True)
    return typer.Exit(143 if isinstance(cause, Terminated) else 130)


@contextmanager
def cli_errors() -> Iterator[None]:
    """Put inside each command (Typer's CliRunner bypasses a wrapper around the app).

    Only rpdstore's own errors are caught: anything else is a bug and keeps its
    traceback.
    """
    try:
        yield
    except KeyboardInterrupt as e:
        # The step in progress rolled back with its transaction.
        raise _interrupted("stopped before the end; nothing half-done was kept", e) from None
    except Interrupted as e:  # a command that commits in steps says which are kept
        raise _interrupted(str(e), e.__cause__) from None
    except UsageError as e:  # asked wrongly (exit 2, like a bad option)
        raise fail(str(e), 2) from None
    except RpdstoreError as e:
        raise fail(str(e)) from None
