"""The ``rpdstore`` command: a thin layer over the library (one Typer sub-app per file)."""

from __future__ import annotations

import sys
from typing import Annotated, TextIO, cast

import typer

from rpdstore.cli import (
    compare,
    db,
    devices,
    edit,
    history,
    legacy,
    reports,
    serve,
    services,
    sync,
    transfer,
)
from rpdstore.cli._context import Options
from rpdstore.cli._errors import stop_on_sigterm
from rpdstore.cli._pipe import ReaderMayLeave

app = typer.Typer(
    name="rpdstore",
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


app.add_typer(db.app, name="db")
app.add_typer(legacy.app, name="legacy")
app.command("import")(transfer.import_)
app.command("export")(transfer.export)
app.command("diff")(compare.diff)
app.command("sync")(sync.sync)
app.add_typer(edit.robot_app, name="robot")
app.add_typer(edit.param_app, name="param")
app.add_typer(edit.settings_app, name="settings")
app.add_typer(reports.app, name="report")
app.command("sql")(reports.sql)
app.command("plot")(reports.plot)
app.command("serve")(serve.serve)
for _cmd in (
    services.robots,
    services.selected,
    services.select,
    services.aliases,
    services.shape,
    devices.devices,
    devices.pose,
    history.history,
    history.show,
    history.revert,
):
    app.command()(_cmd)


def main() -> None:
    stop_on_sigterm()  # SIGTERM ends a command as Ctrl-C does: one line, exit 143
    if sys.stdout is not None:  # rpdstore robots | head -1: no broken pipe, the command's exit
        sys.stdout = cast(TextIO, ReaderMayLeave(sys.stdout))
    app()
