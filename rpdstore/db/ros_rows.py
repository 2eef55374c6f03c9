"""What ``export-ros`` needs of many robots, in a few bulk queries (no query per robot).

Per robot: its ``shape_2D`` text (the first parameter of that name compared
ASCII case-insensitively, as ``get_param`` reads it), its logical devices (the
derived ``logical_device`` and ``device_param`` rows, in table order) and its
settings tables with their entries (``settings_entry``: the keys as MRPT reads
them).  The robots' ids are asked for in chunks (indexed lookups): what one
robot costs does not grow with the fleet, and a fleet is read a batch at a time.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Connection, func, select

from rpdstore.devices import LogicalDevice
from rpdstore.pose import Pose3D
from rpdstore.ros_params import Entry

from .bulk_rows import _chunks
from .derived import device_t, entry_t
from .derived import param_t as device_param_t
from .load import param_t, robot_rows, settings_t


@dataclass(slots=True)
class RosRobot:
    """One robot as export-ros writes it."""

    name: str
    shape: str | None = None  # the shape_2D text, if it has one
    devices: list[LogicalDevice] = field(default_factory=list)
    #: (module, alias, entries) per settings table, in table order.
    settings: list[tuple[str, str, list[Entry]]] = field(default_factory=list)


def robot_list(conn: Connection, robots: Sequence[str] | None = None) -> list[tuple[int, str]]:
    """(id, name) of every robot in RPD_list order, or of ``robots`` in that order.

    An unknown name raises :class:`~rpdstore.errors.NotFoundError`.
    """
    return [(r[0], r[1]) for r in robot_rows(conn, robots)]


def ros_robots(conn: Connection, robots: Sequence[tuple[int, str]]) -> list[RosRobot]:
    """The robots (``(id, name)`` pairs from :func:`robot_list`) as export-ros writes them.

    Their ids are asked for in chunks: a run goes through a fleet a batch of robots
    at a time, so its memory is that of one batch, not of the fleet.
    """
    out = {rid: RosRobot(name) for rid, name in robots}
    ids = list(out)

    def by_robot(stmt: Any, col: Any) -> Iterable[Any]:
        found: list[Any] = []
        for chunk in _chunks(ids):
            found += conn.execute(stmt.where(col.in_(chunk))).all()
        return found

    shape = (
        select(param_t.c.robot_id, param_t.c.value)
        .where(func.lower(param_t.c.name) == "shape_2d")
        .order_by(param_t.c.robot_id, param_t.c.position)
    )
    for rid, value in by_robot(shape, param_t.c.robot_id):
        r = out[rid]
        if r.shape is None:
            r.shape = value
    _devices(out, by_robot)
    _settings(out, by_robot)
    return list(out.values())


def _devices(out: dict[int, RosRobot], by_robot: Any) -> None:
    d = device_t.c
    params: dict[tuple[int, int], list[tuple[str, str]]] = defaultdict(list)
    p = device_param_t.c
    for rid, dev, name, value in by_robot(
        select(p.robot_id, p.device_id, p.name, p.value).order_by(
            p.robot_id, p.device_id, p.position
        ),
        p.robot_id,
    ):
        params[rid, dev].append((name, value))
    stmt = select(
        d.robot_id, d.device_id, d.type, d.x, d.y, d.z, d.yaw, d.pitch, d.roll,
        d.base_id, d.chaining, d.joint, d.module, d.alias, d.inferred,
    ).order_by(d.robot_id, d.position)  # fmt: skip
    for r in by_robot(stmt, d.robot_id):
        out[r[0]].devices.append(
            LogicalDevice(
                id=r[1],
                type=r[2],
                pose=Pose3D(*r[3:9]),
                base=r[9],
                chaining=bool(r[10]),
                joint=r[11],
                module=r[12],
                alias=r[13],
                params=tuple(params.get((r[0], r[1]), ())),
                inferred=bool(r[14]),
            )
        )


def _settings(out: dict[int, RosRobot], by_robot: Any) -> None:
    s, e = settings_t.c, entry_t.c
    tables: dict[int, list[Entry]] = {}
    for sid, rid, module, alias in by_robot(
        select(s.id, s.robot_id, s.module, s.alias).order_by(s.id), s.robot_id
    ):
        entries: list[Entry] = []
        tables[sid] = entries
        out[rid].settings.append((module, alias, entries))
    stmt = (
        select(e.settings_id, e.section, e.key, e.value, e.value_num)
        .join(settings_t, settings_t.c.id == e.settings_id)
        .order_by(e.settings_id, e.line)
    )
    for sid, section, key, value, num in by_robot(stmt, s.robot_id):
        tables[sid].append(Entry(section, key, value, num))
