"""Logical devices on the command line: the inventory and where each device is."""

from __future__ import annotations

from typing import Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors
from rpdstore.cli._options import DbOption
from rpdstore.cli._output import JsonFlag, RobotOption, emit_json, emit_table
from rpdstore.errors import UsageError


def _fmt(x: float) -> str:
    return f"{x:.4g}" if x else "0"


def devices(
    ctx: typer.Context,
    kind: Annotated[
        str | None, typer.Option("--type", "-t", help="Only devices of this type (any case).")
    ] = None,
    robot: RobotOption = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """List the robot's logical devices: type, base, pose relative to the base, module.

    Inferred devices (no RPD_logical_devices table: read from HAD_* modules) are marked.

    Example: rpdstore devices --type camera --robot Picasso
    """
    with cli_errors(), store_of(ctx) as store:
        who = robot if robot is not None else store.robot_name()
        found = (
            store.all_logical_devices(who)
            if kind is None
            else store.find_logical_devices_by_type(kind, who)
        )
        if json:
            emit_json({"robot": who, "devices": [d.to_json() for d in found]})
            return
        rows = [
            (
                d.id,
                d.type,
                "" if d.base is None else d.base,
                " ".join(_fmt(v) for v in d.pose.as_tuple()[:3]),
                " ".join(_fmt(v) for v in d.pose.as_tuple()[3:]),
                d.joint or "",
                "" if d.module is None else f"{d.module}:{d.alias}",
            )
            for d in found
        ]
        inferred = any(d.inferred for d in found)
        emit_table(
            ["id", "type", "on", "x y z (m)", "yaw pitch roll (°)", "joint", "module"],
            rows,
            title=f"{who}: {len(found)} device{'s' if len(found) != 1 else ''}"
            + (" (inferred from HAD_* modules)" if inferred else ""),
        )


def _joint(text: str) -> tuple[int, float]:
    dev, eq, value = text.partition("=")
    try:
        if not eq:
            raise ValueError
        return int(dev.strip()), float(value)
    except ValueError:
        raise UsageError(f"--joint {text!r}: expected DEVICE_ID=VALUE, e.g. --joint 3=45") from None


def pose(
    ctx: typer.Context,
    device: Annotated[int, typer.Argument(help="A logical device id.")],
    joint: Annotated[
        list[str] | None,
        typer.Option(
            "--joint",
            "-j",
            help="ID=VALUE: a joint device's variable part (degrees, or metres for x/y/z).",
        ),
    ] = None,
    robot: RobotOption = None,
    json: JsonFlag = False,
    db: DbOption = None,
) -> None:
    """Print DEVICE's pose in the robot frame, composing its chain of bases (CPose3D).

    Example: rpdstore pose 4 --joint 2=90 --joint 3=-30
    """
    with cli_errors(), store_of(ctx) as store:
        joints = dict(_joint(j) for j in joint or [])
        who = robot if robot is not None else store.robot_name()
        found = store.logical_device_pose(device, joints, who)
        if json:
            emit_json({"robot": who, **found.to_json()})
            return
        p = found.pose
        emit_table(
            ["x", "y", "z", "yaw", "pitch", "roll"],
            [tuple(f"{v:.6g}" for v in p.as_tuple())],
            title=(
                f"{who}: device {device} in the robot frame "
                f"(chain {' > '.join(map(str, found.chain))}; "
                + ("static)" if found.static else f"joints {found.joints})")
            ),
        )
