"""Changesets: what every write found before it touched something, and states in the past.

Each write records, once per thing it touches, that thing's *before* image: a
robot (scope "robot": with its parameters, settings and the opaque tables that
travel with it), an opaque table bound to no robot ("table") or the selection
("selection").  Nothing else is needed to know any past state exactly:

* the state of a thing *after* changeset N is the before image of the next
  changeset that touched it, or, if none did, its current rows;
* the whole store at N is the current store with every thing touched after N
  replaced by the before image of its first change after N.

A fresh import so records one small row per robot (before: absent) and the
rows themselves once, which keeps import within its performance targets.
"""

from __future__ import annotations

import getpass
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal, cast

from sqlalchemy import Connection, Table, bindparam, delete, insert, select, update

from rpdstore.db.load import (
    _bulk_insert,
    _chunks,
    _next,
    load_fleet,
    opaque_t,
    param_t,
    robot_ids,
    robot_t,
    selected_name,
    selection_t,
    set_selection,
    settings_t,
    write_settings,
)
from rpdstore.errors import NotFoundError
from rpdstore.layers import Layer
from rpdstore.model import GlobalParam, ModuleSettings, OpaqueTable, Robot

from . import derived, layering, notify, schema

changeset_t = cast(Table, schema.Changeset.__table__)
change_t = cast(Table, schema.Change.__table__)

#: "profile": a profile's layer (key its name); "layers": the profiles a robot inherits
#: and its own layer (key the robot; None: flat), see ``rpdstore.db.layering``.
Scope = Literal["robot", "table", "selection", "profile", "layers"]
Key = tuple[str, str]  # (scope, key)
SELECTION: Key = ("selection", "")


def default_actor() -> str:
    """The OS user, as ``--actor`` defaults to."""
    try:
        return getpass.getuser()
    except Exception:  # no user database entry and no $USER: still record something
        return "unknown"


# -- states and their JSON snapshots ----------------------------------------------------


@dataclass(frozen=True, slots=True)
class RobotState:
    """A robot as the store holds it: the domain robot, its place, its bound opaque tables."""

    robot: Robot
    position: int | None = None  # None: at the end
    tables: tuple[tuple[OpaqueTable, int | None], ...] = ()  # with their positions

    def __eq__(self, other: object) -> bool:  # positions are where, not what
        if not isinstance(other, RobotState):
            return NotImplemented
        return self.robot == other.robot and self.opaque == other.opaque

    def __hash__(self) -> int:
        return hash((self.robot, self.opaque))

    @property
    def opaque(self) -> tuple[OpaqueTable, ...]:
        return tuple(t for t, _pos in self.tables)


@dataclass(frozen=True, slots=True)
class TableState:
    """An opaque table bound to no robot, with its place."""

    table: OpaqueTable
    position: int | None = None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TableState):
            return NotImplemented
        return self.table == other.table

    def __hash__(self) -> int:
        return hash(self.table)


# str: the selected robot's name
State = RobotState | TableState | str | Layer | layering.Layering | None


def _dumps(obj: Any) -> str:
    # ASCII-only JSON: lone surrogates and NUL survive as \\u escapes on both backends.
    return json.dumps(obj, ensure_ascii=True, separators=(",", ":"))


def _table_json(t: OpaqueTable, pos: int | None) -> list[Any]:
    return [t.name, list(t.fields), [list(r) for r in t.records], t.encoding, pos]


def _table_of(item: list[Any], robot: str | None) -> tuple[OpaqueTable, int | None]:
    name, fields, records, enc, pos = item
    return OpaqueTable(name, tuple(fields), tuple(tuple(r) for r in records), enc, robot), pos


