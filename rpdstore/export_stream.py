"""Export as a stream: the legacy file written a batch of robots at a time, never whole.

MRPT writes its tables in ``std::map`` order: bytewise by name.  Every table of
a robot's own starts with its name and ``:`` (its *prefix*); when no robot's
prefix starts another's (no robot is named ``<robot>:…``: the rule, as names
with ``:`` are rare), the tables of each robot lie together in that order, and
the robots, sorted by prefix, give the whole file's order but for the few
tables that belong to no robot's own (``RPD_list``, ``selected_RPD``, the
verbatim ones), which are merged in by name.  So the export reads the robots
in prefix order, 500 at a time, and hands each batch's tables to the writer
(``importers.csimpledb.files.encode_to``), holding only the names of what it
writes (:mod:`rpdstore.db.export_rows`).  The bytes are those of
``encode(fleet_to_document(fleet))``, byte for byte.

Where prefixes do overlap, the fleet is read whole and written as before.

A name written twice is refused before anything is written, as the whole
document did: between verbatim tables and ``RPD_list``/``selected_RPD`` from
their names, and between a verbatim table and a robot's table from the names
of the robots it could belong to.  Two settings tables of one robot whose
module or alias holds ``:`` can only be seen as the robot is written: the
export then fails there, and ``atomic_writer`` leaves no file.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from operator import itemgetter

from sqlalchemy import Connection

from rpdstore.db.export_rows import (
    ExportRows,
    RobotRef,
    TableRef,
    current_rows,
    robot_contents,
    robot_table_count,
    robot_table_names,
    rows_at,
    table_contents,
)
from rpdstore.errors import ExportError, NotFoundError
from rpdstore.importers.csimpledb.binary import Format
from rpdstore.importers.csimpledb.document import (
    LegacyTable,
    from_bytes,
    has_surrogates,
    to_bytes,
)
from rpdstore.importers.csimpledb.files import encode_to
from rpdstore.importers.csimpledb.mapping import (
    CollisionError,
    fleet_to_document,
    list_table,
    opaque_name,
    opaque_table,
    robot_prefix,
    robot_tables,
    selected_table,
)
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, Robot
from rpdstore.suggest import did_you_mean

#: Robots read (and opaque tables fetched) at a time.
BATCH = 500

_first = itemgetter(0)
_name = itemgetter(0)  # of a LegacyTable


def _name_bytes(t: LegacyTable) -> bytes:
    return to_bytes(t.name)


@dataclass(frozen=True, slots=True)
class ExportPlan:
    """What an export writes, by name: see :func:`plan_export`."""

    rows: ExportRows
    selected: str | None
    robots: tuple[tuple[bytes, RobotRef], ...]  # by prefix
    loose: tuple[tuple[bytes, LegacyTable | TableRef], ...]  # by name
    overlap: bool  # robots' prefixes overlap: the fleet is read whole

    @property
    def robot_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.rows.robots)

    @property
    def unbound_tables(self) -> tuple[str, ...]:
        """The names of the opaque tables bound to no robot, in the store's order."""
        return tuple(t.name for t in self.rows.opaque if t.robot is None)


def collision(e: CollisionError) -> ExportError:
    return ExportError(
        f"table {e.args[0]!r} would be written twice: an opaque table has the name of "
        "a robot's table; remove one of them"
    )


def plan_export(
    conn: Connection, robots: Sequence[str] | None, select: str | None, at: int | None
) -> ExportPlan:
    """The export of the store (or ``robots``), now or ``at`` a changeset; ``selected_RPD``
    is ``select`` if given, else the store's selection (see ``pipeline.export_bytes``).

    Raises what the export would: an unknown robot, a selection that is not
    exported, a table name written twice (:class:`ExportError`).
    """
    rows = current_rows(conn, robots) if at is None else rows_at(conn, at, robots)
    names = [r.name for r in rows.robots]
    selected = rows.selected
    if select is not None:
        if select not in names:
            raise NotFoundError(
                f"cannot select {select!r}: it is not among the exported robots "
                f"({', '.join(map(repr, names[:10])) or 'none'}){did_you_mean(select, names)}"
            )
        selected = select
    elif selected is not None and selected not in names:
        raise ExportError(
            f"the store selects {selected!r}, which is not among the exported robots; "
            "pass --select NAME"
        )
    keyed = sorted(
        ((to_bytes(robot_prefix(r.name, r.encoding)), r) for r in rows.robots), key=_first
    )
    overlap = any(keyed[i + 1][0].startswith(keyed[i][0]) for i in range(len(keyed) - 1))
    loose: list[tuple[bytes, LegacyTable | TableRef]] = []
    if rows.robots:
        loose.append((b"RPD_list", list_table([(r.name, r.encoding) for r in rows.robots])))
    if selected is not None:
        codec = next(r.encoding for r in rows.robots if r.name == selected)
        loose.append((b"selected_RPD", selected_table(selected, codec)))
    loose += [(to_bytes(opaque_name(t.name, t.encoding)), t) for t in rows.opaque]
    loose.sort(key=_first)
    plan = ExportPlan(rows, selected, tuple(keyed), tuple(loose), overlap)
    if not overlap:
        try:
            _refuse_collisions(conn, plan)
        except CollisionError as e:
            raise collision(e) from None
    return plan


