"""Layered profiles from the command line: ``profile``, ``robot profiles`` and ``explain``.

A profile edit is one changeset that rematerialises every robot inheriting the
profile, and says how many it changed; ``--dry-run`` shows each robot's
effective diff instead and writes nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors, fail
from rpdstore.cli._options import DbOption
from rpdstore.cli._output import ActorOption, JsonFlag, MessageOption, emit_json
from rpdstore.store import ProfileEdit

profile_app = typer.Typer(no_args_is_help=True, help="Profiles: layers of values robots inherit.")
profile_param_app = typer.Typer(no_args_is_help=True, help="A profile's global parameters.")
profile_settings_app = typer.Typer(
    no_args_is_help=True, help="A profile's settings tables and keys."
)
profile_app.add_typer(profile_param_app, name="param")
profile_app.add_typer(profile_settings_app, name="settings")

ProfileName = Annotated[str, typer.Argument(help="A profile, e.g. model/PatrolBot.")]
Module = Annotated[str, typer.Argument(help="A module, e.g. HAD_GPS.")]
Alias = Annotated[str, typer.Argument(help="The alias, e.g. 0.")]
Key = Annotated[str, typer.Argument(help="The key, e.g. baud_rate.")]
Section = Annotated[
    str | None,
    typer.Option("--section", "-s", help="The key's section.", show_default="wherever the key is"),
]
DryRun = Annotated[
    bool, typer.Option("--dry-run", help="Show each robot's effective diff; write nothing.")
]


def _report(done: ProfileEdit, dry_run: bool) -> None:
    typer.echo(str(done))
    if dry_run and done.done.changed:
        from rpdstore.diff import diff_fleets
        from rpdstore.model import Fleet

        before = Fleet(tuple(b for b, _a in done.done.changed))
        after = Fleet(tuple(a for _b, a in done.done.changed))
        for line in diff_fleets(before, after, "now", "after").lines():
            typer.echo(f"  {line}")


# -- profiles --------------------------------------------------------------------------------


@profile_app.command("create")
def create(
    ctx: typer.Context,
    name: ProfileName,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Create an empty profile.

    Example: rpdstore profile create model/PatrolBot
    """
    with cli_errors(), store_of(ctx) as store:
        typer.echo(str(store.create_profile(name, actor=actor, message=message)))


