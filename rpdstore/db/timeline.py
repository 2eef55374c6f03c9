"""Reading the history: changesets, the store as it was at one, robot revisions.

The states and how a write records them are in ``rpdstore.db.history``; this
module reads them back.  ``Expect`` (what a guarded write was based on) lives
here because it is checked against the same revisions.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, cast

from sqlalchemy import Connection, Table, case, func, select

from rpdstore.db.history import (
    SELECTION,
    Key,
    RobotState,
    State,
    TableState,
    change_t,
    changeset_t,
    current_state,
    load_state,
    robot_states,
    table_states,
)
from rpdstore.db.load import _chunks, selected_name
from rpdstore.errors import NotFoundError, StaleError
from rpdstore.model import Fleet, OpaqueTable

from . import schema


@dataclass(frozen=True, slots=True)
class ChangesetInfo:
    id: int
    created_at: datetime
    actor: str
    message: str
    command: str
    source: str | None
    reverts: int | None
    robots: int  # robots touched
    tables: int  # unbound opaque tables touched
    selection: bool

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "time": self.created_at.isoformat(),
            "actor": self.actor,
            "message": self.message,
            "command": self.command,
            "source": self.source,
            "reverts": self.reverts,
            "robots": self.robots,
            "tables": self.tables,
            "selection": self.selection,
        }


def latest(conn: Connection) -> int:
    """The newest changeset's id (0: none yet)."""
    return int(conn.execute(select(func.coalesce(func.max(changeset_t.c.id), 0))).scalar_one())


def changesets(
    conn: Connection, *, robot: str | None = None, ids: Sequence[int] | None = None
) -> list[ChangesetInfo]:
    """Changesets, newest first (those touching ``robot``, or of ``ids``, if given)."""
    source_t = cast(Table, schema.SourceFile.__table__)
    counting = select(
        change_t.c.changeset_id.label("cs"),
        func.sum(case((change_t.c.scope == "robot", 1), else_=0)).label("robots"),
        func.sum(case((change_t.c.scope == "table", 1), else_=0)).label("tables"),
        func.sum(case((change_t.c.scope == "selection", 1), else_=0)).label("sel"),
    ).group_by(change_t.c.changeset_id)
    # Count only the changesets asked for, not the whole history's changes.
    touched = select(change_t.c.changeset_id).where(
        change_t.c.scope == "robot", change_t.c.key == robot
    )
    if robot is not None:
        counting = counting.where(change_t.c.changeset_id.in_(touched))
    if ids is not None:
        counting = counting.where(change_t.c.changeset_id.in_(list(ids)))
    counts = counting.subquery()
    q = (
        select(
            changeset_t.c.id,
            changeset_t.c.created_at,
            changeset_t.c.actor,
            changeset_t.c.message,
            changeset_t.c.command,
            source_t.c.path,
            changeset_t.c.reverts,
            counts.c.robots,
            counts.c.tables,
            counts.c.sel,
        )
        .join(counts, counts.c.cs == changeset_t.c.id)
        .outerjoin(source_t, source_t.c.id == changeset_t.c.source_file_id)
        .order_by(changeset_t.c.id.desc())
    )
    if robot is not None:
        q = q.where(changeset_t.c.id.in_(touched))
    if ids is not None:
        q = q.where(changeset_t.c.id.in_(list(ids)))
    return [
        ChangesetInfo(int(i), at, actor, msg, cmd, path, rev, int(r or 0), int(t or 0), bool(s))
        for i, at, actor, msg, cmd, path, rev, r, t, s in conn.execute(q)
    ]


#: The largest id a changeset can have (a 64-bit INTEGER on both backends).
MAX_CHANGESET = 2**63 - 1


def changeset(conn: Connection, cs: int) -> ChangesetInfo:
    # An id past 64 bits cannot be in the store, and the drivers refuse to bind it.
    found = changesets(conn, ids=[cs]) if 0 <= cs <= MAX_CHANGESET else []
    if not found:
        top = latest(conn)
        known = f"changesets are 1..{top}" if top else "the store has no history yet"
        raise NotFoundError(f"no changeset {cs} ({known})")
    return found[0]


