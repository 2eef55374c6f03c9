"""``rpdstore sync``: keep linked legacy files and the store in step, both ways."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors
from rpdstore.cli._options import (
    DbOption,
    MaxCellsOption,
    MaxRecordsOption,
    MaxSizeOption,
    MaxValueOption,
    OnConflictChoice,
    PreferChoice,
)
from rpdstore.cli._output import ActorOption, JsonFlag, MessageOption, emit_json, emit_text

if TYPE_CHECKING:
    from rpdstore.sync import FileSync


def _json(f: FileSync) -> dict[str, object]:
    return {
        "path": f.path,
        "status": f.status,
        "changeset": f.changeset,
        "error": f.error or None,
        "conflicts": [
            {"robot": c.robot, "item": c.item, "base": c.base, "store": c.ours, "file": c.theirs}
            for c in f.conflicts
        ],
        "to_store": None if f.to_store is None else f.to_store.to_json(),
        "to_file": None if f.to_file is None else f.to_file.to_json(),
        "notes": list(f.notes),
        "removes_from_store": list(f.removes_from_store),
        "removes_from_file": list(f.removes_from_file),
    }


def sync(
    ctx: typer.Context,
    paths: Annotated[
        list[Path] | None,
        typer.Argument(
            help="Legacy files and folders.", show_default="every linked file", readable=False
        ),
    ] = None,
    glob: Annotated[
        str, typer.Option("--glob", help="In folders, sync the files matching this pattern.")
    ] = "*",
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the plan; write nothing.")
    ] = False,
    prefer: Annotated[
        PreferChoice | None,
        typer.Option("--prefer", help="Settle conflicts: this side wins."),
    ] = None,
    on_conflict: Annotated[
        OnConflictChoice,
        typer.Option("--on-conflict", help="For files not linked yet (imported first)."),
    ] = "error",
    force: Annotated[
        bool,
        typer.Option("--force", help="Also remove robots from the store or from files."),
    ] = False,
    json: JsonFlag = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    max_size: MaxSizeOption = None,
    max_records: MaxRecordsOption = None,
    max_cells: MaxCellsOption = None,
    max_value: MaxValueOption = None,
    db: DbOption = None,
) -> None:
    """Two-way sync of linked legacy files with the store.

    Importing a file links it.  For each linked file: only the file changed ->
    the store takes its changes; only the store changed -> the file is rewritten
    atomically; both -> merged item by item (parameter, settings table, opaque
    table).  The same item changed differently on both sides is a conflict: the
    file and the store are left as they were for that file, and the run exits 3
    listing base, store and file values, unless --prefer store|file.  A file not
    linked yet is imported and linked.  A file whose sync would remove robots
    (gone from the file: from the store; gone from the store: from the file)
    fails, naming them, unless --force; --dry-run shows the plan and says so.
    Exit 1 if a file failed.

    Example: rpdstore sync deploy/ --dry-run
    """

    def report(f: FileSync) -> None:
        if json:
            return
        if f.status == "failed":
            typer.echo(f"error: {f.error}", err=True)
        elif f.status != "unchanged" or dry_run:
            emit_text("\n".join(f.lines(dry_run)))

    with cli_errors(), store_of(ctx) as store:
        result = store.sync(
            paths or [],
            pattern=glob,
            dry_run=dry_run,
            prefer=prefer,
            on_conflict=on_conflict,
            actor=actor,
            message=message,
            progress=report,
            force=force,
        )
    if json:
        emit_json([_json(f) for f in result.files])
    else:
        counts = result.counts()
        emit_text(
            f"{len(result.files)} files: "
            + ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))
        )
    if result.conflicts:
        raise typer.Exit(3)
    if result.failed:
        raise typer.Exit(1)
