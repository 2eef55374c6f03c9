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
from typing import Annotated, Literal

import typer

from rpdstore.cli._context import Options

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


def check_picture(value: Path | None) -> Path | None:
    """An option's callback for a picture to draw: another suffix is a usage error (exit 2),
    found before anything runs or is drawn."""
    if value is not None and value.suffix.lower() not in PICTURE_SUFFIXES:
        what = f"suffix {value.suffix!r}" if value.suffix else "no suffix"
        raise typer.BadParameter(f"{value}: {what}; name the picture .png or .svg")
    return value
