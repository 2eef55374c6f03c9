"""``rpdstore history``, ``show`` and ``revert``: the store's changesets."""

from __future__ import annotations

from typing import Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors
from rpdstore.cli._options import DbOption
from rpdstore.cli._output import (
    ActorOption,
    JsonFlag,
    MessageOption,
    emit_json,
    emit_table,
    emit_text,
)

Changeset = Annotated[int, typer.Argument(help="A changeset number (see 'rpdstore history').")]


def history(
    ctx: typer.Context,
    robot: Annotated[
        str | None, typer.Option("--robot", "-r", help="Only changesets touching this robot.")
    ] = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """List the changesets, newest first: when, who, what command, why, how much.

    Every write is one: an import (with the file it came from), sync, edit,
    revert or selection.

    Example: rpdstore history --robot Picasso
    """
    with cli_errors(), store_of(ctx) as store:
        found = store.history(robot)
        if json:
            emit_json([c.to_json() for c in found])
            return
        emit_table(
            ["changeset", "time (UTC)", "actor", "command", "robots", "message"],
            [
                (
                    c.id,
                    c.created_at.strftime("%Y-%m-%d %H:%M:%S"),
                    c.actor,
                    c.command,
                    c.robots,
                    c.message,
                )
                for c in found
            ],
        )


def show(
    ctx: typer.Context, changeset: Changeset, json: JsonFlag = False, db: DbOption = None
) -> None:
    """Show one changeset: its details and exactly what it changed (before -> after).

    Example: rpdstore show 3
    """
    with cli_errors(), store_of(ctx) as store:
        shown = store.show(changeset)
        if json:
            emit_json({**shown.info.to_json(), "changes": shown.diff.to_json()})
            return
        i = shown.info
        lines = [
            f"changeset {i.id}  {i.created_at.isoformat()}  by {i.actor}  ({i.command})",
            f"    {i.message}",
        ]
        if i.source:
            lines.append(f"    from {i.source}")
        if i.reverts is not None:
            lines.append(f"    reverts changeset {i.reverts}")
        emit_text("\n".join([*lines, *shown.diff.lines()]))


def revert(
    ctx: typer.Context,
    changeset: Changeset,
    force: Annotated[
        bool,
        typer.Option("--force", help="Revert even where later changes touched the same rows."),
    ] = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Undo a changeset, as a new changeset.

    Refused, naming the rows, if a later changeset changed the same rows
    (parameters, settings tables, opaque tables) differently, unless --force.

    Example: rpdstore revert 7 -m "wrong baud rate"
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.revert(changeset, force=force, actor=actor, message=message)
        if done.changeset is None:
            typer.echo(f"changeset {changeset}: nothing left to revert")
        else:
            typer.echo(
                f"changeset {done.changeset} reverts changeset {changeset} "
                f"({len(done.robots)} robot{'s' if len(done.robots) != 1 else ''})"
            )
