"""Options shared by many commands, defined once: ``--db`` after the command, and the
choices options take.

Choices are ``Literal`` types, so that Typer lists them in ``--help`` and a value
outside them is a usage error (exit 2) before anything runs.  They repeat the
library's own (``pipeline.ON_CONFLICT``, ``pipeline.Format``, ``sync.Side``),
which this module does not import, so that ``--help`` stays light; a test keeps
them equal.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import click
import typer

from rpdstore.cli._context import Options
from rpdstore.importers.csimpledb import limits

OnConflictChoice = Literal["error", "skip", "replace"]
FormatChoice = Literal["xml", "binary", "gzip"]
PreferChoice = Literal["store", "file"]

#: The pictures ``plot`` and ``report run --chart`` draw, by suffix (``rpdstore.plot``).
PICTURE_SUFFIXES = (".png", ".svg")


def _db_here(ctx: typer.Context, value: str | None) -> None:
    # Parsed after the global options (and their callback): this value wins.
    if value is not None:
        root = ctx.find_root()
        if not isinstance(root.obj, Options):
            root.obj = Options()
        root.obj.db = value


DbOption = Annotated[
    str | None,
    typer.Option(
        "--db",
        callback=_db_here,
        expose_value=False,
        help="The store, as the global --db (rpdstore --db STORE COMMAND), which it overrides.",
    ),
]


def _limit(ctx: typer.Context, param: click.Parameter, value: int | None) -> None:
    # The limits of this command's reads, in force until the command ends (so a
    # second command run in the same process starts from the defaults again).
    if value is not None and param.name is not None:
        token = limits.lift(**{param.name: value})
        ctx.call_on_close(lambda: limits.reset(token))


def _limit_option(name: str, what: str, default: str) -> Any:
    return typer.Option(
        name,
        callback=_limit,
        expose_value=False,
        min=0,
        metavar="N",
        help=f"Refuse a legacy file holding more than N {what} (README: Input limits).",
        show_default=default,
    )


# The legacy-file limits (rpdstore.importers.csimpledb.limits), one option each,
# for every command that reads legacy files.  Their defaults are that module's.
MaxSizeOption = Annotated[
    int | None, _limit_option("--max-size", "bytes after decompression", "1 GiB")
]
MaxRecordsOption = Annotated[
    int | None, _limit_option("--max-records", "records in all", f"{limits.MAX_RECORDS:,}")
]
MaxCellsOption = Annotated[
    int | None,
    _limit_option("--max-cells", "cells (records x fields) in all", f"{limits.MAX_CELLS:,}"),
]
MaxValueOption = Annotated[
    int | None, _limit_option("--max-value", "bytes in one value or name", "64 MiB")
]


def check_picture(value: Path | None) -> Path | None:
    """An option's callback for a picture to draw: another suffix is a usage error (exit 2),
    found before anything runs or is drawn."""
    if value is not None and value.suffix.lower() not in PICTURE_SUFFIXES:
        what = f"suffix {value.suffix!r}" if value.suffix else "no suffix"
        raise typer.BadParameter(f"{value}: {what}; name the picture .png or .svg")
    return value