def dump_state(scope: str, state: State) -> str | None:
    if state is None:
        return None
    if scope == "robot":
        assert isinstance(state, RobotState)
        r = state.robot
        return _dumps(
            {
                "position": state.position,
                "encoding": r.encoding,
                "params": [list(p) for p in r.params],
                "settings": [list(s) for s in r.settings],
                "tables": [_table_json(t, pos) for t, pos in state.tables],
            }
        )
    if scope == "table":
        assert isinstance(state, TableState)
        return _dumps(_table_json(state.table, state.position))
    if scope == "profile":
        assert isinstance(state, Layer)
        return layering.dump_profile(state)
    if scope == "layers":
        assert isinstance(state, layering.Layering)
        return layering.dump_layering(state)
    assert isinstance(state, str)
    return _dumps(state)


def load_state(scope: str, key: str, text: str | None) -> State:
    if text is None:
        return None
    data = json.loads(text)
    if scope == "robot":
        robot = Robot(
            key,
            tuple(GlobalParam(n, v) for n, v in data["params"]),
            tuple(ModuleSettings(m, a, c) for m, a, c in data["settings"]),
            data["encoding"],
        )
        tables = tuple(_table_of(t, key) for t in data["tables"])
        return RobotState(robot, data["position"], tables)
    if scope == "table":
        table, pos = _table_of(data, None)
        return TableState(table, pos)
    if scope == "profile":
        return layering.load_profile(key, text)
    if scope == "layers":
        return layering.load_layering(key, text)
    return cast(str, data)


# -- current states ---------------------------------------------------------------------


def robot_states(conn: Connection, names: Iterable[str] | None = None) -> dict[str, RobotState]:
    """The current state of each robot of ``names`` that exists (None: every robot)."""
    wanted = None if names is None else list(dict.fromkeys(names))
    ids: list[int] | None = None
    if wanted is not None:
        known = robot_ids(conn, wanted)
        wanted = [n for n in wanted if n in known]
        if not wanted:
            return {}
        ids = [known[n] for n in wanted]
    fleet = load_fleet(conn, wanted)
    positions = _positions(conn, robot_t, ids)
    table_pos: dict[str, int] = {}
    if any(o.robot is not None for o in fleet.opaque):
        q = select(opaque_t.c.name, opaque_t.c.position).where(opaque_t.c.robot_id.isnot(None))
        table_pos = {name: pos for name, pos in conn.execute(q)}
    bound = fleet.bound()
    return {
        r.name: RobotState(
            r,
            positions.get(r.name),
            tuple((o, table_pos.get(o.name)) for o in bound.get(r.name, ())),
        )
        for r in fleet.robots
    }


def _positions(conn: Connection, table: Table, ids: list[int] | None) -> dict[str, int]:
    q = select(table.c.name, table.c.position)
    if ids is None:
        return dict(conn.execute(q).all())
    out: dict[str, int] = {}
    for chunk in _chunks(ids):
        out.update(conn.execute(q.where(table.c.id.in_(chunk))).all())
    return out


def table_states(conn: Connection, names: Iterable[str] | None = None) -> dict[str, TableState]:
    """The current opaque tables bound to no robot (of ``names``, or all)."""
    cols = (
        opaque_t.c.name,
        opaque_t.c.fields,
        opaque_t.c.records,
        opaque_t.c.encoding,
        opaque_t.c.position,
    )
    q = select(*cols).where(opaque_t.c.robot_id.is_(None)).order_by(opaque_t.c.position)
    rows: list[Any] = []
    if names is None:
        rows = list(conn.execute(q))
    else:
        for chunk in _chunks(list(dict.fromkeys(names))):
            rows += conn.execute(q.where(opaque_t.c.name.in_(chunk))).all()
    return {
        name: TableState(OpaqueTable(name, tuple(f), tuple(tuple(r) for r in recs), enc), pos)
        for name, f, recs, enc, pos in rows
    }


def current_state(conn: Connection, key: Key) -> State:
    scope, name = key
    if scope == "robot":
        return robot_states(conn, [name]).get(name)
    if scope == "table":
        return table_states(conn, [name]).get(name)
    if scope == "profile":
        return layering.read_profiles(conn, [name]).get(name)
    if scope == "layers":
        return layering.layerings(conn, [name]).get(name)
    return selected_name(conn)


