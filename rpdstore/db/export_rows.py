"""What an export writes, read a batch of robots at a time (``rpdstore.export_stream``).

:func:`current_rows` and :func:`rows_at` list the robots and opaque tables an
export holds, names only (a few megabytes at 20,000 robots); their contents are
read later, a batch at a time, by :func:`robot_contents` and
:func:`table_contents`, so that no export holds the whole fleet.

A robot's parameters and settings are read through the driver itself: the
rows of a 20,000-robot store went through SQLAlchemy's result processing in
twice the time (measured: 0.88 s against 0.44 s).  The ids in their ``IN``
lists are our own integers, written into the SQL; text columns go through
``engine.text_codec`` as SQLAlchemy's ``FileText`` would have sent them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import Connection, Select, func, select

from rpdstore.db.engine import text_codec
from rpdstore.db.history import (
    SELECTION,
    RobotState,
    TableState,
    _table_of,
    change_t,
    load_state,
)
from rpdstore.db.load import (
    _chunks,
    opaque_t,
    param_t,
    robot_rows,
    robot_t,
    selected_name,
    settings_t,
)
from rpdstore.db.timeline import changeset
from rpdstore.errors import NotFoundError
from rpdstore.model import OpaqueTable, Robot
from rpdstore.suggest import did_you_mean

Params = list[tuple[str, str]]  # (name, value) in record order
Settings = list[tuple[str, str, str]]  # (module, alias, config)


@dataclass(frozen=True, slots=True)
class RobotRef:
    """A robot an export writes: a row of the store now (``id``), or as history holds it:
    in memory (``state``), or as the ``before`` of its change in changeset ``history``,
    read with the robot's batch (``tables``: its own tables there, for the count)."""

    name: str
    encoding: str
    id: int | None = None
    state: Robot | None = None
    history: int | None = None
    tables: int = 0


@dataclass(frozen=True, slots=True)
class TableRef:
    """An opaque table an export writes: a row of the store now (``id``), or from history."""

    name: str
    encoding: str
    robot: str | None  # the robot it travels with
    id: int | None = None
    table: OpaqueTable | None = None


@dataclass(frozen=True, slots=True)
class ExportRows:
    """The robots (in their order) and opaque tables (in theirs) of an export, and the
    selection of the store (now, or at the changeset)."""

    robots: tuple[RobotRef, ...]
    opaque: tuple[TableRef, ...]
    selected: str | None
    whole: bool  # every robot of the store now: counts need no IN lists


def current_rows(conn: Connection, robots: Sequence[str] | None = None) -> ExportRows:
    """The store now (or ``robots``, with the opaque tables that travel with them), as
    ``load_fleet`` reads it; unknown robot names raise :class:`NotFoundError`."""
    rows = robot_rows(conn, robots)
    name_of = {rid: name for rid, name, _enc, _pos in rows}
    refs = tuple(RobotRef(name, enc, rid) for rid, name, enc, _pos in rows)
    oq = select(opaque_t.c.id, opaque_t.c.name, opaque_t.c.encoding, opaque_t.c.robot_id)
    opaque = tuple(
        TableRef(name, enc, name_of.get(rid) if rid is not None else None, oid)
        for oid, name, enc, rid in conn.execute(oq.order_by(opaque_t.c.position))
        if robots is None or rid in name_of
    )
    return ExportRows(refs, opaque, selected_name(conn), robots is None)


