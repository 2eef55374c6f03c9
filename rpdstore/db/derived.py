"""Rows derived from a robot's state: ``settings_entry``, ``logical_device``, ``device_param``.

Every write that sets a robot's settings or tables (an import, an edit, a
revert, a sync) writes the robot whole (``load.save_fleet``,
``history.put_robots``, through ``load.write_settings``) and derives its rows in
the same transaction; a rename or a change to an unbound device table calls
:func:`refresh_devices`.  So the derived rows can never disagree with the
source.  They are not history (``rpdstore.db.history`` snapshots the sources
only) and never exported.  Migration 0003 filled them for stores that had
robots already; a later change of how they are read needs a migration that
derives them again.
"""

from __future__ import annotations

import os
import pickle
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, cast

from sqlalchemy import Connection, Table, delete

from rpdstore import devices, ini
from rpdstore.model import OpaqueTable, Robot

from . import schema

entry_t = cast(Table, schema.SettingsEntry.__table__)
device_t = cast(Table, schema.LogicalDevice.__table__)
param_t = cast(Table, schema.DeviceParam.__table__)
settings_t = cast(Table, schema.ModuleSettings.__table__)

ENTRY_COLUMNS = ("settings_id", "line", "section", "key", "value", "value_num")
DEVICE_COLUMNS = (
    "robot_id",
    "device_id",
    "position",
    "type",
    "base_id",
    "chaining",
    "x",
    "y",
    "z",
    "yaw",
    "pitch",
    "roll",
    "joint",
    "module",
    "alias",
    "inferred",
)
PARAM_COLUMNS = ("robot_id", "device_id", "name", "value", "position")

#: One robot to derive rows for: its id, its state, its bound tables, the ids
#: its settings rows were given (in ``robot.settings`` order).
Item = tuple[int, Robot, Sequence[OpaqueTable], Sequence[int]]
Item3 = tuple[int, Robot, Sequence[OpaqueTable]]
Insert = Callable[[Connection, Table, tuple[str, ...], Iterable[tuple[Any, ...]]], None]


#: Settings tables from which the rows are derived in a forked helper process.
PARALLEL_FROM = 20_000


def batches(items: Sequence[Item], size: int) -> Iterator[Derived]:
    """The items' derived rows, about ``size`` entries a batch.

    Deriving (reading every config as MRPT does, inferring devices) is pure
    Python, ~40 % of a large import; on Linux a large batch of robots is derived
    by a forked child while this process writes what it already has, so both
    cores work (measured at 20,000 robots: see benchmarks/bench_import.py).
    The child shares the fleet through fork (nothing to send), touches no
    database connection, sends pickled batches through a pipe and leaves with
    ``os._exit``.  Not with other threads running (a forked child gets only
    this one, and locks held by the others), nor where fork is not the norm.
    """
    settings = sum(len(robot.settings) for _rid, robot, _t, _ids in items)
    if settings < PARALLEL_FROM or sys.platform != "linux" or threading.active_count() > 1:
        yield from _derive(items, size)
        return
    yield from _forked(items, size)


def _derive(items: Sequence[Item], size: int) -> Iterator[Derived]:
    out = Derived()
    for rid, robot, tables, ids in items:
        out.add(rid, robot, tables, ids)
        if len(out.entries) >= size:
            yield out
            out = Derived()
    yield out


def _forked(items: Sequence[Item], size: int) -> Iterator[Derived]:
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: derive, send, leave without any cleanup of the parent's
        code = 0
        try:
            os.close(read_end)
            with os.fdopen(write_end, "wb") as pipe:
                for batch in _derive(items, size):
                    pickle.dump((batch.entries, batch.devices, batch.params), pipe, protocol=5)
        except BaseException:
            code = 1
        os._exit(code)
    os.close(write_end)
    try:
        with os.fdopen(read_end, "rb") as pipe:
            while True:
                try:
                    entries, found, params = pickle.load(pipe)
                except EOFError:
                    break
                out = Derived()
                out.entries, out.devices, out.params = entries, found, params
                yield out
    finally:
        _pid, status = os.waitpid(pid, 0)
    if status != 0:
        raise RuntimeError(f"the process deriving settings entries failed (status {status})")


