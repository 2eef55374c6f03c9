"""The fleet as a table: filtered, sorted and paginated in SQL, with counts over the filter.

:func:`fleet_table` backs the editor's fleet page at any fleet size: the
database filters (name or model text, a name glob, a model, a device type),
counts (by model, by device type), sorts and cuts one page; Python only ever
holds the page's rows.  The queries are SQLAlchemy Core over the tables both
backends share, so the same statements run on SQLite and PostgreSQL.

:func:`selection` gives every robot a filter matches, with their revisions:
what a bulk edit over the filter changes, and what it is guarded by.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Final, Literal, cast, get_args

from sqlalchemy import (
    ColumnElement,
    Connection,
    Select,
    Table,
    and_,
    exists,
    func,
    or_,
    select,
    true,
)

from rpdstore import ini
from rpdstore.db import schema, timeline
from rpdstore.db.history import change_t, changeset_t
from rpdstore.db.load import param_t, robot_t, selected_name, settings_t
from rpdstore.errors import UsageError

device_t = cast(Table, schema.LogicalDevice.__table__)

Sort = Literal["", "name", "model", "settings", "devices", "changed", "actor"]
SORTS: Final[tuple[str, ...]] = get_args(Sort)
#: Robots per page unless asked otherwise, and the most a page shows.
PAGE_SIZE: Final = 100
MAX_PAGE_SIZE: Final = 500
MODEL_PARAM: Final = "model"
#: Characters that make the name filter a glob (as ``rpdstore.edit.choose``'s robot globs).
GLOB_CHARS: Final = "*?"


@dataclass(frozen=True, slots=True)
class FleetFilter:
    """Which robots: ``text`` a substring of the name or model (case-insensitive), or a
    glob of the name when it holds ``*`` or ``?``; ``model`` exactly that model ("" the
    robots without one); ``type`` robots with a device of that type (any case)."""

    text: str = ""
    model: str | None = None
    type: str | None = None

    @property
    def active(self) -> bool:
        return bool(self.text.strip()) or self.model is not None or self.type is not None


@dataclass(frozen=True, slots=True)
class FleetQuery:
    """One page of the table: the filter, the sort ("" store order) and the page (from 1)."""

    filter: FleetFilter = FleetFilter()
    sort: Sort = ""
    desc: bool = False
    page: int = 1
    size: int = PAGE_SIZE


@dataclass(frozen=True, slots=True)
class FleetRow:
    name: str
    model: str  # "" without a model parameter
    settings: int
    devices: int
    selected: bool
    changeset: int | None  # the newest changeset that touched the robot
    changed_at: datetime | None
    actor: str | None


@dataclass(frozen=True, slots=True)
class FleetTable:
    """One page of the filtered, sorted fleet, and counts over every robot the filter matches."""

    query: FleetQuery
    rows: tuple[FleetRow, ...]
    matched: int
    total: int
    page: int  # the page shown: the one asked for, within 1..pages
    pages: int
    by_model: tuple[tuple[str, int], ...]  # (model, robots), most robots first
    #: (type, devices of it, robots with one), most robots first
    by_type: tuple[tuple[str, int, int], ...]


def parse_query(
    text: str = "",
    model: str | None = None,
    type: str | None = None,
    sort: str = "",
    desc: bool = False,
    page: int = 1,
    size: int = PAGE_SIZE,
) -> FleetQuery:
    """A :class:`FleetQuery` from what a user asked (UsageError: an unknown sort)."""
    if sort not in SORTS:
        raise UsageError(f"unknown sort {sort!r}: sort by one of {', '.join(SORTS[1:])}")
    kind = None if type is None or not type.strip() else ini.fold(type.strip())
    return FleetQuery(
        FleetFilter(text.strip(), model, kind),
        cast(Sort, sort),
        desc,
        max(1, page),
        min(max(1, size), MAX_PAGE_SIZE),
    )


# -- the expressions -------------------------------------------------------------------

r = robot_t.c


def _model() -> ColumnElement[Any]:
    """The robot's model: its first ``model`` parameter (any case), as getParam finds it."""
    p = param_t.c
    first = (
        select(p.value)
        .where(p.robot_id == r.id, func.lower(p.name) == MODEL_PARAM)
        .order_by(p.position)
        .limit(1)
        .correlate(robot_t)
        .scalar_subquery()
    )
    return func.coalesce(first, "")