# -- recording --------------------------------------------------------------------------

#: Built once: a bulk import writes one changeset per file.
_NEW_CHANGESET = (
    insert(changeset_t)
    .values(
        {
            c: bindparam(c)
            for c in ("created_at", "actor", "message", "command", "source_file_id", "reverts")
        }
    )
    .returning(changeset_t.c.id)
)
# PostgreSQL: the INSERT announces the changeset too (``notify.announced``).
_NEW_CHANGESET_ANNOUNCED = _NEW_CHANGESET.returning(notify.announced(changeset_t.c.id))


class Recorder:
    """Collects the before image of everything one write touches (first touch wins)."""

    def __init__(self) -> None:
        self.before: dict[Key, str | None] = {}

    def __bool__(self) -> bool:
        return bool(self.before)

    def robots(self, conn: Connection, names: Iterable[str]) -> None:
        todo = [n for n in dict.fromkeys(names) if ("robot", n) not in self.before]
        if not todo:
            return
        states = robot_states(conn, todo)
        for n in todo:
            self.before[("robot", n)] = dump_state("robot", states.get(n))

    def robots_known(self, states: Mapping[str, RobotState | None]) -> None:
        """Robots whose current states the caller has just read (not read again)."""
        for n, state in states.items():
            if ("robot", n) not in self.before:
                self.before[("robot", n)] = dump_state("robot", state)

    def new_robots(self, names: Iterable[str]) -> None:
        """Robots known not to exist (no lookup): a fresh import's robots."""
        for n in names:
            self.before.setdefault(("robot", n), None)

    def tables(self, conn: Connection, names: Iterable[str]) -> None:
        todo = [n for n in dict.fromkeys(names) if ("table", n) not in self.before]
        if not todo:
            return
        states = table_states(conn, todo)
        for n in todo:
            self.before[("table", n)] = dump_state("table", states.get(n))

    def new_tables(self, names: Iterable[str]) -> None:
        for n in names:
            self.before.setdefault(("table", n), None)

    def profiles(self, conn: Connection, names: Iterable[str]) -> None:
        todo = [n for n in dict.fromkeys(names) if ("profile", n) not in self.before]
        if todo:
            now = layering.read_profiles(conn, todo)
            for n in todo:
                self.before[("profile", n)] = layering.dump_profile(now.get(n))

    def layerings(
        self,
        conn: Connection,
        robots: Iterable[str],
        known: Mapping[str, layering.Layering] | None = None,
    ) -> None:
        """Record the layerings of ``robots``; ``known``: all the store's, just read by
        the caller (a robot not in it is flat), so not read again."""
        todo = [n for n in dict.fromkeys(robots) if ("layers", n) not in self.before]
        if todo:
            now = layering.layerings(conn, todo) if known is None else known
            for n in todo:
                self.before[("layers", n)] = layering.dump_layering(now.get(n))

    def selection(self, conn: Connection) -> None:
        self.selection_was(selected_name(conn))

    def selection_was(self, name: str | None) -> None:
        """The selection before this write, when the caller already knows it."""
        self.before.setdefault(SELECTION, dump_state("selection", name))

    def commit(
        self,
        conn: Connection,
        *,
        command: str,
        actor: str | None,
        message: str,
        source_file_id: int | None = None,
        reverts: int | None = None,
    ) -> int | None:
        """Write the changeset and its changes; None (nothing written) if nothing was touched."""
        if not self.before:
            return None
        # On PostgreSQL the INSERT also announces it to listeners (``rpdstore.db.notify``).
        postgresql = conn.dialect.name == "postgresql"
        cs = conn.execute(
            _NEW_CHANGESET_ANNOUNCED if postgresql else _NEW_CHANGESET,
            {
                "created_at": datetime.now(UTC),
                "actor": actor or default_actor(),
                "message": message,
                "command": command,
                "source_file_id": source_file_id,
                "reverts": reverts,
            },
        ).scalar_one()  # the id; on PostgreSQL the NOTIFY's void follows it
        _bulk_insert(
            conn,
            change_t,
            ("changeset_id", "scope", "key", "before"),
            ((cs, scope, key, before) for (scope, key), before in self.before.items()),
        )
        return int(cs)