class Derived:
    """The derived rows of a batch of robots."""

    def __init__(self) -> None:
        self.entries: list[tuple[Any, ...]] = []
        self.devices: list[tuple[Any, ...]] = []
        self.params: list[tuple[Any, ...]] = []

    def add(
        self, robot_id: int, robot: Robot, tables: Sequence[OpaqueTable], ids: Sequence[int]
    ) -> None:
        parsed = [ini.parsed(s.config) for s in robot.settings]
        entries = self.entries
        for sid, rows in zip(ids, parsed, strict=True):
            entries.extend((sid, *row) for row in rows)
        # An unreadable device table was a warning of the import's mapping already.
        found, _problem = devices.robot_devices(robot, tables, parsed)
        self.add_devices(robot_id, found)

    def add_devices(self, robot_id: int, found: Sequence[devices.LogicalDevice]) -> None:
        for pos, d in enumerate(found):
            p = d.pose
            self.devices.append(
                (
                    robot_id,
                    d.id,
                    pos,
                    d.type,
                    d.base,
                    d.chaining,
                    p.x,
                    p.y,
                    p.z,
                    p.yaw,
                    p.pitch,
                    p.roll,
                    d.joint,
                    d.module,
                    d.alias,
                    d.inferred,
                )
            )
            self.params.extend(
                (robot_id, d.id, name, value, i) for i, (name, value) in enumerate(d.params)
            )

    def clear(self) -> None:
        self.entries.clear()
        self.devices.clear()
        self.params.clear()

    def write(self, conn: Connection, insert: Insert) -> None:
        insert(conn, entry_t, ENTRY_COLUMNS, self.entries)
        insert(conn, device_t, DEVICE_COLUMNS, self.devices)
        insert(conn, param_t, PARAM_COLUMNS, self.params)


def clear(conn: Connection, robot_ids: Sequence[int]) -> None:
    """Delete the derived device rows of these robots (entries go with their settings)."""
    for table in (param_t, device_t):
        conn.execute(delete(table).where(table.c.robot_id.in_(robot_ids)))


def with_unbound(conn: Connection, items: list[Item3]) -> list[Item3]:
    """The items, each robot's device table added where it is stored bound to no robot.

    A table ``R:RPD_logical_devices`` that came from a file not listing R is kept
    unbound; it is still R's device table (an export writes it for R).
    """
    from .load import load_opaque  # load imports this module

    wanted = [
        devices.table_name(r.name)
        for _rid, r, tables in items
        if devices.device_table(r.name, tables) is None
    ]
    found = {t.name: t for t in load_opaque(conn, wanted)} if wanted else {}
    if not found:
        return items
    out: list[Item3] = []
    for rid, r, tables in items:
        extra = found.get(devices.table_name(r.name))
        out.append((rid, r, (*tables, extra) if extra is not None else tables))
    return out


def refresh_devices(conn: Connection, names: Iterable[str], insert: Insert) -> None:
    """Derive again the devices of robots whose device table changed without them."""
    from .load import load_fleet, robot_ids

    ids = robot_ids(conn, sorted(set(names)))
    if not ids:
        return
    fleet = load_fleet(conn, list(ids))
    clear(conn, list(ids.values()))
    bound = fleet.bound()
    items = with_unbound(conn, [(ids[r.name], r, bound.get(r.name, ())) for r in fleet.robots])
    out = Derived()
    for rid, robot, tables in items:
        parsed = [ini.parsed(s.config) for s in robot.settings]
        found, _problem = devices.robot_devices(robot, tables, parsed)
        out.add_devices(rid, found)
    insert(conn, device_t, DEVICE_COLUMNS, out.devices)
    insert(conn, param_t, PARAM_COLUMNS, out.params)


def device_table_robots(table_names: Iterable[str]) -> set[str]:
    """The robots whose device table is among ``table_names`` (by name)."""
    suffix = ":" + devices.TABLE
    return {n[: -len(suffix)] for n in table_names if n.endswith(suffix)}