def touched(conn: Connection, cs: int, robots: Sequence[str] | None = None) -> dict[Key, State]:
    """What changeset ``cs`` touched, each with its state before ``cs`` (of the robots,
    only ``robots`` if given)."""
    c = change_t.c
    q = select(c.scope, c.key, c.before).where(c.changeset_id == cs)
    if robots is None:
        rows = list(conn.execute(q))
    else:
        rows = list(conn.execute(q.where(c.scope != "robot")))
        for chunk in _chunks(list(robots)):
            rows += conn.execute(q.where(c.scope == "robot", c.key.in_(chunk))).all()
    return {(scope, key): load_state(scope, key, b) for scope, key, b in rows}


def states_after(
    conn: Connection, cs: int, keys: Iterable[Key], now: Mapping[Key, State] | None = None
) -> dict[Key, State]:
    """The state of each of ``keys`` right after changeset ``cs`` (and so at ``cs``).

    ``now``: their current states, if the caller has them (not read again).
    """
    keys = list(keys)
    later = _first_after(conn, cs, keys)
    if now is not None:
        return {k: later[k] if k in later else now[k] for k in keys}
    out: dict[Key, State] = {}
    missing = [k for k in keys if k not in later]
    robots = robot_states(conn, [k for s, k in missing if s == "robot"])
    tables = table_states(conn, [k for s, k in missing if s == "table"])
    for k in keys:
        if k in later:
            out[k] = later[k]
        elif k[0] == "robot":
            out[k] = robots.get(k[1])
        elif k[0] == "table":
            out[k] = tables.get(k[1])
        elif k == SELECTION:
            out[k] = selected_name(conn)
        else:  # a profile, or a robot's layering
            out[k] = current_state(conn, k)
    return out


def _first_after(conn: Connection, cs: int, keys: Sequence[Key] | None) -> dict[Key, State]:
    """For each key changed after ``cs`` (of ``keys``, or any): its first change's before."""
    q = (
        select(change_t.c.scope, change_t.c.key, change_t.c.before)
        .where(change_t.c.changeset_id > cs)
        .order_by(change_t.c.changeset_id.desc())
    )
    rows: list[Any] = []
    if keys is None:
        rows = list(conn.execute(q))
    else:
        by_scope: dict[str, list[str]] = {}
        for scope, key in keys:
            by_scope.setdefault(scope, []).append(key)
        for scope, names in by_scope.items():
            for chunk in _chunks(names):
                part = q.where(change_t.c.scope == scope, change_t.c.key.in_(chunk))
                rows += conn.execute(part).all()
    out: dict[Key, State] = {}
    # Newest first: the last write for a key is its earliest change after cs.
    for scope, key, before in rows:
        out[(scope, key)] = before
    return {k: load_state(k[0], k[1], cast(str | None, b)) for k, b in out.items()}


def changed_after(conn: Connection, cs: int, keys: Iterable[Key]) -> tuple[int, ...]:
    """The changesets after ``cs`` that touched any of ``keys``, oldest first."""
    by_scope: dict[str, list[str]] = {}
    for scope, key in keys:
        by_scope.setdefault(scope, []).append(key)
    found: set[int] = set()
    for scope, names in by_scope.items():
        for chunk in _chunks(names):
            q = select(change_t.c.changeset_id).where(
                change_t.c.changeset_id > cs, change_t.c.scope == scope, change_t.c.key.in_(chunk)
            )
            found.update(int(i) for i in conn.execute(q.distinct()).scalars())
    return tuple(sorted(found))


def robot_revisions(conn: Connection, names: Sequence[str]) -> dict[str, int]:
    """Each named robot's revision: the newest changeset that touched it (0: none yet).

    A name that is no robot now still gets one (its removal, if it had any):
    so a stale writer who removes a robot another editor removed first is told.
    """
    c = change_t.c
    out = dict.fromkeys(names, 0)
    for chunk in _chunks(list(out)):
        q = (
            select(c.key, func.max(c.changeset_id))
            .where(c.scope == "robot", c.key.in_(chunk))
            .group_by(c.key)
        )
        out.update({key: int(cs) for key, cs in conn.execute(q)})
    return out


#: A part of a robot a write can be based on: ``("params",)`` (all its parameters),
#: ``("settings", module, alias)`` or ``("table", name)`` (an opaque table it carries).
Part = tuple[str, ...]