def _count(table: Table) -> ColumnElement[Any]:
    return (
        select(func.count())
        .select_from(table)
        .where(table.c.robot_id == r.id)
        .correlate(robot_t)
        .scalar_subquery()
    )


def _last_change() -> ColumnElement[Any]:
    """The newest changeset that touched the robot (its revision; NULL: none yet)."""
    c = change_t.c
    return (
        select(func.max(c.changeset_id))
        .where(c.scope == "robot", c.key == r.name)
        .correlate(robot_t)  # also from inside another subquery (the actor's)
        .scalar_subquery()
    )


def _like(text: str) -> str:
    """``text`` as a LIKE pattern matching itself (escape character ``\\``)."""
    return text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")


def _glob_like(pattern: str) -> str:
    """A name glob (``*`` any text, ``?`` one character) as a LIKE pattern."""
    return _like(pattern).replace("*", "%").replace("?", "_")


def _where(f: FleetFilter) -> list[ColumnElement[bool]]:
    out: list[ColumnElement[bool]] = []
    # The typed text folded as SQLite's lower() folds the names: ASCII letters only.
    text = ini.fold(f.text.strip())
    if text and any(ch in text for ch in GLOB_CHARS):
        out.append(func.lower(r.name).like(_glob_like(text), escape="\\"))
    elif text:
        want = f"%{_like(text)}%"
        out.append(
            or_(
                func.lower(r.name).like(want, escape="\\"),
                func.lower(_model()).like(want, escape="\\"),
            )
        )
    if f.model is not None:
        out.append(_model() == f.model)
    if f.type is not None:
        # An alias: the device counts join logical_device too, and must not correlate it.
        d = device_t.alias("has_type").c
        has = exists().where(d.robot_id == r.id, func.lower(d.type) == f.type)
        out.append(has.correlate(robot_t))
    return out


def _order(query: FleetQuery) -> list[ColumnElement[Any]]:
    # Texts sort in the database's collation: code points on SQLite, the database's
    # collation on PostgreSQL (C.UTF-8 in CI: code points too).
    key: ColumnElement[Any] | None = {
        "": None,
        "name": r.name,
        "model": _model(),
        "settings": _count(settings_t),
        "devices": _count(device_t),
        "changed": func.coalesce(_last_change(), 0),
        "actor": func.coalesce(_actor_of(_last_change()), ""),
    }[query.sort]
    out = [] if key is None else [key.desc() if query.desc else key.asc()]
    # Store order breaks ties (and is the order without a sort); the id last, as the
    # schema does not make positions unique: pages must neither repeat nor skip a robot.
    last = [r.position.desc(), r.id.desc()] if query.desc and key is None else [r.position, r.id]
    return [*out, *last]


def _actor_of(changeset: ColumnElement[Any]) -> ColumnElement[Any]:
    cs = changeset_t.c
    return select(cs.actor).where(cs.id == changeset).scalar_subquery()


# -- the table -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Counts:
    """What the page counts over every robot a filter matches."""

    matched: int
    total: int
    by_model: tuple[tuple[str, int], ...]
    by_type: tuple[tuple[str, int, int], ...]


#: Counts by (store, revision, filter): they depend on nothing else; the pages of
#: one filter need not count again until a write.
_COUNTS: OrderedDict[tuple[str, int, FleetFilter], Counts] = OrderedDict()
_COUNTS_KEPT: Final = 64
_lock = threading.Lock()


