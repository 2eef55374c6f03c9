"""A robot as an editor sees it: everything about it, read in a fixed number of queries.

:func:`robot_view` backs ``GET /api/v1/robots/{robot}`` (and its 412 answers)
and the editor's robot page.  It reads the robot's state once and derives the
rest (devices, their poses, the footprint) in Python, so the page costs the
same few queries whatever the robot holds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import Connection, Table

from rpdstore import devices, ini, pose
from rpdstore.db import history as h
from rpdstore.db import schema, timeline
from rpdstore.db.layering import chain_of
from rpdstore.db.load import robot_names, selected_name, unknown_robot
from rpdstore.devices import LogicalDevice
from rpdstore.errors import ShapeError
from rpdstore.model import GlobalParam, ModuleSettings, Shape2D
from rpdstore.query import SHAPE_PARAM, parse_shape

device_t = cast(Table, schema.LogicalDevice.__table__)


@dataclass(frozen=True, slots=True)
class RobotView:
    """One robot: its revision, parameters, settings, devices (posed) and footprint."""

    name: str
    revision: int  # the newest changeset that touched it: its ETag
    selected: bool
    params: tuple[GlobalParam, ...]
    settings: tuple[ModuleSettings, ...]
    devices: tuple[LogicalDevice, ...]
    #: Each device's pose in the robot frame with every joint at 0, by device id.
    placed: dict[int, pose.Pose3D]
    device_table: bool  # False: the devices are inferred from HAD_* modules
    device_problem: str | None
    shape: Shape2D | None
    shape_problem: str | None
    #: The profiles it inherits, least specific first (empty: a flat robot, its RPD all
    #: its own), read in the same snapshot: a flat robot's page asks nothing more of them.
    profiles: tuple[str, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "robot": self.name,
            "revision": self.revision,
            "params": [{"name": p.name, "value": p.value} for p in self.params],
            "settings": [
                {"module": s.module, "alias": s.alias, "config": s.config} for s in self.settings
            ],
            "devices": [d.to_json() for d in self.devices],
            "shape": None if self.shape is None else {"x": self.shape.x, "y": self.shape.y},
        }


def placed(found: Sequence[LogicalDevice]) -> dict[int, pose.Pose3D]:
    """Each device's pose in the robot frame, every joint at 0 (bases composed)."""
    by_id = {d.id: d for d in found}
    out: dict[int, pose.Pose3D] = {}

    def at(d: LogicalDevice) -> pose.Pose3D:
        if d.id not in out:
            base = by_id.get(d.base) if d.base is not None else None
            out[d.id] = d.pose if base is None else pose.compose(at(base), d.pose)
        return out[d.id]

    for d in found:
        at(d)
    return out


def robot_view(conn: Connection, name: str) -> RobotView:
    """Robot ``name`` as it is now (NotFoundError naming the robots there are)."""
    state = h.robot_states(conn, [name]).get(name)
    if state is None:
        raise unknown_robot(name, robot_names(conn))
    robot = state.robot
    tables = list(state.opaque)
    table_name = devices.table_name(name)
    if devices.device_table(name, tables) is None:
        # The device table may be stored unbound (from a file not listing the robot).
        tables += [s.table for s in h.table_states(conn, [table_name]).values()]
    parsed = [ini.rows(s.config) for s in robot.settings]
    found, problem = devices.robot_devices(robot, tables, parsed)
    shape: Shape2D | None = None
    shape_problem: str | None = None
    key = ini.fold(SHAPE_PARAM)  # found as getParam finds it: the first, ASCII-folded
    text = next((p.value for p in robot.params if ini.fold(p.name) == key), None)
    if text is None:
        shape_problem = f"robot {name!r} has no {SHAPE_PARAM} parameter"
    else:
        try:
            shape = parse_shape(text, name)
        except ShapeError as e:
            shape_problem = str(e)
    return RobotView(
        name=name,
        revision=timeline.robot_revisions(conn, [name])[name],
        selected=selected_name(conn) == name,
        params=robot.params,
        settings=robot.settings,
        devices=found,
        placed=placed(found),
        device_table=any(t.name == table_name for t in tables) and problem is None,
        device_problem=problem,
        shape=shape,
        shape_problem=shape_problem,
        profiles=chain_of(conn, name),
    )
