"""What the fleet page knows of every robot, kept in memory and brought up to date by difference.

At 20,000 robots, counting 230,000 devices, and sorting the fleet by a count or
by its last change, took the database 100–200 ms on every view after a write
(PostgreSQL evaluates a correlated subquery per robot).  A :class:`Summary`
holds, per robot, what the fleet table shows and sorts by: name, place in
``RPD_list``, model, settings tables, devices by type, and the newest changeset
that touched it.  It is read once per store; after a write, only the robots
the changesets since touched are read again (every write records the robots
it touches, ``rpdstore.db.history``), and the counts by model and device type
(:class:`Tally`) are corrected by what those robots took away and brought.

Summaries are values: a newer revision makes a new one from the old, sharing
what did not change, so threads read them without locks.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Final, cast

from sqlalchemy import Connection, Table, func, select

from rpdstore import ini
from rpdstore.db import schema
from rpdstore.db.history import change_t, changeset_t
from rpdstore.db.load import param_t, robot_t, settings_t

device_t = cast(Table, schema.LogicalDevice.__table__)
MODEL_PARAM: Final = "model"
#: Robot ids per ``IN (...)`` list.
CHUNK: Final = 500
#: Tallies (counts over one model and/or device type) a summary keeps up to date.
TALLIES_KEPT: Final = 64


@dataclass(frozen=True, slots=True)
class Facts:
    """One robot as the fleet table shows it."""

    name: str
    position: int
    model: str  # its first ``model`` parameter (any case), "" without one
    settings: int
    kinds: dict[str, int]  # folded device type -> devices of it
    devices: int
    changeset: int  # the newest changeset that touched it (0: none)


@dataclass(frozen=True, slots=True)
class Tally:
    """Counts over the robots of one model and/or device type (None: any)."""

    robots: int
    by_model: dict[str, int]
    devices: dict[str, int]  # type -> devices of it
    carrying: dict[str, int]  # type -> robots with one


TallyKey = tuple[str | None, str | None]  # (model, folded type)


def matches(key: TallyKey, f: Facts) -> bool:
    model, kind = key
    return (model is None or f.model == model) and (kind is None or kind in f.kinds)


def count(robots: Iterable[Facts]) -> Tally:
    """The counts over ``robots`` (17,000 robots with 100,000 device types: ~40 ms)."""
    n = 0
    by_model: dict[str, int] = {}
    devices: dict[str, int] = {}
    carrying: dict[str, int] = {}
    mget, dget, cget = by_model.get, devices.get, carrying.get
    for f in robots:
        n += 1
        by_model[f.model] = mget(f.model, 0) + 1
        for kind, k in f.kinds.items():
            devices[kind] = dget(kind, 0) + k
            carrying[kind] = cget(kind, 0) + 1
    return Tally(n, by_model, devices, carrying)


def _apply(t: Tally, key: TallyKey, gone: Iterable[Facts], came: Iterable[Facts]) -> Tally:
    """``t`` without the robots ``gone`` and with the robots ``came`` (a new Tally)."""
    n, by_model, devices, carrying = t.robots, dict(t.by_model), dict(t.devices), dict(t.carrying)
    for sign, robots in ((-1, gone), (1, came)):
        for f in robots:
            if not matches(key, f):
                continue
            n += sign
            _add(by_model, f.model, sign)
            for kind, k in f.kinds.items():
                _add(devices, kind, sign * k)
                _add(carrying, kind, sign)
    return Tally(n, by_model, devices, carrying)


def _add(d: dict[str, int], key: str, k: int) -> None:
    v = d.get(key, 0) + k
    if v:
        d[key] = v
    else:
        d.pop(key, None)


@dataclass(frozen=True, slots=True)
class Summary:
    """The fleet at changeset ``revision`` of the store ``store``."""

    store: tuple[str, str]  # the URL, and when its first changeset was made
    revision: int
    robots: dict[int, Facts]  # robot id -> facts
    ids: dict[str, int]  # robot name -> id
    #: The changesets robots last changed in: id -> (when, who).
    changesets: dict[int, tuple[datetime, str]]
    tallies: dict[TallyKey, Tally] = field(default_factory=dict)
    _order: list[tuple[int, ...]] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def tally(self, key: TallyKey) -> Tally:
        """The counts over the robots ``key`` selects (made once, then kept up to date)."""
        with self._lock:
            t = self.tallies.get(key)
        if t is None:
            t = count(f for f in self.robots.values() if matches(key, f))
            with self._lock:
                if len(self.tallies) < TALLIES_KEPT or key == (None, None):
                    self.tallies[key] = t
        return t

    def store_order(self) -> tuple[int, ...]:
        """Every robot id in ``RPD_list`` order (position, then id)."""
        with self._lock:
            if self._order:
                return self._order[0]
        order = tuple(sorted(self.robots, key=lambda i: (self.robots[i].position, i)))
        with self._lock:
            if not self._order:
                self._order.append(order)
        return order


#: The newest summary of each store (by URL), the stores least recently read dropped.
_SUMMARIES: OrderedDict[str, Summary] = OrderedDict()
_SUMMARIES_KEPT: Final = 8
_lock = threading.Lock()


def clear() -> None:
    """Forget every summary (the next view reads its store afresh)."""
    with _lock:
        _SUMMARIES.clear()


def summary(conn: Connection, revision: int) -> Summary:
    """The store's summary at ``revision`` (its latest changeset): the one kept, brought
    up to date, or read afresh."""
    url = conn.engine.url.render_as_string()
    cs = changeset_t.c
    born = conn.execute(select(cs.created_at).order_by(cs.id).limit(1)).scalar()
    store = (url, "" if born is None else str(born))
    with _lock:
        kept = _SUMMARIES.get(url)
    if kept is not None and kept.store == store and kept.revision == revision:
        return kept
    made = None
    if kept is not None and kept.store == store and kept.revision < revision:
        made = _update(conn, kept, revision)
    if made is None:  # another store at this URL, rolled back, or a write not recorded
        made = _read(conn, store, revision)
    with _lock:
        newer = _SUMMARIES.get(url)
        if newer is not None and newer.store == store and newer.revision > revision:
            return made  # a reader of an older snapshot: keep the newer one
        _SUMMARIES[url] = made
        _SUMMARIES.move_to_end(url)
        while len(_SUMMARIES) > _SUMMARIES_KEPT:
            _SUMMARIES.popitem(last=False)
    return made


def _read(conn: Connection, store: tuple[str, str], revision: int) -> Summary:
    r = robot_t.c
    rows = conn.execute(select(r.id, r.name, r.position)).all()
    robots = _facts(conn, [(int(i), str(n), int(p)) for i, n, p in rows], None)
    ids = {f.name: i for i, f in robots.items()}
    changesets = _changesets(conn, {f.changeset for f in robots.values()})
    return Summary(store, revision, robots, ids, changesets)


def _update(conn: Connection, kept: Summary, revision: int) -> Summary | None:
    """``kept`` brought to ``revision`` by reading again the robots changed since; None
    when the robots found do not add up (a write the history did not record)."""
    c = change_t.c
    since = select(c.key).where(c.scope == "robot", c.changeset_id > kept.revision).distinct()
    touched = set(conn.execute(since).scalars())
    r = robot_t.c
    found: list[tuple[int, str, int]] = []
    for chunk in _chunks(sorted(touched)):
        q = select(r.id, r.name, r.position).where(r.name.in_(chunk))
        found.extend((int(i), str(n), int(p)) for i, n, p in conn.execute(q))
    robots = dict(kept.robots)
    ids = dict(kept.ids)
    gone = [robots.pop(ids.pop(n)) for n in touched if n in ids]
    came = _facts(conn, found, list(touched))
    robots.update(came)
    ids.update((f.name, i) for i, f in came.items())
    total = conn.execute(select(func.count()).select_from(robot_t)).scalar_one()
    if len(robots) != total or len(ids) != total:
        return None
    # Only the changesets some robot last changed in are kept.
    used = {f.changeset for f in robots.values()}
    changesets = {k: v for k, v in kept.changesets.items() if k in used}
    changesets.update(_changesets(conn, used - set(changesets)))
    with kept._lock:
        kept_tallies = dict(kept.tallies)
    tallies = {k: _apply(t, k, gone, came.values()) for k, t in kept_tallies.items()}
    # The usual write edits robots in place: none came, went or moved, and the store
    # order (20,000 robots sorted: ~10 ms) stays as it was.
    moved = len(gone) != len(came) or any(
        kept.robots.get(i) is None or kept.robots[i].position != f.position for i, f in came.items()
    )
    with kept._lock:
        order = [] if moved else list(kept._order)
    return Summary(kept.store, revision, robots, ids, changesets, tallies, order)


def _facts(
    conn: Connection, rows: list[tuple[int, str, int]], names: list[str] | None
) -> dict[int, Facts]:
    """The facts of the robots ``rows`` (id, name, position); ``names`` those robots'
    names to read the last changes of (None: every robot)."""
    p, s, d, c = param_t.c, settings_t.c, device_t.c, change_t.c
    model: dict[int, str] = {}
    settings: dict[int, int] = {}
    kinds: dict[int, dict[str, int]] = {}
    last: dict[str, int] = {}
    models = select(p.robot_id, p.value).where(func.lower(p.name) == MODEL_PARAM)
    models = models.order_by(p.robot_id, p.position.desc())  # the first one read last
    tables = select(s.robot_id, func.count()).group_by(s.robot_id)
    devices = select(d.robot_id, d.type, func.count()).group_by(d.robot_id, d.type)
    changes = select(c.key, func.max(c.changeset_id)).where(c.scope == "robot").group_by(c.key)
    folded: dict[str, str] = {}  # a fleet has few types, each on many robots

    def run(q: Any, column: Any, chunk: list[Any] | None) -> Sequence[Any]:
        # fetchall: row by row, psycopg takes 3 µs a row, over ~120,000 rows
        return conn.execute(q if chunk is None else q.where(column.in_(chunk))).all()

    every = names is None
    for chunk in [None] if every else _chunks([i for i, _, _ in rows]):
        model.update(run(models, p.robot_id, chunk))
        settings.update(run(tables, s.robot_id, chunk))
        for i, kind, n in run(devices, d.robot_id, chunk):
            by_type = kinds.setdefault(i, {})
            k = folded.get(kind)
            if k is None:
                k = folded[kind] = ini.fold(kind)
            by_type[k] = by_type.get(k, 0) + n
    for chunk in [None] if every else _chunks(cast(list[str], names)):
        last.update(run(changes, c.key, chunk))
    out: dict[int, Facts] = {}
    for i, name, position in rows:
        by_type = kinds.get(i, {})
        out[i] = Facts(
            name,
            position,
            model.get(i, ""),
            settings.get(i, 0),
            by_type,
            sum(by_type.values()),
            last.get(name, 0),
        )
    return out


def _changesets(conn: Connection, wanted: set[int]) -> dict[int, tuple[datetime, str]]:
    cs = changeset_t.c
    out: dict[int, tuple[datetime, str]] = {}
    for chunk in _chunks(sorted(wanted - {0})):
        q = select(cs.id, cs.created_at, cs.actor).where(cs.id.in_(chunk))
        out.update((i, (at, actor)) for i, at, actor in conn.execute(q).all())
    return out


def _chunks(items: list[Any]) -> Iterator[list[Any]]:
    for k in range(0, len(items), CHUNK):
        yield items[k : k + CHUNK]