# -- writing states ---------------------------------------------------------------------


_UPDATE_ROBOT = {
    with_position: update(robot_t)
    .where(robot_t.c.id == bindparam("b_id"))
    .values(
        encoding=bindparam("b_encoding"),
        **({"position": bindparam("b_pos")} if with_position else {}),
    )
    for with_position in (True, False)
}


def put_robots(
    conn: Connection,
    states: Mapping[str, RobotState | None],
    rec: Recorder,
    *,
    reconcile_layers: bool = True,
    known: Mapping[str, RobotState] | None = None,
) -> None:
    """Make each named robot exactly ``states[name]`` (None: no such robot), recording it.

    An existing robot keeps its id (and so the selection and its provenance);
    a state's position is used where given.  ``known``: the current states of
    robots the caller has just read (recorded as they are, not read again).
    """
    if not states:
        return
    if known:
        rec.robots_known({n: known[n] for n in states if n in known})
    rec.robots(conn, states)
    ids = robot_ids(conn, list(states))
    gone = [ids[n] for n, s in states.items() if s is None and n in ids]
    if gone:
        # The delete cascades to a layered robot's profiles and own layer: recorded, so
        # that a revert brings the robot back layered.
        layered = layering.layerings(conn, [n for n, s in states.items() if s is None])
        if layered:
            rec.layerings(conn, list(layered))
        sel = selected_name(conn)
        if sel is not None and sel in states and states[sel] is None:
            rec.selection(conn)
        for chunk in _chunks(gone):
            conn.execute(delete(robot_t).where(robot_t.c.id.in_(chunk)))
    kept = {n: s for n, s in states.items() if s is not None}
    if not kept:
        return
    old = [ids[n] for n in kept if n in ids]
    for chunk in _chunks(old):
        for t in (param_t, settings_t, opaque_t):
            conn.execute(delete(t).where(t.c.robot_id.in_(chunk)))
        derived.clear(conn, chunk)
    next_id = _next(conn, robot_t.c.id, start=1)
    next_pos = _next(conn, robot_t.c.position)
    next_opos = _next(conn, opaque_t.c.position)
    # A robot coming back finds its place taken if, after it left as the last one,
    # a new robot was given that position: two robots at one place would leave the
    # RPD_list order to chance, so it goes at the end instead.
    wanted = [s.position for n, s in kept.items() if n not in ids and s.position is not None]
    taken: set[int] = set()
    for chunk in _chunks(wanted):
        q = select(robot_t.c.position).where(robot_t.c.position.in_(chunk))
        taken.update(conn.execute(q).scalars())
    new_rows: list[tuple[Any, ...]] = []
    updates: dict[bool, list[dict[str, Any]]] = {True: [], False: []}  # by: position given
    for name, s in kept.items():
        if name in ids:
            values = {"b_id": ids[name], "b_encoding": s.robot.encoding, "b_pos": s.position}
            updates[s.position is not None].append(values)
        else:
            pos = s.position
            if pos is None or pos in taken:
                pos, next_pos = next_pos, next_pos + 1
            ids[name] = next_id
            new_rows.append((next_id, name, pos, s.robot.encoding))
            next_id += 1
    for with_position, rows in updates.items():
        if rows:  # one executemany, not an UPDATE per robot (2,000 of them took 3 s)
            conn.execute(_UPDATE_ROBOT[with_position], rows)
    _bulk_insert(conn, robot_t, ("id", "name", "position", "encoding"), new_rows)
    _bulk_insert(
        conn,
        param_t,
        ("robot_id", "position", "name", "value"),
        (
            (ids[n], i, p.name, p.value)
            for n, s in kept.items()
            for i, p in enumerate(s.robot.params)
        ),
    )
    write_settings(conn, ((ids[n], s.robot, s.opaque) for n, s in kept.items()))
    rows = []
    for n, s in kept.items():
        for table, pos in s.tables:
            if pos is None:
                pos, next_opos = next_opos, next_opos + 1
            rows.append(_opaque_row(table, pos, ids[n]))
    if rows:
        conn.execute(insert(opaque_t), rows)
    if reconcile_layers:  # not when the states are what the robots' layers merge to
        from .layered_writes import reconcile  # it writes through this module

        reconcile(conn, list(kept), rec)


