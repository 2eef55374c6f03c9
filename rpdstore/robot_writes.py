"""Edits applied to robots in a write transaction: choosing the robots, applying an edit
(:mod:`rpdstore.edit`'s pure operations) to each, and adding, removing, copying and
renaming robots, with the checks on the names a write gives tables.

Apart from ``edit`` by concern: these take a connection and a recorder, the
operations of ``edit`` only a robot's state.
"""

from __future__ import annotations

import dataclasses
import fnmatch
from collections.abc import Sequence

from sqlalchemy import Connection, select, update

from rpdstore.db import history as h
from rpdstore.db import layering
from rpdstore.db.derived import refresh_devices
from rpdstore.db.links import links, put_link
from rpdstore.db.load import (
    _bulk_insert,
    opaque_owners,
    opaque_t,
    robot_names,
    robot_t,
    selected_name,
    unknown_robot,
)
from rpdstore.edit import Edit, ascii_lower, check_robot_name
from rpdstore.errors import ConflictError, EditError, NotFoundError
from rpdstore.importers.csimpledb.mapping import GLOBAL_PARAMS
from rpdstore.model import Robot

# -- choosing robots --------------------------------------------------------------------


def choose(
    conn: Connection,
    patterns: Sequence[str],
    *,
    all_robots: bool = False,
    with_module: str | None = None,
) -> list[str]:
    """The robots named by ``patterns`` (globs allowed) or all, in store order.

    A plain name that is not a robot, or a pattern matching none, is an error:
    a bulk edit never silently does nothing.
    """
    names = robot_names(conn)
    if all_robots:
        chosen = names
    elif not patterns:
        raise EditError("name the robots to edit with --robot NAME (globs allowed) or --all")
    else:
        wanted: set[str] = set()
        known = set(names)
        for p in patterns:
            if any(c in p for c in "*?["):
                hits = [n for n in names if fnmatch.fnmatchcase(n, p)]
                if not hits:
                    raise NotFoundError(f"no robot matches {p!r}")
                wanted.update(hits)
            elif p in known:
                wanted.add(p)
            else:
                raise unknown_robot(p, names)
        chosen = [n for n in names if n in wanted]
    if with_module is not None:
        states = h.robot_states(conn, chosen)
        key = ascii_lower(with_module)
        chosen = [
            n for n in chosen if any(ascii_lower(s.module) == key for s in states[n].robot.settings)
        ]
    return chosen


# -- applying ---------------------------------------------------------------------------


def apply(conn: Connection, robots: Sequence[str], edit: Edit, rec: h.Recorder) -> list[str]:
    """Apply ``edit`` to each robot; only those it changes are written. Returns them."""
    states = h.robot_states(conn, robots)
    new: dict[str, h.RobotState] = {}
    for name in robots:
        if name not in states:
            raise NotFoundError(f"unknown robot {name!r}")
        after = edit(states[name])
        if after != states[name]:
            new[name] = after
    refuse_written_names(conn, [(states[n], s) for n, s in new.items()])
    h.put_robots(conn, new, rec, known=states)
    return list(new)


def add_robot(conn: Connection, name: str, rec: h.Recorder) -> None:
    check_robot_name(name)
    if h.robot_states(conn, [name]):
        raise ConflictError(f"robot {name!r} is already in the store")
    h.put_robots(conn, {name: h.RobotState(Robot(name))}, rec)


def remove_robots(conn: Connection, names: Sequence[str], rec: h.Recorder) -> None:
    h.put_robots(conn, dict.fromkeys(names), rec)


def _renamed_tables(state: h.RobotState, old: str, new: str) -> h.RobotState:
    tables = tuple(
        (dataclasses.replace(t, name=new + t.name[len(old) :], robot=new), pos)
        for t, pos in state.tables
    )
    return dataclasses.replace(state, tables=tables)


def copy_robot(conn: Connection, source: str, new: str, rec: h.Recorder) -> None:
    check_robot_name(new)
    states = h.robot_states(conn, [source, new])
    if source not in states:
        raise unknown_robot(source, robot_names(conn))
    if new in states:
        raise ConflictError(f"robot {new!r} is already in the store")
    copied = _renamed_tables(states[source], source, new)
    copied = dataclasses.replace(
        copied,
        robot=dataclasses.replace(copied.robot, name=new),
        position=None,
        tables=tuple((t, None) for t, _pos in copied.tables),
    )
    _refuse_table_names(conn, copied)
    refuse_written_names(conn, [(None, copied)])
    h.put_robots(conn, {new: copied}, rec)


def rename_robot(conn: Connection, old: str, new: str, rec: h.Recorder) -> None:
    """Rename in place: the robot keeps its id, place, selection and provenance."""
    check_robot_name(new)
    states = h.robot_states(conn, [old, new])
    if old not in states:
        raise unknown_robot(old, robot_names(conn))
    if new in states:
        raise ConflictError(f"robot {new!r} is already in the store")
    renamed = _renamed_tables(states[old], old, new)
    _refuse_table_names(conn, renamed)
    as_new = dataclasses.replace(renamed, robot=dataclasses.replace(renamed.robot, name=new))
    refuse_written_names(conn, [(None, as_new)])
    rec.robots(conn, [old, new])
    if layering.layerings(conn, [old]):  # it keeps its id and profiles: a revert too
        rec.layerings(conn, [old, new])
    if selected_name(conn) == old:
        rec.selection_was(old)
    rid = conn.execute(select(robot_t.c.id).where(robot_t.c.name == old)).scalar_one()
    conn.execute(update(robot_t).where(robot_t.c.id == rid).values(name=new))
    # Linked files holding the robot follow: to sync, the old name is gone from
    # the store and the new one is the file's too, so the file gets renamed.
    for link in links(conn).values():
        if old in link.robots and new not in link.robots:
            put_link(conn, dataclasses.replace(link, robots=(*link.robots, new)))
    for (t_old, _p), (t_new, _q) in zip(states[old].tables, renamed.tables, strict=True):
        conn.execute(
            update(opaque_t)
            .where(opaque_t.c.robot_id == rid, opaque_t.c.name == t_old.name)
            .values(name=t_new.name)
        )
    # Under its new name the robot may have a device table stored unbound.
    refresh_devices(conn, [new], _bulk_insert)


def _refuse_table_names(conn: Connection, state: h.RobotState) -> None:
    names = [t.name for t, _pos in state.tables]
    if not names:
        return
    taken = conn.execute(select(opaque_t.c.name).where(opaque_t.c.name.in_(names))).first()
    if taken is not None:
        raise ConflictError(f"the store already has a table named {taken[0]!r}")


def _written(state: h.RobotState) -> set[str]:
    """The names of the tables an export writes for the robot's parameters and settings."""
    r = state.robot
    names = {f"{r.name}:{s.module}:{s.alias}" for s in r.settings}
    if r.params:
        names.add(f"{r.name}:{GLOBAL_PARAMS}")
    return names


def refuse_written_names(
    conn: Connection, changes: Sequence[tuple[h.RobotState | None, h.RobotState]]
) -> None:
    """Refuse an edit after which an export would write one table name twice.

    As an import does (``pipeline._refuse_duplicate_names``): a verbatim table
    may carry the name a robot's new parameters or settings table would get.
    """
    new: list[str] = []
    for before, after in changes:
        new += sorted(_written(after) - (set() if before is None else _written(before)))
    taken = opaque_owners(conn, new)
    for name in new:
        if name in taken:
            raise ConflictError(
                f"robot {name.split(':', 1)[0]!r} would write table {name!r}, which the store "
                "keeps verbatim from an earlier file"
            )