@profile_app.command("remove")
def remove(
    ctx: typer.Context,
    name: ProfileName,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Remove a profile no robot inherits.

    Example: rpdstore profile remove site/old-lab
    """
    with cli_errors(), store_of(ctx) as store:
        typer.echo(str(store.remove_profile(name, actor=actor, message=message)))


@profile_app.command("list")
def listing(ctx: typer.Context, json: JsonFlag = False, db: DbOption = None) -> None:
    """Every profile: what it holds and how many robots inherit it.

    Example: rpdstore profile list
    """
    with cli_errors(), store_of(ctx) as store:
        rows = store.profiles()
        if json:
            emit_json(
                [
                    {
                        "name": n,
                        "robots": k,
                        "params": len(la.params),
                        "tables": len(la.tables),
                        "keys": len(la.keys),
                    }
                    for n, la, k in rows
                ]
            )
            return
        if not rows:
            typer.echo("no profiles")
        for n, la, k in rows:
            typer.echo(
                f"{n}: {k} robot{'s' if k != 1 else ''}; {len(la.params)} params, "
                f"{len(la.tables)} tables, {len(la.keys)} keys"
            )


@profile_app.command("show")
def show(
    ctx: typer.Context, name: ProfileName, json: JsonFlag = False, db: DbOption = None
) -> None:
    """What a profile holds, and the robots inheriting it.

    Example: rpdstore profile show model/PatrolBot
    """
    with cli_errors(), store_of(ctx) as store:
        info = store.profile(name)
        la = info.layer
        if json:
            from rpdstore.db.layering import layer_json

            emit_json({"name": info.name, "robots": list(info.robots), **layer_json(la)})
            return
        typer.echo(f"profile {info.name}: inherited by {len(info.robots)} robots")
        for p in la.params:
            typer.echo(f"  param {p.name} = {p.value}")
        for s in la.tables:
            typer.echo(f"  settings {s.module}:{s.alias} ({len(s.config.splitlines())} lines)")
            for line in s.config.splitlines():
                typer.echo(f"    {line}")
        for k in la.keys:
            where = f"[{k.section}] " if k.section else ""
            typer.echo(f"  key {k.module}:{k.alias} {where}{k.key} = {k.value}")
        if info.robots:
            shown = ", ".join(info.robots[:20])
            more = f" and {len(info.robots) - 20} more" if len(info.robots) > 20 else ""
            typer.echo(f"  robots: {shown}{more}")


@profile_param_app.command("set")
def param_set(
    ctx: typer.Context,
    profile: ProfileName,
    name: Annotated[str, typer.Argument(help="The parameter.")],
    value: Annotated[str, typer.Argument(help="Its value.")],
    dry_run: DryRun = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Set a global parameter in a profile, for every robot inheriting it.

    Example: rpdstore profile param set model/PatrolBot max_speed 0.7
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.profile_set_param(
            profile, name, value, dry_run=dry_run, actor=actor, message=message
        )
        _report(done, dry_run)


@profile_param_app.command("unset")
def param_unset(
    ctx: typer.Context,
    profile: ProfileName,
    name: Annotated[str, typer.Argument(help="The parameter.")],
    dry_run: DryRun = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Take a global parameter out of a profile.

    Example: rpdstore profile param unset model/PatrolBot max_speed
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.profile_unset_param(
            profile, name, dry_run=dry_run, actor=actor, message=message
        )
        _report(done, dry_run)


@profile_settings_app.command("set")
def settings_set(
    ctx: typer.Context,
    profile: ProfileName,
    module: Module,
    alias: Alias,
    source: Annotated[
        str | None, typer.Argument(help="'-' to read the text from standard input.")
    ] = None,
    file: Annotated[
        Path | None, typer.Option("--file", help="Read the text from this file.")
    ] = None,
    dry_run: DryRun = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Set the whole text of settings table MODULE:ALIAS in a profile.

    Example: rpdstore profile settings set model/PatrolBot HAD_GPS 0 --file gps.ini
    """
    if (file is None) == (source is None) or (source is not None and source != "-"):
        raise fail("give the text with --file FILE or '-' (standard input)", 2)
    with cli_errors(), store_of(ctx) as store:
        from rpdstore.edit import read_config

        text = read_config("-" if file is None else str(file))
        done = store.profile_set_settings(
            profile, module, alias, text, dry_run=dry_run, actor=actor, message=message
        )
        _report(done, dry_run)


@profile_settings_app.command("remove")
def settings_remove(
    ctx: typer.Context,
    profile: ProfileName,
    module: Module,
    alias: Alias,
    dry_run: DryRun = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Take a whole settings table out of a profile.

    Example: rpdstore profile settings remove model/PatrolBot HAD_GPS 0
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.profile_remove_settings(
            profile, module, alias, dry_run=dry_run, actor=actor, message=message
        )
        _report(done, dry_run)


@profile_settings_app.command("set-key")
def settings_set_key(
    ctx: typer.Context,
    profile: ProfileName,
    module: Module,
    alias: Alias,
    key: Key,
    value: Annotated[str, typer.Argument(help="Its value.")],
    section: Section = None,
    dry_run: DryRun = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Set one key of MODULE:ALIAS in a profile, as 'settings set-key' does, on every
    robot inheriting it (a robot's own value of the key keeps priority).

    Example: rpdstore profile settings set-key site/lab-3 HAD_GPS 0 COM_port ttyUSB1 -s gps
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.profile_set_key(
            profile,
            module,
            alias,
            key,
            value,
            section=section,
            dry_run=dry_run,
            actor=actor,
            message=message,
        )
        _report(done, dry_run)


@profile_settings_app.command("unset-key")
def settings_unset_key(
    ctx: typer.Context,
    profile: ProfileName,
    module: Module,
    alias: Alias,
    key: Key,
    section: Section = None,
    dry_run: DryRun = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Take a key setting out of a profile.

    Example: rpdstore profile settings unset-key site/lab-3 HAD_GPS 0 COM_port -s gps
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.profile_unset_key(
            profile,
            module,
            alias,
            key,
            section=section,
            dry_run=dry_run,
            actor=actor,
            message=message,
        )
        _report(done, dry_run)


@profile_app.command("extract")
def extract(
    ctx: typer.Context,
    by: Annotated[str, typer.Option("--by", help="The parameter whose values name the profiles.")],
    min_share: Annotated[
        float,
        typer.Option("--min-share", help="The share of a group's robots that must hold a value."),
    ] = 0.8,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Report what it would factor; write nothing.")
    ] = False,
    json: JsonFlag = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Factor a flat fleet into a profile per value of parameter --by (e.g. model/PatrolBot).

    What at least --min-share of a group's robots hold identically (parameters,
    whole tables, keys) moves into the group's profile; each robot keeps only
    what differs.  Every robot's RPD and every export stay byte for byte the same.

    Example: rpdstore profile extract --by model --dry-run
    """
    with cli_errors(), store_of(ctx) as store:
        done = store.extract_profiles(
            by, min_share=min_share, dry_run=dry_run, actor=actor, message=message
        )
        if json:
            from dataclasses import asdict

            x = done.extraction
            emit_json(
                {
                    "changeset": done.changeset,
                    "dry_run": done.dry_run,
                    "profiles": [asdict(r) for r in x.reports],
                    "robots": len(x.robots),
                    "skipped": list(x.skipped),
                }
            )
            return
        for line in done.lines():
            typer.echo(line)


# -- robots ------------------------------------------------------------------------------------


def robot_profiles(
    ctx: typer.Context,
    robot: Annotated[str, typer.Argument(help="A robot name.")],
    add: Annotated[str | None, typer.Option("--add", help="Inherit this profile too.")] = None,
    before: Annotated[
        str | None,
        typer.Option(
            "--before",
            help="With --add: put it before this profile (less specific).",
            show_default="last: the most specific profile",
        ),
    ] = None,
    remove: Annotated[str | None, typer.Option("--remove", help="Stop inheriting it.")] = None,
    adopt: Annotated[
        bool,
        typer.Option(
            "--adopt",
            help="With --add: take the values the profile defines "
            "(dropping the robot's own ones) instead of keeping the robot as it is.",
        ),
    ] = False,
    dry_run: DryRun = False,
    json: JsonFlag = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Show or change the profiles ROBOT inherits (least specific first).

    Adding or removing a profile keeps what the robot reads: its own layer is
    factored over the new list, so only what it shares changes hands.  --adopt
    makes the robot take the added profile's values.

    Example: rpdstore robot profiles Scout2 --add model/PatrolBot
    """
    if before is not None and add is None:
        raise fail("--before goes with --add", 2)
    if adopt and add is None:
        raise fail("--adopt goes with --add", 2)
    with cli_errors(), store_of(ctx) as store:
        chain = store.robot_profiles(robot)
        if add is None and remove is None:
            if json:
                emit_json({"robot": robot, "profiles": list(chain)})
            else:
                typer.echo(f"{robot}: {', '.join(chain) if chain else 'no profiles'}")
            return
        from rpdstore.profiles import chain_with

        new = chain_with(chain, add, before, remove)
        done = store.set_robot_profiles(
            robot, new, adopt=adopt, dry_run=dry_run, actor=actor, message=message
        )
        _report(done, dry_run)


# -- explain -----------------------------------------------------------------------------------


def explain(
    ctx: typer.Context,
    robot: Annotated[str, typer.Argument(help="A robot name.")],
    module: Annotated[str | None, typer.Argument(help="A module, e.g. HAD_GPS.")] = None,
    alias: Annotated[str | None, typer.Argument(help="Its alias.")] = None,
    key: Annotated[str | None, typer.Argument(help="A key of its text.")] = None,
    param: Annotated[str | None, typer.Option("--param", help="A global parameter.")] = None,
    section: Section = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """Where ROBOT's value comes from: the layers that set it, most specific first.

    Example: rpdstore explain Scout2 HAD_GPS 0 baud_rate
    """
    if (param is None) == (module is None):
        raise fail("explain either --param NAME or MODULE ALIAS KEY", 2)
    if param is None and (alias is None or key is None):
        raise fail("explain MODULE ALIAS KEY: give the alias and the key", 2)
    with cli_errors(), store_of(ctx) as store:
        e = store.explain(robot, param=param, module=module, alias=alias, key=key, section=section)
        if json:
            emit_json(e.to_json(robot))
            return
        typer.echo(f"{robot} {e.what}")
        typer.echo(f"  {e.line()}")
