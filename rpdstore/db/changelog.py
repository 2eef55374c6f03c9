"""The fleet's history as a paged list: changesets filtered by robot, actor and date.

``rpdstore.db.timeline.changesets`` lists a whole history (or one robot's);
this module reads one page of it, newest first, in a handful of statements
whatever the history's length: pages are cut by id (keyset), so a page is an
index range and new changesets do not shift the pages being read, and each
changeset carries the first few names of the robots it touched (an import of
20,000 robots names a few and counts the rest).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, date, datetime, time, timedelta
from typing import TYPE_CHECKING, Any

from sqlalchemy import ColumnElement, Connection, Select, and_, func, select, union_all

from rpdstore.db.history import change_t, changeset_t
from rpdstore.db.timeline import ChangesetInfo, changesets

if TYPE_CHECKING:
    from rpdstore.history import Shown

#: Robot names listed per changeset (the rest are counted).
NAMES = 5
#: The most changesets on one page.
MAX_LIMIT = 200


@dataclass(frozen=True, slots=True)
class HistoryFilter:
    """Which changesets: touching ``robot`` (its exact name), by ``actor`` (exactly),
    made on or after the UTC day ``since`` and on or before the UTC day ``until``."""

    robot: str | None = None
    actor: str | None = None
    since: date | None = None
    until: date | None = None

    def where(self) -> list[ColumnElement[bool]]:
        cs = changeset_t.c
        out: list[ColumnElement[bool]] = []
        if self.robot is not None:
            touched = select(change_t.c.changeset_id).where(
                change_t.c.scope == "robot", change_t.c.key == self.robot
            )
            out.append(cs.id.in_(touched))
        if self.actor is not None:
            out.append(cs.actor == self.actor)
        if self.since is not None:
            out.append(cs.created_at >= _midnight(self.since))
        if self.until is not None:
            out.append(cs.created_at < _midnight(self.until + timedelta(days=1)))
        return out


def _midnight(day: date) -> datetime:
    return datetime.combine(day, time(), tzinfo=UTC)


@dataclass(frozen=True, slots=True)
class Entry:
    """One changeset of a page, with the first names of the robots it touched."""

    info: ChangesetInfo
    robots: tuple[str, ...]  # the first NAMES, the filter's robot first

    @property
    def more_robots(self) -> int:
        """Robots touched beyond those named."""
        return max(self.info.robots - len(self.robots), 0)


@dataclass(frozen=True, slots=True)
class HistoryPage:
    """One page of matching changesets, newest first, and where it sits among them."""

    entries: tuple[Entry, ...]
    total: int  # matching changesets in all
    newer: int  # matching changesets newer than this page
    older: int  # matching changesets older than this page

    @property
    def first(self) -> int:
        """The page's first entry's place among the matches (1-based; 0: empty page)."""
        return self.newer + 1 if self.entries else 0

    @property
    def last(self) -> int:
        return self.newer + len(self.entries)


def history_page(
    conn: Connection,
    where: HistoryFilter = HistoryFilter(),
    *,
    before: int | None = None,
    after: int | None = None,
    limit: int = 50,
) -> HistoryPage:
    """The matching changesets with ids below ``before`` (newest first), or else the
    ``limit`` just above ``after`` (the page before, when going back); neither: the newest.
    """
    limit = max(1, min(limit, MAX_LIMIT))
    cs = changeset_t.c
    match = where.where()
    q = select(cs.id).where(*match)
    if after is not None:
        q = q.where(cs.id > after).order_by(cs.id.asc())
    else:
        if before is not None:
            q = q.where(cs.id < before)
        q = q.order_by(cs.id.desc())
    ids = sorted(conn.execute(q.limit(limit)).scalars(), reverse=True)
    total = _count(conn, match)
    if not ids:
        newer = total if after is None and before is not None else 0
        if after is not None:
            newer = _count(conn, [*match, cs.id > after])
        return HistoryPage((), total, newer, total - newer)
    newer = _count(conn, [*match, cs.id > ids[0]])
    infos = changesets(conn, ids=ids)
    names = robot_names(conn, ids, first=where.robot)
    entries = tuple(Entry(i, names.get(i.id, ())) for i in infos)
    return HistoryPage(entries, total, newer, total - newer - len(entries))


def _count(conn: Connection, match: Sequence[ColumnElement[bool]]) -> int:
    q = select(func.count()).select_from(changeset_t).where(*match)
    return int(conn.execute(q).scalar_one())


def robot_names(
    conn: Connection, ids: Sequence[int], *, first: str | None = None, n: int = NAMES
) -> dict[int, tuple[str, ...]]:
    """Per changeset of ``ids``, the names of the first ``n`` robots it touched, by name
    (``first``, a robot every one of them touched, ahead of the others)."""
    if not ids:
        return {}
    c = change_t.c
    # One small index range per changeset (the primary key is changeset, scope, key):
    # an import of 20,000 robots costs its first n names, not a scan of its rows.
    parts = [
        select(c.changeset_id, c.key)
        .where(c.changeset_id == cs, c.scope == "robot")
        .order_by(c.key)
        .limit(n)
        .subquery()
        .select()
        for cs in ids
    ]
    out: dict[int, list[str]] = {}
    for cs, key in conn.execute(union_all(*parts)):
        out.setdefault(int(cs), []).append(key)
    if first is not None:
        for names in out.values():
            if first in names:
                names.remove(first)
            names.insert(0, first)
            del names[n:]
    return {cs: tuple(names) for cs, names in out.items()}


def neighbours(
    conn: Connection, cs: int, where: HistoryFilter = HistoryFilter()
) -> tuple[int | None, int | None]:
    """The matching changesets just before and just after ``cs`` (None: none)."""
    c = changeset_t.c
    match = where.where()
    prev = conn.execute(select(func.max(c.id)).where(*match, c.id < cs)).scalar()
    next_ = conn.execute(select(func.min(c.id)).where(*match, c.id > cs)).scalar()
    return (None if prev is None else int(prev)), (None if next_ is None else int(next_))


def actors(conn: Connection, limit: int = 200) -> list[str]:
    """The names changesets were made by, most recent first (for a filter's choices)."""
    c = changeset_t.c
    q = select(c.actor).group_by(c.actor).order_by(func.max(c.id).desc()).limit(limit)
    return list(conn.execute(q).scalars())


def touched_robots(
    conn: Connection, cs: int, *, offset: int = 0, limit: int | None = None
) -> tuple[list[str], int]:
    """The names of the robots changeset ``cs`` touched, by name (a slice of them), and
    how many it touched in all."""
    c = change_t.c
    mine = and_(c.changeset_id == cs, c.scope == "robot")
    q: Select[Any] = select(c.key).where(mine).order_by(c.key).offset(offset)
    if limit is not None:
        q = q.limit(limit)
    names = list(conn.execute(q).scalars())
    total = conn.execute(select(func.count()).select_from(change_t).where(mine)).scalar_one()
    return names, int(total)


@dataclass(frozen=True, slots=True)
class ChangesetView:
    """One changeset for its page: what it changed to a slice of its robots (by name),
    how many it touched, and its neighbours among the changesets matching a filter."""

    shown: Shown
    robots: int  # robots it touched in all
    offset: int  # of the robots shown, by name
    shown_robots: tuple[str, ...]
    prev: int | None
    next: int | None


def changeset_view(
    conn: Connection,
    cs: int,
    where: HistoryFilter = HistoryFilter(),
    *,
    offset: int = 0,
    limit: int = 100,
    only: str | None = None,
) -> ChangesetView:
    """Changeset ``cs`` for its page: its changes to robots ``offset`` .. ``offset +
    limit`` (by name), or to robot ``only`` alone if it touched that one."""
    from rpdstore.db.timeline import changeset
    from rpdstore.history import show

    changeset(conn, cs)  # NotFoundError first, for any id (even one no driver binds)
    names, total = touched_robots(conn, cs, offset=offset, limit=limit)
    if only is not None:
        hit = conn.execute(
            select(change_t.c.key).where(
                change_t.c.changeset_id == cs,
                change_t.c.scope == "robot",
                change_t.c.key == only,
            )
        ).scalar()
        names = [] if hit is None else [only]
    shown = show(conn, cs, names)
    prev, next_ = neighbours(conn, cs, where)
    return ChangesetView(shown, total, offset, tuple(names), prev, next_)