def _refuse_collisions(conn: Connection, plan: ExportPlan) -> None:
    """CollisionError for a name of ``plan.loose`` twice, or also a robot's table's."""
    loose = plan.loose
    for i in range(len(loose) - 1):
        if loose[i][0] == loose[i + 1][0]:
            raise CollisionError(from_bytes(loose[i][0]))
    prefixes = [k for k, _r in plan.robots]
    # The robot each verbatim table could belong to: the one prefix it starts with.
    candidates: list[tuple[bytes, RobotRef]] = []
    for key, item in loose:
        i = bisect_right(prefixes, key) - 1
        if isinstance(item, TableRef) and i >= 0 and key.startswith(prefixes[i]):
            candidates.append((key, plan.robots[i][1]))
    for start in range(0, len(candidates), BATCH):
        part = candidates[start : start + BATCH]
        for (key, ref), (params, keys) in zip(
            part, robot_table_names(conn, [r for _k, r in part]), strict=True
        ):
            own = robot_tables(
                ref.name, ref.encoding, [("", "")] if params else [], [(m, a, "") for m, a in keys]
            )
            if any(to_bytes(t.name) == key for t in own):
                raise CollisionError(from_bytes(key))


def export_tables(conn: Connection, plan: ExportPlan) -> Iterator[LegacyTable]:
    """The tables of ``plan`` in MRPT's map order, read a batch of robots at a time.

    Raises CollisionError for two tables of one name found on the way.
    """
    if plan.overlap:
        yield from fleet_to_document(_whole_fleet(conn, plan)).tables
        return
    loose = plan.loose
    n = len(loose)
    li = 0
    fetched: dict[int, LegacyTable] = {}

    def loose_table(i: int) -> LegacyTable:
        item = loose[i][1]
        if not isinstance(item, TableRef):
            return item
        if i not in fetched:  # the next batch of verbatim tables, from this one on
            refs = [(j, t) for j, (_k, t) in enumerate(loose[i : i + BATCH], i)]
            wanted = [(j, t) for j, t in refs if isinstance(t, TableRef)]
            contents = table_contents(conn, [t for _j, t in wanted])
            fetched.update(
                (j, opaque_table(o)) for (j, _t), o in zip(wanted, contents, strict=True)
            )
        return fetched.pop(i)

    robots = plan.robots
    for start in range(0, len(robots), BATCH):
        batch = [r for _k, r in robots[start : start + BATCH]]
        for ref, (params, settings) in zip(batch, robot_contents(conn, batch), strict=True):
            own = robot_tables(ref.name, ref.encoding, params, settings)
            if not own:
                continue
            if has_surrogates("".join([t.name for t in own])):
                own.sort(key=_name_bytes)
            else:
                own.sort(key=_name)  # without surrogates, code point order is byte order
            for i in range(len(own) - 1):
                if own[i].name == own[i + 1].name:  # modules or aliases holding ':'
                    raise CollisionError(own[i].name)
            last = to_bytes(own[-1].name)
            if li < n and loose[li][0] <= last:  # a loose table comes first
                for t in own:
                    key = to_bytes(t.name)
                    while li < n and loose[li][0] < key:
                        yield loose_table(li)
                        li += 1
                    if li < n and loose[li][0] == key:
                        raise CollisionError(t.name)
                    yield t
            else:
                yield from own
    while li < n:
        yield loose_table(li)
        li += 1


def _whole_fleet(conn: Connection, plan: ExportPlan) -> Fleet:
    """The plan's fleet read whole (prefixes that overlap: see the module doc)."""
    refs = plan.rows.robots
    robots = [
        Robot(
            ref.name,
            tuple(GlobalParam(k, v) for k, v in params),
            tuple(ModuleSettings(m, a, c) for m, a, c in settings),
            ref.encoding,
        )
        for ref, (params, settings) in zip(refs, robot_contents(conn, refs), strict=True)
    ]
    opaque = table_contents(conn, plan.rows.opaque)
    return Fleet(tuple(robots), plan.selected, tuple(opaque))


def write_export(
    conn: Connection, plan: ExportPlan, fmt: Format, write: Callable[[bytes], object]
) -> None:
    """The legacy file of ``plan`` in ``fmt``, handed to ``write`` a part at a time.

    An error may come after part of it was written: write to a temporary file.
    """
    try:
        if plan.overlap:
            doc = fleet_to_document(_whole_fleet(conn, plan))
            encode_to(doc.tables, len(doc.tables), fmt, write)
            return
        count = 0 if fmt == "xml" else len(plan.loose) + robot_table_count(conn, plan.rows)
        encode_to(export_tables(conn, plan), count, fmt, write)
    except CollisionError as e:
        raise collision(e) from None
