"""``rpdstore diff``: what differs between legacy files and the store."""

from __future__ import annotations

from typing import Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors
from rpdstore.cli._options import (
    DbOption,
    MaxCellsOption,
    MaxRecordsOption,
    MaxSizeOption,
    MaxValueOption,
)
from rpdstore.cli._output import JsonFlag, emit_json, emit_text


def diff(
    ctx: typer.Context,
    a: Annotated[
        str, typer.Argument(help="A legacy file, store, store:ROBOT, @CHANGESET or profile:NAME.")
    ],
    b: Annotated[str, typer.Argument(help="The other side, the same kinds.")],
    json: JsonFlag = False,
    max_size: MaxSizeOption = None,
    max_records: MaxRecordsOption = None,
    max_cells: MaxCellsOption = None,
    max_value: MaxValueOption = None,
    db: DbOption = None,
) -> None:
    """Show what changes from A to B, robot by robot; exit 0 if equal, 3 if not.

    Parameters and settings tables added, removed and changed (settings text as a
    unified diff), verbatim tables, and the selection.

    profile:NAME against store:ROBOT is what the robot's profiles alone give it (its
    chain merged up to and including NAME, without its own values): the diff is
    exactly what ROBOT overrides or adds over that profile.  Against anything else
    it is NAME's layer alone, as one robot.

    Example: rpdstore diff store roboticPlatformDescriptors.db

    Example: rpdstore diff store:Scout2 profile:model/PatrolBot
    """
    with cli_errors(), store_of(ctx) as store:
        result = store.diff(a, b)
        if json:
            emit_json(result.to_json())
        else:
            emit_text("\n".join(result.lines()))
    if not result.equal:
        raise typer.Exit(3)