@dataclass(frozen=True, slots=True)
class _Summary:
    """What each robot adds to the counts, as of the store's revision ``revision``: its
    model, and its devices by type (folded).  Over 20,000 robots, counting 230,000
    devices again after every write took 90–120 ms; after a write only the robots
    its changesets touched are read again."""

    store: tuple[str, str]  # the URL, and when its first changeset was made
    revision: int
    robots: dict[int, tuple[str, dict[str, int]]]  # robot id -> (model, {type: devices})


#: The newest summary of each store (by URL), the stores least recently read dropped.
_SUMMARIES: OrderedDict[str, _Summary] = OrderedDict()
_SUMMARIES_KEPT: Final = 8


def fleet_table(conn: Connection, query: FleetQuery = FleetQuery()) -> FleetTable:
    """One page of the fleet as ``query`` asks: a fixed number of queries, whatever the
    fleet's size (the counts are kept per store revision)."""
    where = _where(query.filter)
    filtered = and_(true(), *where)
    url = conn.engine.url.render_as_string()
    revision = timeline.latest(conn)
    key = (url, revision, query.filter)
    with _lock:
        counts = _COUNTS.get(key)
        if counts is not None:
            _COUNTS.move_to_end(key)
    if counts is None:
        counts = _counts(conn, query.filter, filtered, _summary(conn, url, revision))
        with _lock:
            _COUNTS[key] = counts
            while len(_COUNTS) > _COUNTS_KEPT:
                _COUNTS.popitem(last=False)
    pages = max(1, math.ceil(counts.matched / query.size))
    page = min(query.page, pages)
    rows = _page(conn, query, filtered, page)
    return FleetTable(
        query, rows, counts.matched, counts.total, page, pages, counts.by_model, counts.by_type
    )


def _summary(conn: Connection, url: str, revision: int) -> _Summary:
    """The store's summary at ``revision``: the one kept, brought up to date."""
    cs = changeset_t.c
    born = conn.execute(select(cs.created_at).order_by(cs.id).limit(1)).scalar()
    store = (url, "" if born is None else str(born))
    with _lock:
        kept = _SUMMARIES.get(url)
    if kept is not None and kept.store == store and kept.revision == revision:
        return kept
    if kept is None or kept.store != store or kept.revision > revision:
        robots = _contributions(conn, None)  # another store at this URL, or rolled back
    else:
        c = change_t.c
        names = select(c.key).where(c.scope == "robot", c.changeset_id > kept.revision)
        now = {int(i): str(n) for i, n in conn.execute(select(r.id, r.name))}
        touched = set(conn.execute(names.distinct()).scalars())
        again = [i for i, n in now.items() if n in touched or i not in kept.robots]
        robots = {i: v for i, v in kept.robots.items() if i in now}
        robots.update(_contributions(conn, again))
    summary = _Summary(store, revision, robots)
    with _lock:
        newer = _SUMMARIES.get(url)
        if newer is not None and newer.store == store and newer.revision > revision:
            return summary  # a reader of an older snapshot: keep the newer one
        _SUMMARIES[url] = summary
        _SUMMARIES.move_to_end(url)
        while len(_SUMMARIES) > _SUMMARIES_KEPT:
            _SUMMARIES.popitem(last=False)
    return summary


def _contributions(
    conn: Connection, ids: list[int] | None
) -> dict[int, tuple[str, dict[str, int]]]:
    """What the robots ``ids`` (None: every robot) add to the counts."""
    d = device_t.c
    models = select(r.id, _model())
    kinds = select(d.robot_id, d.type, func.count()).group_by(d.robot_id, d.type)
    out: dict[int, tuple[str, dict[str, int]]] = {}
    for chunk in [None] if ids is None else [ids[k : k + 500] for k in range(0, len(ids), 500)]:
        if chunk == []:
            continue
        m = models if chunk is None else models.where(r.id.in_(chunk))
        for i, model in conn.execute(m):
            out[int(i)] = (str(model), {})
        t = kinds if chunk is None else kinds.where(d.robot_id.in_(chunk))
        for i, kind, n in conn.execute(t):
            by_type = out[int(i)][1]
            folded = ini.fold(str(kind))
            by_type[folded] = by_type.get(folded, 0) + int(n)
    return out


