"""The RPD_Server services on the command line."""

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
    RobotOption,
    emit_json,
    emit_table,
    emit_text,
)
from rpdstore.errors import NotFoundError
from rpdstore.query import normal_alias
from rpdstore.store import Store


def _answering(store: Store, robot: str | None) -> str:
    """The robot a service answered for: the one asked, else the selected one."""
    return robot if robot is not None else store.robot_name()


def robots(ctx: typer.Context, json: JsonFlag = False, db: DbOption = None) -> None:
    """List the robots in RPD_list order; the selected one is marked.

    Example: rpdstore robots --json
    """
    with cli_errors(), store_of(ctx) as store:
        names = store.robots()
        if json:
            emit_json(names)
            return
        try:
            selected: str | None = store.robot_name()
        except NotFoundError:  # no selection is fine for a listing
            selected = None
        emit_table(["robot", "selected"], [(n, "*" if n == selected else "") for n in names])


def selected(ctx: typer.Context, json: JsonFlag = False, db: DbOption = None) -> None:
    """Print the selected robot (RPD_Server's getRobotName).

    Example: rpdstore selected
    """
    with cli_errors(), store_of(ctx) as store:
        name = store.robot_name()
        emit_json({"robot": name}) if json else emit_text(name)


def select(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="A robot in the store.")],
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Make NAME the selected robot (written as selected_RPD on export); one changeset.

    Example: rpdstore select Picasso
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.select(name, actor=actor, message=message)
        suffix = f" (changeset {done.changeset})" if done.changeset is not None else ""
        typer.echo(f"selected {name}{suffix}")


def param(
    ctx: typer.Context,
    name: Annotated[
        str, typer.Argument(help="A global parameter, robot_name or MODULE:num_alias.")
    ],
    robot: RobotOption = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """Print a global parameter of the robot (RPD_Server's getParam).

    Example: rpdstore param shape_2D --robot Picasso
    """
    with cli_errors(), store_of(ctx) as store:
        value = store.get_param(name, robot)
        if json:
            emit_json(
                {
                    "robot": _answering(store, robot),
                    "name": name,
                    "value": value,
                }
            )
        else:
            emit_text(value)


def settings(
    ctx: typer.Context,
    module: Annotated[str, typer.Argument(help="A module, e.g. HAD_GPS.")],
    alias: Annotated[str, typer.Argument(help="The alias (blank means 0).")] = "",
    robot: RobotOption = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """Print the settings block of a module and alias (RPD_Server's getSettingsForModule).

    Example: rpdstore settings HAD_SONAR 1 --robot Sancho
    """
    with cli_errors(), store_of(ctx) as store:
        config = store.settings_for_module(module, alias, robot)
        if json:
            emit_json(
                {
                    "robot": _answering(store, robot),
                    "module": module,
                    "alias": normal_alias(alias),
                    "config": config,
                }
            )
        else:
            emit_text(config)


def settings_get(
    ctx: typer.Context,
    module: Annotated[str, typer.Argument(help="A module, e.g. HAD_GPS.")],
    alias: Annotated[str, typer.Argument(help="The alias (blank means 0).")],
    key: Annotated[str, typer.Argument(help="A key of the settings block (any case).")],
    section: Annotated[
        str | None,
        typer.Option("--section", "-s", help="The key's section; needed if several hold it."),
    ] = None,
    robot: RobotOption = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """Print one key of a settings block, read as MRPT's CConfigFile reads it.

    Example: rpdstore settings get HAD_GPS 0 baud_rate --robot Picasso
    """
    with cli_errors(), store_of(ctx) as store:
        e = store.setting(module, alias, key, section, robot)
        if json:
            emit_json(
                {
                    "robot": _answering(store, robot),
                    "module": module,
                    "alias": normal_alias(alias),
                    "section": e.section,
                    "key": e.key,
                    "value": e.value,
                    "number": e.number,
                    "line": e.line,
                }
            )
        else:
            emit_text(e.value)


def aliases(
    ctx: typer.Context,
    module: Annotated[str, typer.Argument(help="A module, e.g. HAD_SONAR.")],
    robot: RobotOption = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """Print how many aliases (settings tables) a module has (MODULE:num_alias).

    Example: rpdstore aliases HAD_SONAR --robot Sancho
    """
    with cli_errors(), store_of(ctx) as store:
        names = store.aliases(module, robot)
        if json:
            emit_json(
                {
                    "robot": _answering(store, robot),
                    "module": module,
                    "num_alias": len(names),
                    "aliases": names,
                }
            )
        else:
            emit_text(str(len(names)))


def shape(
    ctx: typer.Context, robot: RobotOption = None, json: JsonFlag = False, db: DbOption = None
) -> None:
    """Print the robot's 2D footprint polygon (from shape_2D).

    Example: rpdstore shape --json
    """
    with cli_errors(), store_of(ctx) as store:
        s = store.shape_2d(robot)
        who = _answering(store, robot)
        if json:
            emit_json({"robot": who, "x": list(s.x), "y": list(s.y)})
        else:
            emit_table(
                ["vertex", "x", "y"],
                [(i, x, y) for i, (x, y) in enumerate(zip(s.x, s.y, strict=True))],
                title=f"{who}: shape_2D",
            )
