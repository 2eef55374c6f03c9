"""Editing from the command line: ``robot``, ``param`` and ``settings`` groups.

Each command is one changeset; bulk forms choose robots with ``--robot``
(repeatable, globs) or ``--all``, optionally only those ``--with-module``.
``param NAME`` and ``settings MODULE [ALIAS]`` still read (``param get``,
``settings show``), as RPD_Server's getParam and getSettingsForModule.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rpdstore.cli import profiles, services
from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors, fail
from rpdstore.cli._groups import with_default
from rpdstore.cli._options import DbOption
from rpdstore.cli._output import (
    ActorOption,
    AllFlag,
    MessageOption,
    RobotsOption,
    WithModuleOption,
)
from rpdstore.store import Edited

robot_app = typer.Typer(no_args_is_help=True, help="Add, remove, rename and copy robots.")
param_app = typer.Typer(
    cls=with_default("get"),
    help="Read (param NAME) and edit global parameters.",
)
settings_app = typer.Typer(
    cls=with_default("show"),
    help="Read (settings MODULE [ALIAS]) and edit settings tables.",
)

robot_app.command("profiles")(profiles.robot_profiles)
param_app.command("get")(services.param)
settings_app.command("show")(services.settings)
settings_app.command("get")(services.settings_get)

Name = Annotated[str, typer.Argument(help="A robot name.")]
Module = Annotated[str, typer.Argument(help="A module, e.g. HAD_GPS.")]
Alias = Annotated[str, typer.Argument(help="The alias: a non-negative integer, e.g. 0.")]
NamedAlias = Annotated[
    bool, typer.Option("--allow-named-alias", help="Allow an alias that is not an integer.")
]


def _report(done: Edited) -> None:
    typer.echo(str(done))


# -- robots -----------------------------------------------------------------------------


@robot_app.command("add")
def robot_add(
    ctx: typer.Context,
    name: Name,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Add a robot with no parameters or settings yet.

    Example: rpdstore robot add AGV-07
    """
    with cli_errors(), store_of(ctx) as store:
        _report(store.add_robot(name, actor=actor, message=message))


