"""ROS 2 on the command line: ``export-ros`` (URDF, parameter files, static transforms)
and ``import-urdf`` (a URDF's links and joints as a robot's logical devices)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors, fail
from rpdstore.cli._options import DbOption
from rpdstore.cli._output import ActorOption, MessageOption


def export_ros(
    ctx: typer.Context,
    robots: Annotated[
        list[str] | None, typer.Argument(help="The robots to export (exact names).")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="The folder to write, one folder per robot.")
    ] = None,
    all_robots: Annotated[bool, typer.Option("--all", help="Export every robot.")] = False,
    db: DbOption = None,
) -> None:
    """Write each robot as ROS 2 reads it: a URDF, parameter files, static transforms.

    Each robot's folder holds ROBOT.urdf, params/MODULE_ALIAS.yaml and
    static_transforms.yaml.  The URDF has base_link (the shape_2D footprint's
    bounding box) and a link and joint per logical device (fixed,
    continuous/revolute or prismatic); each settings table becomes a ROS 2
    parameter file (node: ros__parameters:, sections as namespaces, typed
    values).  All files or none: every file is written to a temporary name first,
    then all are renamed; unchanged files are not rewritten.

    Example: rpdstore export-ros Picasso -o ros
    """
    if out is None:
        raise fail("give the folder to write: -o DIR", 2)
    if bool(robots) == all_robots:
        raise fail("name the robots to export, or give --all", 2)
    with cli_errors(), store_of(ctx) as store:
        done = store.export_ros(out, robots=None if all_robots else robots)
        files = sum(r.files for r in done)
        written = sum(r.written for r in done)
        for r in done:
            if r.problem is not None:
                typer.echo(f"warning: {r.problem}", err=True)
        together = " (all or nothing)" if written else ""
        typer.echo(
            f"{out}: {len(done)} robot folders, {files} files, {written} written{together},"
            f" {files - written} unchanged"
        )


def import_urdf(
    ctx: typer.Context,
    path: Annotated[Path, typer.Argument(help="The URDF file to read.")],
    robot: Annotated[
        str, typer.Option("--robot", "-r", help="The robot whose devices it replaces.")
    ],
    create: Annotated[
        bool, typer.Option("--create", help="Add the robot if the store has none of that name.")
    ] = False,
    actor: ActorOption = None,
    message: MessageOption = None,
    db: DbOption = None,
) -> None:
    """Replace a robot's logical devices by a URDF's links and joints (one changeset).

    The root link is the robot frame, every other link a device mounted on its
    parent's (fixed: no joint; revolute/continuous about +z/+y/+x: yaw/pitch/roll;
    prismatic along +x/+y/+z), its pose the joint's origin.  What export-ros kept
    of a device (id, type, module, alias, free parameters) is read back.

    Example: rpdstore import-urdf ros/Picasso/Picasso.urdf --robot Picasso
    """
    with cli_errors(), store_of(ctx) as store:
        typer.echo(
            str(store.import_urdf(path, robot=robot, create=create, actor=actor, message=message))
        )