def rows_at(conn: Connection, cs: int, robots: Sequence[str] | None = None) -> ExportRows:
    """The store as it was right after changeset ``cs``, as ``timeline.fleet_at`` gives it
    (narrowed to ``robots``, with the tables that travel with them, if given).

    The robots changed since are refs to the change whose ``before`` holds
    them, read again with their batch (each is parsed once here, for its
    position, encoding and table count; the tables travelling with it are
    kept); the others are rows of the store now, as :func:`current_rows`'.
    Unbound tables changed since are held as history recorded them.
    """
    if cs:
        changeset(conn, cs)  # NotFoundError for an unknown id
    now = current_rows(conn)
    big = 1 << 62
    # Slots as fleet_at's dicts have them: the store's robots in order, then the
    # robots only history knows; a stable sort by position then orders them alike.
    positions = dict(conn.execute(select(robot_t.c.name, robot_t.c.position)).all())
    slots: dict[str, tuple[int, RobotRef, tuple[TableRef, ...]] | None] = {}
    bound_now: dict[str, list[TableRef]] = {}
    for t in now.opaque:
        if t.robot is not None:
            bound_now.setdefault(t.robot, []).append(t)
    for r in now.robots:
        slots[r.name] = (positions[r.name], r, tuple(bound_now.get(r.name, ())))
    unbound: dict[str, tuple[int, TableRef] | None] = {}
    opaque_pos = dict(conn.execute(select(opaque_t.c.name, opaque_t.c.position)).all())
    for t in now.opaque:
        if t.robot is None:
            unbound[t.name] = (opaque_pos[t.name], t)
    selected = now.selected
    for scope, key, chg, before in conn.execute(_first_changes(cs)):
        if scope == "robot":
            if before is None:
                slots[key] = None
                continue
            # Only what orders and counts it, and the tables that travel with it (few):
            # its parameters and settings are read again with its batch.
            data = json.loads(before)
            tables = tuple(
                TableRef(o.name, o.encoding, key, table=o)
                for o, _pos in (_table_of(t, key) for t in data["tables"])
            )
            own = len(data["settings"]) + (1 if data["params"] else 0)
            ref = RobotRef(key, data["encoding"], history=int(chg), tables=own)
            pos = big if data["position"] is None else int(data["position"])
            slots[key] = (pos, ref, tables)
            continue
        state = load_state(scope, key, before)
        if scope == "table":
            if state is None:
                unbound[key] = None
                continue
            ts = cast(TableState, state)
            pos = big if ts.position is None else ts.position
            unbound[key] = (pos, TableRef(key, ts.table.encoding, None, table=ts.table))
        elif (scope, key) == SELECTION:
            selected = cast(str | None, state)
    live = sorted((s for s in slots.values() if s is not None), key=lambda s: s[0])
    if robots is not None:
        known = [s[1].name for s in live]
        present = set(known)
        missing = [n for n in robots if n not in present]
        if missing:
            raise NotFoundError(
                f"unknown robot {missing[0]!r} at that changeset{did_you_mean(missing[0], known)}"
            )
        keep = set(robots)
        live = [s for s in live if s[1].name in keep]
    # Bound tables' positions only order them among themselves: an export sorts by name.
    opaque = [t for s in live for t in s[2]]
    if robots is None:
        opaque += [t for _p, t in sorted((u for u in unbound.values() if u), key=lambda u: u[0])]
    return ExportRows(tuple(s[1] for s in live), tuple(opaque), selected, False)


def _first_changes(cs: int) -> Select[Any]:
    """Each thing changed after changeset ``cs``, once: its first change after it (whose
    ``before`` is its state at ``cs``), newest first as ``timeline._first_after`` has them."""
    c, later = change_t.c, change_t.alias("later")
    first = (
        select(func.min(later.c.changeset_id))
        .where(
            later.c.scope == c.scope,
            later.c.key == c.key,
            later.c.changeset_id > cs,
        )
        .scalar_subquery()
    )
    return (
        select(c.scope, c.key, c.changeset_id, c.before)
        .where(c.changeset_id > cs, c.changeset_id == first)
        .order_by(c.changeset_id.desc())
    )


def _fetch(conn: Connection, sql: str) -> list[Any]:
    raw = conn.connection.dbapi_connection
    assert raw is not None
    cur = raw.cursor()
    try:
        cur.execute(sql)
        return list(cur.fetchall())
    finally:
        cur.close()


def robot_contents(conn: Connection, refs: Sequence[RobotRef]) -> list[tuple[Params, Settings]]:
    """Each robot's parameters and settings (settings in the store's order)."""
    ids = [r.id for r in refs if r.id is not None]
    params: dict[int, Params] = {}
    settings: dict[int, Settings] = {}
    codec = text_codec(conn.dialect)
    for chunk in _chunks(ids):
        in_list = ",".join(str(int(i)) for i in chunk)
        p_rows = _fetch(
            conn,
            f"SELECT robot_id, name, value FROM {param_t.name} WHERE robot_id IN ({in_list}) "
            "ORDER BY robot_id, position",
        )
        s_rows = _fetch(
            conn,
            f"SELECT robot_id, module, alias, config FROM {settings_t.name} "
            f"WHERE robot_id IN ({in_list}) ORDER BY id",
        )
        if codec is not None:
            dec = codec[1]
            p_rows = [(rid, dec(k), dec(v)) for rid, k, v in p_rows]
            s_rows = [(rid, dec(m), dec(a), dec(c)) for rid, m, a, c in s_rows]
        for rid, k, v in p_rows:
            got = params.get(rid)
            if got is None:
                params[rid] = [(k, v)]
            else:
                got.append((k, v))
        for rid, m, a, c in s_rows:
            gots = settings.get(rid)
            if gots is None:
                settings[rid] = [(m, a, c)]
            else:
                gots.append((m, a, c))
    from_history = _history_robots(conn, [r for r in refs if r.history is not None])
    out: list[tuple[Params, Settings]] = []
    for r in refs:
        if r.history is not None:
            robot = from_history[r.name]
            out.append(
                (
                    [(p.name, p.value) for p in robot.params],
                    [(s.module, s.alias, s.config) for s in robot.settings],
                )
            )
        elif r.state is not None:
            out.append(
                (
                    [(p.name, p.value) for p in r.state.params],
                    [(s.module, s.alias, s.config) for s in r.state.settings],
                )
            )
        else:
            assert r.id is not None
            out.append((params.get(r.id, []), settings.get(r.id, [])))
    return out


