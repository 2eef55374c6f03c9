"""The CLI's error boundary: our errors become one line on stderr and exit 1 (2: usage).

Ctrl-C and SIGTERM end a command with one line and exit 130 (SIGINT) or 143
(SIGTERM), the shells' 128 + signal number: every transaction in progress has
rolled back by then, and whatever had been committed stays.
"""

from __future__ import annotations

import signal
import threading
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


#: Set once SIGTERM arrived: the Terminated raised inside SQLite's progress
#: handler (rpdstore.db.direct.interruptible) comes back as a KeyboardInterrupt.
_sigterm = threading.Event()


def _terminate(signum: int, frame: FrameType | None) -> None:
    _sigterm.set()
    raise Terminated()


def stop_on_sigterm() -> None:
    """Make SIGTERM stop the command as Ctrl-C does (Python's default kills it unwound)."""
    signal.signal(signal.SIGTERM, _terminate)


def _interrupted(what: str, cause: BaseException | None) -> typer.Exit:
    typer.echo(f"interrupted: {what}", err=True)
    return typer.Exit(143 if isinstance(cause, Terminated) or _sigterm.is_set() else 130)


@contextmanager
def cli_errors() -> Iterator[None]:
    """Put inside each command (Typer's CliRunner bypasses a wrapper around the app).

    Only rpdstore's own errors are caught: anything else is a bug and keeps its
    traceback.
    """
    try:
        yield
    except Interrupted as e:  # a command that commits in steps says which are kept
        raise _interrupted(str(e), e.__cause__) from None
    except KeyboardInterrupt as e:
        # The step in progress rolled back with its transaction.
        raise _interrupted("stopped before the end; nothing half-done was kept", e) from None
    except UsageError as e:  # asked wrongly (exit 2, like a bad option)
        raise fail(str(e), 2) from None
    except RpdstoreError as e:
        raise fail(str(e)) from None
