"""The fleet as a table: filtered, sorted and paginated, with counts over the filter.

:func:`fleet_table` backs the editor's fleet page at any fleet size.  What the
table shows, counts and sorts by is kept per robot in memory
(``rpdstore.fleet_summary``) and read again only for the robots a write
touched; a filter on a text runs in the database (as the bulk edit's
:func:`selection` does, so both match the same robots), a model or device
type filter in the summary.  Sorting 20,000 robots in Python takes ~10 ms,
once per filter, sort and revision; pages of it are slices.

:func:`selection` gives every robot a filter matches, with their revisions:
what a bulk edit over the filter changes, and what it is guarded by.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Final, Literal, cast, get_args

from sqlalchemy import (
    ColumnElement,
    Connection,
    and_,
    exists,
    func,
    or_,
    select,
    true,
)

from rpdstore import fleet_summary, ini
from rpdstore.db import timeline
from rpdstore.db.history import change_t
from rpdstore.db.load import param_t, robot_t, selected_name
from rpdstore.errors import UsageError
from rpdstore.fleet_summary import Summary, Tally, device_t

Sort = Literal["", "name", "model", "settings", "devices", "changed", "actor"]
SORTS: Final[tuple[str, ...]] = get_args(Sort)
#: Robots per page unless asked otherwise, and the most a page shows.
PAGE_SIZE: Final = 100
MAX_PAGE_SIZE: Final = 500
MODEL_PARAM: Final = fleet_summary.MODEL_PARAM
#: Characters that make the name filter a glob (as ``rpdstore.robot_writes.choose``'s robot globs).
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


def _last_change() -> ColumnElement[Any]:
    """The newest changeset that touched the robot (its revision; NULL: none yet)."""
    c = change_t.c
    return (
        select(func.max(c.changeset_id))
        .where(c.scope == "robot", c.key == r.name)
        .correlate(robot_t)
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


# -- the table -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _View:
    """One filter at one revision: the robots it matches (store order) and their counts."""

    matched: tuple[int, ...]
    counts: Tally
    orders: dict[tuple[Sort, bool], tuple[int, ...]]  # (sort, desc) -> ids, made as asked


#: Views by (store, revision, filter): the pages of one filter need not filter, count
#: or sort again until a write.
_VIEWS: OrderedDict[tuple[tuple[str, str], int, FleetFilter], _View] = OrderedDict()
_VIEWS_KEPT: Final = 64
_lock = threading.Lock()


def clear_cache() -> None:
    """Forget what was kept of every store (the next view reads its store afresh)."""
    fleet_summary.clear()
    with _lock:
        _VIEWS.clear()


def fleet_table(conn: Connection, query: FleetQuery = FleetQuery()) -> FleetTable:
    """One page of the fleet as ``query`` asks: a fixed number of small queries, whatever
    the fleet's size.  What the page filters, counts and sorts by is kept per robot
    (``rpdstore.fleet_summary``) and read again only for the robots a write touched."""
    s = fleet_summary.summary(conn, timeline.latest(conn))
    view = _view(conn, s, query.filter)
    order = _ordered(s, view, query.sort, query.desc)
    pages = max(1, math.ceil(len(order) / query.size))
    page = min(query.page, pages)
    chosen = order[(page - 1) * query.size : page * query.size]
    sel = selected_name(conn)
    rows = []
    for i in chosen:
        f = s.robots[i]
        at, actor = s.changesets.get(f.changeset, (None, None))
        rows.append(
            FleetRow(f.name, f.model, f.settings, f.devices, f.name == sel,
                     f.changeset or None, at, actor)
        )  # fmt: skip
    t = view.counts
    by_model = sorted(t.by_model.items(), key=lambda mn: (-mn[1], mn[0]))
    by_type = sorted(
        ((k, t.devices[k], t.carrying[k]) for k in t.devices), key=lambda k: (-k[2], k[0])
    )
    return FleetTable(
        query, tuple(rows), len(view.matched), len(s.robots), page, pages,
        tuple(by_model), tuple(by_type),
    )  # fmt: skip


def _view(conn: Connection, s: Summary, f: FleetFilter) -> _View:
    key = (s.store, s.revision, f)
    with _lock:
        view = _VIEWS.get(key)
        if view is not None:
            _VIEWS.move_to_end(key)
            return view
    base = s.store_order()
    if not f.active:
        view = _View(base, s.tally((None, None)), {})
    elif not f.text.strip() and (f.type is None or f.type.isascii()):
        # A model and/or type: the summary knows (for an ASCII type, the database's
        # lower() and ini.fold agree on every stored spelling).
        want: fleet_summary.TallyKey = (f.model, f.type)
        matched = tuple(i for i in base if fleet_summary.matches(want, s.robots[i]))
        view = _View(matched, s.tally(want), {})
    else:  # a text: matched as the database compares it (as selection() does)
        found = set(conn.execute(select(r.id).where(and_(true(), *_where(f)))).scalars())
        matched = tuple(i for i in base if i in found)
        view = _View(matched, fleet_summary.count(s.robots[i] for i in matched), {})
    with _lock:
        _VIEWS[key] = view
        while len(_VIEWS) > _VIEWS_KEPT:
            _VIEWS.popitem(last=False)
    return view


def _ordered(s: Summary, view: _View, sort: Sort, desc: bool) -> tuple[int, ...]:
    """The view's robots sorted: by the column (texts by code point, as SQLite compares
    them), ties in store order; without a sort, store order (reversed if ``desc``)."""
    with _lock:
        order = view.orders.get((sort, desc))
    if order is not None:
        return order
    facts = s.robots
    if sort == "":
        order = view.matched[::-1] if desc else view.matched
    else:
        key: Callable[[int], Any] = {
            "name": lambda i: facts[i].name,
            "model": lambda i: facts[i].model,
            "settings": lambda i: facts[i].settings,
            "devices": lambda i: facts[i].devices,
            "changed": lambda i: facts[i].changeset,
            "actor": lambda i: s.changesets.get(facts[i].changeset, (None, ""))[1],
        }[sort]
        # A stable sort, reversed stably too: ties keep store order either way.
        order = tuple(sorted(view.matched, key=key, reverse=desc))
    with _lock:
        view.orders[(sort, desc)] = order
    return order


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