def _opaque_row(t: OpaqueTable, pos: int, robot_id: int | None) -> dict[str, Any]:
    return {
        "name": t.name,
        "position": pos,
        "fields": list(t.fields),
        "records": [list(r) for r in t.records],
        "encoding": t.encoding,
        "robot_id": robot_id,
    }


def put_tables(conn: Connection, states: Mapping[str, TableState | None], rec: Recorder) -> None:
    """Make each named unbound opaque table exactly ``states[name]`` (None: none)."""
    if not states:
        return
    rec.tables(conn, states)
    for chunk in _chunks(list(states)):
        conn.execute(
            delete(opaque_t).where(opaque_t.c.name.in_(chunk), opaque_t.c.robot_id.is_(None))
        )
    next_opos = _next(conn, opaque_t.c.position)
    rows = []
    for s in states.values():
        if s is None:
            continue
        pos = s.position
        if pos is None:
            pos, next_opos = next_opos, next_opos + 1
        rows.append(_opaque_row(s.table, pos, None))
    if rows:
        conn.execute(insert(opaque_t), rows)
    # An unbound table may be a stored robot's device table (by its name).
    derived.refresh_devices(conn, derived.device_table_robots(states), _bulk_insert)


def put_selection(conn: Connection, name: str | None, rec: Recorder) -> None:
    if selected_name(conn) == name:
        return
    rec.selection(conn)
    if name is None:
        conn.execute(delete(selection_t))
    else:
        rid = conn.execute(select(robot_t.c.id).where(robot_t.c.name == name)).scalar()
        if rid is None:
            raise NotFoundError(f"cannot select {name!r}: no such robot")
        set_selection(conn, int(rid))


def put_state(conn: Connection, states: Mapping[Key, State], rec: Recorder) -> None:
    """Write a mixed set of states: table removals, robots, other tables, the selection.

    Removals go first: a table name may pass from an unbound table to a robot's
    own (or back) in one write, and names are unique.
    """
    tables = {k: cast(TableState | None, s) for (scope, k), s in states.items() if scope == "table"}
    profiles = {k: cast(Layer | None, s) for (scope, k), s in states.items() if scope == "profile"}
    from .layered_writes import (  # they write through this module
        profiles_written,
        put_layerings,
        put_profiles,
    )

    put_profiles(conn, {k: s for k, s in profiles.items() if s is not None}, rec)
    put_tables(conn, {k: s for k, s in tables.items() if s is None}, rec)
    put_robots(
        conn,
        {k: cast(RobotState | None, s) for (scope, k), s in states.items() if scope == "robot"},
        rec,
    )
    put_tables(conn, {k: s for k, s in tables.items() if s is not None}, rec)
    if SELECTION in states:
        put_selection(conn, cast(str | None, states[SELECTION]), rec)
    chains = {k: x for (scope, k), x in states.items() if scope == "layers"}
    put_layerings(conn, cast(dict[str, layering.Layering | None], chains), rec)
    if profiles:  # robots that joined a profile since: from the profile as it now is
        written = {k for scope, k in states if scope == "robot"}
        profiles_written(conn, [k for k, x in profiles.items() if x is not None], written, rec)
    put_profiles(conn, {k: s for k, s in profiles.items() if s is None}, rec)