def _counts(
    conn: Connection, f: FleetFilter, filtered: ColumnElement[bool], summary: _Summary
) -> Counts:
    robots = summary.robots
    if not f.active:
        matched_ids: Any = robots.keys()
    elif f.type is not None and f.type.isascii() and f.model is None and not f.text.strip():
        # A type alone: the summary knows which robots carry one (for an ASCII type,
        # the database's lower() and ini.fold agree on every stored spelling).
        matched_ids = [i for i, (_model, kinds) in robots.items() if f.type in kinds]
    else:
        matched_ids = [int(i) for (i,) in conn.execute(select(r.id).where(filtered))]
    by_model: dict[str, int] = {}
    devices: dict[str, int] = {}
    carrying: dict[str, int] = {}
    for i in matched_ids:
        model, by_type = robots[i]
        by_model[model] = by_model.get(model, 0) + 1
        for kind, n in by_type.items():
            devices[kind] = devices.get(kind, 0) + n
            carrying[kind] = carrying.get(kind, 0) + 1
    models = sorted(by_model.items(), key=lambda mn: (-mn[1], mn[0]))
    kinds = sorted(((k, devices[k], carrying[k]) for k in devices), key=lambda t: (-t[2], t[0]))
    return Counts(len(matched_ids), len(robots), tuple(models), tuple(kinds))


def _page(
    conn: Connection, query: FleetQuery, filtered: ColumnElement[bool], page: int
) -> tuple[FleetRow, ...]:
    # The page's robots first (only the sort key computed over the filter), then
    # their columns: the per-robot subqueries run for one page, not the fleet.
    ids: Select[Any] = (
        select(r.id)
        .select_from(robot_t)
        .where(filtered)
        .order_by(*_order(query))
        .limit(query.size)
        .offset((page - 1) * query.size)
    )
    chosen = [int(i) for (i,) in conn.execute(ids)]
    if not chosen:
        return ()
    last = _last_change().label("changeset")
    inner = (
        select(
            r.id,
            r.name,
            _model().label("model"),
            _count(settings_t).label("settings"),
            _count(device_t).label("devices"),
            last,
        )
        .where(r.id.in_(chosen))
        .subquery()
    )
    cs = changeset_t.c
    q = select(inner, cs.created_at, cs.actor).outerjoin(changeset_t, cs.id == inner.c.changeset)
    by_id = {row.id: row for row in conn.execute(q)}
    sel = selected_name(conn)
    return tuple(
        FleetRow(
            name=row.name,
            model=row.model,
            settings=int(row.settings),
            devices=int(row.devices),
            selected=row.name == sel,
            changeset=None if row.changeset is None else int(row.changeset),
            changed_at=row.created_at,
            actor=row.actor,
        )
        for row in (by_id[i] for i in chosen)
    )


# -- every robot of a filter -----------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Selection:
    """The robots a filter matches, in store order, with their revisions.

    ``digest`` names exactly these robots at these revisions: a bulk edit
    previewed over a filter saves only while the filter still gives the same
    digest, i.e. the same robots, none of them changed since.
    """

    names: tuple[str, ...]
    revisions: dict[str, int]
    digest: str


def selection(conn: Connection, f: FleetFilter) -> Selection:
    """Every robot ``f`` matches and its revision: one query."""
    where = _where(f)
    q = (
        select(r.name, func.coalesce(_last_change(), 0))
        .select_from(robot_t)
        .where(and_(true(), *where))
        .order_by(r.position)
    )
    found = [(str(name), int(rev)) for name, rev in conn.execute(q)]
    h = hashlib.sha256()
    for name, rev in found:
        h.update(f"{name}\x00{rev}\x00".encode("utf-8", "surrogatepass"))
    return Selection(tuple(n for n, _ in found), dict(found), h.hexdigest())