def _history_robots(conn: Connection, refs: Sequence[RobotRef]) -> dict[str, Robot]:
    """The robots of ``refs`` as the ``before`` of their changes holds them."""
    by_change: dict[int, list[str]] = {}
    for r in refs:
        assert r.history is not None
        by_change.setdefault(r.history, []).append(r.name)
    out: dict[str, Robot] = {}
    c = change_t.c
    for chg, names in by_change.items():
        for chunk in _chunks(names):
            q = select(c.key, c.before).where(
                c.changeset_id == chg, c.scope == "robot", c.key.in_(chunk)
            )
            for key, before in conn.execute(q):
                out[key] = cast(RobotState, load_state("robot", key, before)).robot
    return out


def table_contents(conn: Connection, refs: Sequence[TableRef]) -> list[OpaqueTable]:
    """Each opaque table whole (few and small as a rule: read through SQLAlchemy)."""
    found: dict[int, OpaqueTable] = {}
    ids = [t.id for t in refs if t.id is not None and t.table is None]
    cols = (
        opaque_t.c.id,
        opaque_t.c.name,
        opaque_t.c.fields,
        opaque_t.c.records,
        opaque_t.c.encoding,
    )
    for chunk in _chunks(ids):
        for oid, name, fields, records, enc in conn.execute(
            select(*cols).where(opaque_t.c.id.in_(chunk))
        ):
            found[oid] = OpaqueTable(name, tuple(fields), tuple(tuple(r) for r in records), enc)
    out: list[OpaqueTable] = []
    for t in refs:
        if t.table is not None:
            out.append(t.table)
        else:
            assert t.id is not None
            o = found[t.id]
            out.append(OpaqueTable(o.name, o.fields, o.records, o.encoding, t.robot))
    return out


def robot_table_count(conn: Connection, rows: ExportRows) -> int:
    """How many tables of their own (``global_params`` and settings) the robots have."""
    n = 0
    ids: list[int] = []
    for r in rows.robots:
        if r.history is not None:
            n += r.tables
        elif r.state is not None:
            n += len(r.state.settings) + (1 if r.state.params else 0)
        elif r.id is not None:
            ids.append(r.id)
    settings_n = select(func.count()).select_from(settings_t)
    params_n = select(func.count(func.distinct(param_t.c.robot_id)))
    if rows.whole:
        return (
            n
            + int(conn.execute(settings_n).scalar_one())
            + int(conn.execute(params_n).scalar_one())
        )
    for chunk in _chunks(ids):
        n += int(conn.execute(settings_n.where(settings_t.c.robot_id.in_(chunk))).scalar_one())
        n += int(conn.execute(params_n.where(param_t.c.robot_id.in_(chunk))).scalar_one())
    return n


def robot_table_names(
    conn: Connection, refs: Sequence[RobotRef]
) -> list[tuple[bool, list[tuple[str, str]]]]:
    """Each robot's table names without their contents: (has parameters, (module, alias)s)."""
    ids = [r.id for r in refs if r.id is not None]
    with_params: set[int] = set()
    keys: dict[int, list[tuple[str, str]]] = {}
    for chunk in _chunks(ids):
        pq = select(param_t.c.robot_id).where(param_t.c.robot_id.in_(chunk)).distinct()
        with_params.update(conn.execute(pq).scalars())
        sq = select(settings_t.c.robot_id, settings_t.c.module, settings_t.c.alias)
        for rid, m, a in conn.execute(sq.where(settings_t.c.robot_id.in_(chunk))):
            keys.setdefault(rid, []).append((m, a))
    from_history = _history_robots(conn, [r for r in refs if r.history is not None])
    out: list[tuple[bool, list[tuple[str, str]]]] = []
    for r in refs:
        robot = from_history[r.name] if r.history is not None else r.state
        if robot is not None:
            out.append((bool(robot.params), [(s.module, s.alias) for s in robot.settings]))
        else:
            assert r.id is not None
            out.append((r.id in with_params, keys.get(r.id, [])))
    return out
