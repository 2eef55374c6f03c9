"""``rpdstore import`` and ``rpdstore export``: legacy files in and out of the store."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors
from rpdstore.errors import RpdstoreError


def import_(
    ctx: typer.Context,
    files: Annotated[list[Path], typer.Argument(help="Legacy files (XML, binary or gzip).")],
    replace: Annotated[
        bool, typer.Option("--replace", help="Replace robots (and tables) already in the store.")
    ] = False,
) -> None:
    """Import legacy RPD files into the store, each file in one transaction.

    A robot already in the store is an error unless --replace, which replaces that
    robot whole.  A file that fails changes nothing; the others are still imported.

    Example: rpdstore import roboticPlatformDescriptors.db
    """
    failed = 0
    with cli_errors(), store_of(ctx) as store:
        for f in files:
            try:
                summary = store.import_file(f, replace=replace)
            except RpdstoreError as e:
                typer.echo(f"error: {e}", err=True)
                failed += 1
                continue
            typer.echo(str(summary))
            for w in summary.warnings:
                typer.echo(f"warning: {f}: {w}", err=True)
    if failed:
        raise typer.Exit(1)


def export(
    ctx: typer.Context,
    out: Annotated[Path, typer.Argument(help="The legacy file to write.")],
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format", "-f", help="xml, binary or gzip (default: from the name, else xml)."
        ),
    ] = None,
    robot: Annotated[
        list[str] | None, typer.Option("--robot", "-r", help="Export only this robot (repeatable).")
    ] = None,
    select: Annotated[
        str | None, typer.Option("--select", help="Write this robot as selected_RPD.")
    ] = None,
) -> None:
    """Write the store (or some robots) as a legacy file that MRPT reads.

    The file is written to a temporary name and renamed, so a failed export never
    leaves a half-written file.

    Example: rpdstore export roboticPlatformDescriptors.db --robot Picasso --select Picasso
    """
    with cli_errors(), store_of(ctx) as store:
        written = store.export_file(out, fmt=fmt, robots=robot, select=select)
        typer.echo(f"{out}: wrote {written}")