@robot_app.command("remove")
def robot_remove(
    ctx: typer.Context,
    names: Annotated[list[str] | None, typer.Argument(help="Robots (globs allowed).")] = None,
    all_robots: AllFlag = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Remove robots with their parameters, settings and tables (revertable).

    Example: rpdstore robot remove 'AGV-0*'
    """
    with cli_errors(), store_of(ctx) as store:
        _report(
            store.remove_robots(names or [], all_robots=all_robots, actor=actor, message=message)
        )


@robot_app.command("rename")
def robot_rename(
    ctx: typer.Context,
    old: Name,
    new: Annotated[str, typer.Argument(help="The new name.")],
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Rename a robot; its tables, selection and provenance follow.

    Example: rpdstore robot rename Sancho Sancho-2
    """
    with cli_errors(), store_of(ctx) as store:
        _report(store.rename_robot(old, new, actor=actor, message=message))


@robot_app.command("copy")
def robot_copy(
    ctx: typer.Context,
    source: Name,
    new: Annotated[str, typer.Argument(help="The copy's name.")],
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Copy a robot under a new name (parameters, settings and its tables).

    Example: rpdstore robot copy Picasso Picasso-2
    """
    with cli_errors(), store_of(ctx) as store:
        _report(store.copy_robot(source, new, actor=actor, message=message))


# -- parameters -------------------------------------------------------------------------


@param_app.command("set")
def param_set(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="The parameter, e.g. max_linear_speed.")],
    value: Annotated[str, typer.Argument(help="Its new value.")],
    robot: RobotsOption = None,
    all_robots: AllFlag = False,
    with_module: WithModuleOption = None,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Set a global parameter (the record getParam reads; added if missing).

    shape_2D must be a 2xN matrix.

    Example: rpdstore param set max_linear_speed 0.8 --robot 'AGV-*'
    """
    with cli_errors(), store_of(ctx) as store:
        _report(
            store.set_param(
                name,
                value,
                robots=robot or [],
                all_robots=all_robots,
                with_module=with_module,
                actor=actor,
                message=message,
            )
        )


@param_app.command("unset")
def param_unset(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="The parameter to remove.")],
    robot: RobotsOption = None,
    all_robots: AllFlag = False,
    with_module: WithModuleOption = None,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Remove a global parameter (every record of that name, as getParam matches it).

    Example: rpdstore param unset legacy_flag --all
    """
    with cli_errors(), store_of(ctx) as store:
        _report(
            store.unset_param(
                name,
                robots=robot or [],
                all_robots=all_robots,
                with_module=with_module,
                actor=actor,
                message=message,
            )
        )


# -- settings ---------------------------------------------------------------------------


@settings_app.command("set")
def settings_set(
    ctx: typer.Context,
    module: Module,
    alias: Alias,
    source: Annotated[
        str | None, typer.Argument(help="'-' to read the text from standard input.")
    ] = None,
    file: Annotated[
        Path | None, typer.Option("--file", help="Read the settings text from this file.")
    ] = None,
    robot: RobotsOption = None,
    all_robots: AllFlag = False,
    with_module: WithModuleOption = None,
    allow_named_alias: NamedAlias = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Set (or add) the whole text of settings table MODULE:ALIAS (UTF-8, kept byte for byte).

    Example: rpdstore settings set HAD_GPS 0 --file gps.ini --robot Picasso
    """
    if (file is None) == (source is None) or (source is not None and source != "-"):
        raise fail("give the text with --file FILE or '-' (standard input)", 2)
    with cli_errors(), store_of(ctx) as store:
        from rpdstore.edit import read_config

        config = read_config("-" if file is None else str(file))
        _report(
            store.set_settings(
                module,
                alias,
                config,
                robots=robot or [],
                all_robots=all_robots,
                with_module=with_module,
                allow_named_alias=allow_named_alias,
                actor=actor,
                message=message,
            )
        )


@settings_app.command("remove")
def settings_remove(
    ctx: typer.Context,
    module: Module,
    alias: Alias,
    robot: RobotsOption = None,
    all_robots: AllFlag = False,
    with_module: WithModuleOption = None,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Remove settings table MODULE:ALIAS.

    Example: rpdstore settings remove HAD_SONAR 2 --robot Sancho
    """
    with cli_errors(), store_of(ctx) as store:
        _report(
            store.remove_settings(
                module,
                alias,
                robots=robot or [],
                all_robots=all_robots,
                with_module=with_module,
                actor=actor,
                message=message,
            )
        )


@settings_app.command("set-key")
def settings_set_key(
    ctx: typer.Context,
    module: Module,
    alias: Annotated[str, typer.Argument(help="The alias, or a glob such as '*'.")],
    key: Annotated[str, typer.Argument(help="The key, e.g. baud_rate.")],
    value: Annotated[str, typer.Argument(help="Its new value.")],
    section: Annotated[
        str | None,
        typer.Option(
            "--section",
            "-s",
            help="The key's section ('' = the keys before any section); needed to add a "
            "key the text lacks, unless the text has no sections.",
            show_default="wherever the key is",
        ),
    ] = None,
    robot: RobotsOption = None,
    all_robots: AllFlag = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Set one key inside the text of MODULE:ALIAS, on every chosen robot that has it.

    The rest of the text is kept as it is.  A key the text does not have yet
    needs --section (--section '' for the keys before any section, which MRPT
    reads as keys of no section): nothing is changed without it.

    Example: rpdstore settings set-key HAD_GPS '*' baud_rate 9600 --all
    """
    with cli_errors(), store_of(ctx) as store:
        _report(
            store.set_key(
                module,
                alias,
                key,
                value,
                section=section,
                robots=robot or [],
                all_robots=all_robots,
                actor=actor,
                message=message,
            )
        )
