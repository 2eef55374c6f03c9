"""The ``rpdstore`` command: a thin layer over the library (one Typer sub-app per file).

The root holds the global options; its sub-commands live in the modules
named by ``rpdstore.cli._lazy.COMMANDS``.
"""

from __future__ import annotations

import sys
from typing import Annotated, TextIO, cast

import typer

from rpdstore.cli._context import Options
from rpdstore.cli._errors import stop_on_sigterm
from rpdstore.cli._lazy import LazyGroup
from rpdstore.cli._pipe import ReaderMayLeave

# The sub-commands are listed in rpdstore.cli._lazy.COMMANDS and built when used;
# help is plain text (Click's), which prints in a fraction of rich's time.
app = typer.Typer(
    name="rpdstore",
    cls=LazyGroup,
    rich_markup_mode=None,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help="A configuration store for robot fleets' RPD descriptors (MRPT CSimpleDatabase).",
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"rpdstore {version('rpdstore')}")
        raise typer.Exit()


@app.callback()
def _global(
    ctx: typer.Context,
    db_: Annotated[
        str | None,
        typer.Option(
            "--db",
            envvar="RPDSTORE_DB",
            help="Store: a SQLite path or a SQLAlchemy URL (also after the command).",
            # As text, not in the help: rich reads "[default: ...]" there as markup.
            show_default="./rpdstore.sqlite",
        ),
    ] = None,
    wait: Annotated[
        float, typer.Option("--wait", help="Seconds to wait for another writer before 'busy'.")
    ] = 5.0,
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print rpdstore's version and exit."
        ),
    ] = False,
) -> None:
    ctx.obj = Options(db=db_, wait=wait)


def main() -> None:
    stop_on_sigterm()  # SIGTERM ends a command as Ctrl-C does: one line, exit 143
    if sys.stdout is not None:  # rpdstore robots | head -1: no broken pipe, the command's exit
        sys.stdout = cast(TextIO, ReaderMayLeave(sys.stdout))
    app()
