"""``rpdstore import`` and ``rpdstore export``: legacy files in and out of the store."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors, fail
from rpdstore.cli._options import (
    DbOption,
    FormatChoice,
    MaxCellsOption,
    MaxRecordsOption,
    MaxSizeOption,
    MaxValueOption,
    OnConflictChoice,
)
from rpdstore.cli._output import ActorOption, MessageOption, emit_text
from rpdstore.errors import RpdstoreError

if TYPE_CHECKING:
    from rpdstore.pipeline import OnConflict


def import_(
    ctx: typer.Context,
    paths: Annotated[
        list[Path],
        # readable=False: an unreadable file is that file's one-line error, and
        # the other files are still imported (Typer would stop the whole run).
        typer.Argument(help="Legacy files (XML, binary or gzip) and folders.", readable=False),
    ],
    glob: Annotated[
        str, typer.Option("--glob", help="In folders, import the files matching this pattern.")
    ] = "*",
    on_conflict: Annotated[
        OnConflictChoice,
        typer.Option("--on-conflict", help="A robot already in the store (or in an earlier file)."),
    ] = "error",
    replace: Annotated[
        bool, typer.Option("--replace", help="Same as --on-conflict replace.")
    ] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Re-import files whose content is unchanged.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")] = False,
    dry_run: Annotated[
        bool,
        typer.Option("--dry-run", help="Print what each file would change; write nothing."),
    ] = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    max_size: MaxSizeOption = None,
    max_records: MaxRecordsOption = None,
    max_cells: MaxCellsOption = None,
    max_value: MaxValueOption = None,
    db: DbOption = None,
) -> None:
    """Import legacy RPD files and folders (recursively), each file in one transaction.

    A file that fails changes nothing and the others are still imported; the run
    ends with a summary and exits 1 if any file failed.  A robot already in the
    store is an error naming both files unless --on-conflict skip|replace.  A file
    whose content is what was last imported from it is reported unchanged.  Each
    file imported is one changeset in the history and is linked for 'rpdstore sync'.
    A file past an input limit (--max-size, --max-records, --max-cells,
    --max-value) fails with the limit named.

    Example: rpdstore import fleet/ --glob '*.db' --on-conflict replace
    """
    from rpdstore.cli._progress import ImportReporter

    policy: OnConflictChoice = "replace" if replace else on_conflict
    if dry_run:
        _dry_run(ctx, paths, glob, policy)
        return
    with cli_errors(), store_of(ctx) as store:
        with ImportReporter(paths, glob, quiet=quiet) as reporter:
            result = store.import_paths(
                paths,
                pattern=glob,
                on_conflict=policy,
                force=force,
                progress=reporter.file_done,
                actor=actor,
                message=message,
            )
        if not quiet and len(result.results) > 1:
            reporter.summary(result)
    if result.failed:
        raise typer.Exit(1)


def _dry_run(ctx: typer.Context, paths: list[Path], glob: str, policy: OnConflict) -> None:
    """``import --dry-run``: the diff of each file against the store; exit 3 if any differs.

    Under the same ``--on-conflict`` policy as the import: a conflict is the
    same one-line error the import would give.
    """
    from rpdstore.bulk import expand

    differs = failed = False
    files = list(expand(paths, glob))
    if not files:
        raise fail(f"no files to import (pattern {glob!r})")
    with cli_errors(), store_of(ctx) as store:
        for path in files:
            try:
                preview = store.preview_import(path, on_conflict=policy)
            except RpdstoreError as e:
                typer.echo(f"error: {e}", err=True)
                failed = True
                continue
            differs = differs or not preview.equal
            emit_text("\n".join(preview.lines()))
    if failed:
        raise typer.Exit(1)
    if differs:
        raise typer.Exit(3)


def export(
    ctx: typer.Context,
    out: Annotated[
        Path | None, typer.Argument(help="The legacy file to write (not with --per-robot).")
    ] = None,
    fmt: Annotated[
        FormatChoice | None,
        typer.Option(
            "--format",
            "-f",
            help="The legacy format to write.",
            show_default="from the name: .gz gzip, .bin binary, else xml",
        ),
    ] = None,
    robot: Annotated[
        list[str] | None, typer.Option("--robot", "-r", help="Export only this robot (repeatable).")
    ] = None,
    select: Annotated[
        str | None, typer.Option("--select", help="Write this robot as selected_RPD.")
    ] = None,
    per_robot: Annotated[
        Path | None,
        typer.Option(
            "--per-robot",
            help="Write one file per robot into this folder, each selecting its robot.",
        ),
    ] = None,
    at: Annotated[
        int | None,
        typer.Option("--at", help="Write the store as it was right after this changeset."),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Overwrite a file linked for sync (its link follows the export); with "
            "--per-robot, overwrite linked files edited since their last sync.",
        ),
    ] = False,
    db: DbOption = None,
) -> None:
    """Write the store (or some robots) as a legacy file that MRPT reads.

    The file is written to a temporary name and renamed, so a failed export never
    leaves a half-written file.  With --per-robot DIR, each robot gets its own
    deployment file (safe names derived from the robot names; unchanged files are
    not rewritten), all or nothing: every file is checked and written to a
    temporary name first, then all are renamed, so a failed run changes no file.
    A file linked for 'rpdstore sync' (one imported or synced) is refused unless
    --force, which overwrites it and moves its link to what was exported: sync
    then takes the file as the store's, not as edits made to it.

    Example: rpdstore export roboticPlatformDescriptors.db --robot Picasso --select Picasso
    """
    if (out is None) == (per_robot is None):
        raise fail("give either OUT or --per-robot DIR", 2)
    if per_robot is not None and at is not None:
        raise fail("--at does not go with --per-robot: deployment files are of the store now", 2)
    if per_robot is not None and select is not None:
        raise fail("--select does not go with --per-robot: each file selects its own robot", 2)
    with cli_errors(), store_of(ctx) as store:
        if per_robot is not None:
            files = store.export_per_robot(per_robot, fmt=fmt, robots=robot, force=force)
            written = sum(1 for f in files if f.written)
            together = " (all or nothing)" if written else ""
            typer.echo(
                f"{per_robot}: {len(files)} robot files, {written} written{together}, "
                f"{len(files) - written} unchanged"
            )
            return
        assert out is not None
        fmt_written = store.export_file(
            out, fmt=fmt, robots=robot, select=select, at=at, force=force
        )
        typer.echo(f"{out}: wrote {fmt_written}")
