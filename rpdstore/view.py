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

from sqlalchemy import Connection, Table, func, select

from rpdstore import devices, ini, pose
from rpdstore.db import history as h
from rpdstore.db import schema, timeline
from rpdstore.db.load import param_t, robot_names, robot_t, selected_name, settings_t, unknown_robot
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
    )


@dataclass(frozen=True, slots=True)
class FleetRow:
    name: str
    model: str  # "" without a model parameter
    settings: int
    devices: int
    selected: bool


@dataclass(frozen=True, slots=True)
class FleetView:
    """The fleet page: the robots matching a filter, and counts over them."""

    rows: tuple[FleetRow, ...]  # at most ``limit``, in store order
    matched: int
    total: int
    by_model: tuple[tuple[str, int], ...]  # over the matched robots
    #: (type, devices of it, robots with one), over the matched robots
    by_type: tuple[tuple[str, int, int], ...]


MODEL_PARAM = "model"


def fleet_view(conn: Connection, text: str = "", limit: int = 500) -> FleetView:
    """Robots whose name or model contains ``text`` (case-insensitive): four queries."""
    robots = conn.execute(select(robot_t.c.id, robot_t.c.name).order_by(robot_t.c.position)).all()
    models: dict[int, str] = {}
    q = select(param_t.c.robot_id, param_t.c.value).where(func.lower(param_t.c.name) == MODEL_PARAM)
    for rid, value in conn.execute(q.order_by(param_t.c.robot_id, param_t.c.position.desc())):
        models[rid] = value  # descending: the first record wins, as getParam
    n_settings: dict[int, int] = dict(
        conn.execute(
            select(settings_t.c.robot_id, func.count()).group_by(settings_t.c.robot_id)
        ).all()
    )
    types: dict[int, dict[str, int]] = {}
    dc = device_t.c
    for rid, kind, n in conn.execute(
        select(dc.robot_id, dc.type, func.count()).group_by(dc.robot_id, dc.type)
    ):
        types.setdefault(rid, {})[kind] = int(n)
    sel = selected_name(conn)
    want = text.strip().casefold()
    matched = [
        (rid, name)
        for rid, name in robots
        if not want or want in name.casefold() or want in models.get(rid, "").casefold()
    ]
    by_model: dict[str, int] = {}
    by_type: dict[str, list[int]] = {}
    for rid, _name in matched:
        model = models.get(rid, "")
        by_model[model] = by_model.get(model, 0) + 1
        seen: set[str] = set()
        for kind, n in types.get(rid, {}).items():
            key = kind.lower()
            counts = by_type.setdefault(key, [0, 0])
            counts[0] += n
            if key not in seen:
                seen.add(key)
                counts[1] += 1
    rows = tuple(
        FleetRow(
            name,
            models.get(rid, ""),
            int(n_settings.get(rid, 0)),
            sum(types.get(rid, {}).values()),
            name == sel,
        )
        for rid, name in matched[:limit]
    )
    return FleetView(
        rows,
        len(matched),
        len(robots),
        tuple(sorted(by_model.items(), key=lambda kv: (-kv[1], kv[0]))),
        tuple(
            (kind, n, robots)
            for kind, (n, robots) in sorted(by_type.items(), key=lambda kv: (-kv[1][1], kv[0]))
        ),
    )