def part_of(state: RobotState, part: Part) -> object:
    """What ``part`` of a robot holds (None: the robot has no such table)."""
    robot = state.robot
    if part == ("params",):
        return robot.params
    if part[0] == "settings" and len(part) == 3:
        return next((s.config for s in robot.settings if (s.module, s.alias) == part[1:]), None)
    if part[0] == "table" and len(part) == 2:
        return next((t for t in state.opaque if t.name == part[1]), None)
    raise ValueError(f"no such part of a robot: {part!r}")


@dataclass(frozen=True, slots=True)
class Expect:
    """What a guarded write was based on: robot revisions, and/or the store's revision.

    ``parts`` guards a write per table: ``{robot: (revision, parts)}`` passes
    when each of those parts of the robot is what it was at that revision,
    whatever else of the robot changed since (the editor's settings form is
    based on one settings table, not on the whole robot).  A robot that is gone,
    or was not there at that revision, fails it.

    Checked inside the write's transaction (after its lock), so two writers
    based on the same revision cannot both pass: the second gets StaleError.
    """

    robots: Mapping[str, int] = field(default_factory=dict)
    store: int | None = None
    parts: Mapping[str, tuple[int, Sequence[Part]]] = field(default_factory=dict)

    def check(self, conn: Connection) -> None:
        if self.store is not None:
            now = latest(conn)
            if now != self.store:
                raise StaleError(None, self.store, now)
        if self.robots:
            now_robots = robot_revisions(conn, list(self.robots))
            for name, rev in self.robots.items():
                if now_robots[name] != rev:
                    raise StaleError(name, rev, now_robots[name])
        if self.parts:
            now_robots = robot_revisions(conn, list(self.parts))
            for name, (rev, parts) in self.parts.items():
                if now_robots[name] != rev and not _same_parts(conn, name, rev, parts):
                    raise StaleError(name, rev, now_robots[name])


def _same_parts(conn: Connection, name: str, rev: int, parts: Sequence[Part]) -> bool:
    """Whether each of ``parts`` of robot ``name`` is now what it was at ``rev``."""
    was = states_after(conn, rev, [("robot", name)])[("robot", name)]
    now = robot_states(conn, [name]).get(name)
    if not isinstance(was, RobotState) or now is None:
        return False
    return all(part_of(was, p) == part_of(now, p) for p in parts)


def robot_at(conn: Connection, name: str, cs: int) -> RobotState | None:
    """Robot ``name`` as it was right after changeset ``cs`` (None: not there then)."""
    state = states_after(conn, cs, [("robot", name)])[("robot", name)]
    return state if isinstance(state, RobotState) else None


def last_changes(conn: Connection, since: int) -> dict[Key, int]:
    """Everything changed after changeset ``since``, with the newest changeset that did."""
    c = change_t.c
    q = (
        select(c.scope, c.key, func.max(c.changeset_id))
        .where(c.changeset_id > since)
        .group_by(c.scope, c.key)
    )
    return {(scope, key): int(cs) for scope, key, cs in conn.execute(q)}


def fleet_at(conn: Connection, cs: int) -> Fleet:
    """The whole store as it was right after changeset ``cs``."""
    if cs:
        changeset(conn, cs)  # NotFoundError for an unknown id
    robots: dict[str, RobotState | None] = dict(robot_states(conn))
    tables: dict[str, TableState | None] = dict(table_states(conn))
    selected: str | None = selected_name(conn)
    for (scope, key), state in _first_after(conn, cs, None).items():
        if scope == "robot":
            robots[key] = cast(RobotState | None, state)
        elif scope == "table":
            tables[key] = cast(TableState | None, state)
        elif (scope, key) == SELECTION:
            selected = cast(str | None, state)
    return states_to_fleet(robots, tables, selected)


def states_to_fleet(
    robots: Mapping[str, RobotState | None],
    tables: Mapping[str, TableState | None],
    selected: str | None,
) -> Fleet:
    """A Fleet of robot and table states, in their positions' order."""
    big = 1 << 62
    live = [(n, s) for n, s in robots.items() if s is not None]
    live.sort(key=lambda item: big if item[1].position is None else item[1].position)
    opaque: list[tuple[int, OpaqueTable]] = []
    for _n, s in live:
        opaque += [(big if pos is None else pos, t) for t, pos in s.tables]
    opaque += [
        (big if s.position is None else s.position, s.table)
        for s in tables.values()
        if s is not None
    ]
    opaque.sort(key=lambda item: item[0])
    return Fleet(tuple(s.robot for _n, s in live), selected, tuple(t for _p, t in opaque))
