"""Output flags and formats, defined once: ``--json``, and a rich table by default."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Annotated, Any

import typer

JsonFlag = Annotated[bool, typer.Option("--json", help="Print JSON instead of text.")]
RobotOption = Annotated[
    str | None,
    typer.Option("--robot", "-r", help="Answer for this robot instead of the selected one."),
]


ActorOption = Annotated[
    str | None,
    typer.Option("--actor", help="Who makes this change, for the history.", show_default="OS user"),
]
MessageOption = Annotated[
    str | None, typer.Option("--message", "-m", help="Why: recorded with the changeset.")
]
RobotsOption = Annotated[
    list[str] | None,
    typer.Option("--robot", "-r", help="A robot to change (repeatable; globs like 'AGV-*')."),
]
AllFlag = Annotated[bool, typer.Option("--all", help="Change every robot in the store.")]
WithModuleOption = Annotated[
    str | None,
    typer.Option("--with-module", help="Of those, only robots with this module (e.g. HAD_GPS)."),
]


def emit_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, ensure_ascii=False, indent=2) + "\n")


def emit_text(text: str) -> None:
    """A value exactly as stored, plus a newline if it has none."""
    sys.stdout.write(text if text.endswith("\n") else text + "\n")


def emit_table(
    columns: Sequence[str], rows: Sequence[Sequence[Any]], title: str | None = None
) -> None:
    # rich loads here, not with the CLI: a command that prints a line needs none of it.
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    # Text, not markup: data such as "[gps]" would otherwise be read as a style tag.
    table = Table(title=None if title is None else Text(title))
    for c in columns:
        table.add_column(Text(c))
    for row in rows:
        table.add_row(*(Text(str(v)) for v in row))
    Console(soft_wrap=True).print(table)
