"""Model <-> rows: writing a :class:`~rpdstore.model.Fleet` into the store and reading it back.

Bulk paths use Core ``executemany`` with ids we assign ourselves (no RETURNING per
row), so a 20,000-robot import is a handful of statements.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any, cast

from sqlalchemy import Connection, Table, bindparam, delete, func, insert, select

from rpdstore.errors import ConflictError, NotFoundError
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, OpaqueTable, Robot
from rpdstore.suggest import did_you_mean

from . import derived, schema

# Re-exported: every writer of the store imports the bulk helpers from here.
from .bulk_rows import BATCH as BATCH
from .bulk_rows import CHUNK as CHUNK
from .bulk_rows import _bulk_insert as _bulk_insert
from .bulk_rows import _chunks as _chunks

if TYPE_CHECKING:
    from rpdstore.db.history import Recorder

robot_t = cast(Table, schema.Robot.__table__)
selection_t = cast(Table, schema.Selection.__table__)
param_t = cast(Table, schema.GlobalParam.__table__)
settings_t = cast(Table, schema.ModuleSettings.__table__)
opaque_t = cast(Table, schema.OpaqueTable.__table__)
source_t = cast(Table, schema.SourceFile.__table__)


@dataclass(frozen=True, slots=True)
class Source:
    """Where a fleet came from (a ``source_file`` row)."""

    path: str
    sha256: str
    format: str


@dataclass(frozen=True, slots=True)
class SaveResult:
    source_id: int
    robots: int
    replaced: tuple[str, ...]
    tables: int
    opaque: int
    notes: tuple[str, ...]


def write_settings(
    conn: Connection,
    robots: Iterable[tuple[int, Robot, Sequence[OpaqueTable]]],
    *,
    next_sid: int | None = None,
) -> None:
    """Insert the robots' settings rows and every row derived from them (``derived``).

    The settings ids are assigned here, so the derived entries can name them
    without a RETURNING per row (from ``next_sid``, when the caller has already
    looked up the largest id).  A large fleet's rows are derived by a forked
    helper process while this one writes (``derived.batches``).
    """
    if next_sid is None:
        next_sid = _next(conn, settings_t.c.id, start=1)
    items: list[derived.Item] = []
    for rid, robot, tables in derived.with_unbound(conn, list(robots)):
        items.append((rid, robot, tables, range(next_sid, next_sid + len(robot.settings))))
        next_sid += len(robot.settings)
    _bulk_insert(
        conn,
        settings_t,
        ("id", "robot_id", "module", "alias", "config"),
        (
            (sid, rid, s.module, s.alias, s.config)
            for rid, robot, _tables, ids in items
            for sid, s in zip(ids, robot.settings, strict=True)
        ),
    )
    # In batches: a large fleet has ~10^6 entries, whose tuples would otherwise
    # all be in memory at once (measured: +340 MB at 20,000 robots).
    for batch in derived.batches(items, BATCH):
        batch.write(conn, _bulk_insert)


def _selected_name(conn: Connection) -> str | None:
    row = conn.execute(
        select(robot_t.c.name).join(selection_t, selection_t.c.robot_id == robot_t.c.id)
    ).first()
    return row[0] if row else None


def set_selection(conn: Connection, robot_id: int) -> None:
    conn.execute(delete(selection_t))
    conn.execute(insert(selection_t).values(id=1, robot_id=robot_id))


@dataclass(frozen=True, slots=True)
class Conflicts:
    """What of a fleet is already in the store, with the file each came from."""

    robots: dict[str, str | None]
    tables: dict[str, str | None]  # opaque tables not travelling with a clashing robot

    def __bool__(self) -> bool:
        return bool(self.robots or self.tables)

    def message(self, path: str) -> str:
        """One line naming the first clash, both sources, and the options."""
        if self.robots:
            name, origin = next(iter(self.robots.items()))
            what = f"robot {name!r}"
        else:
            name, origin = next(iter(self.tables.items()))
            what = f"table {name!r}"
        more = len(self.robots) + len(self.tables) - 1
        also = f" (and {more} more)" if more > 0 else ""
        came = f" (imported from {origin})" if origin else ""
        return (
            f"{path}: {what}{also} is already in the store{came}; "
            "pass --on-conflict replace or --on-conflict skip"
        )


# Statements a bulk import runs once per file, built once: building a statement
# and its cache key per call cost more than running it (profiled: ~1 ms a file).
_CLASHING_ROBOTS = (
    select(robot_t.c.name, source_t.c.path)
    .select_from(robot_t.outerjoin(source_t, source_t.c.id == robot_t.c.source_file_id))
    .where(robot_t.c.name.in_(bindparam("names", expanding=True)))
)
_ANY_OPAQUE = select(opaque_t.c.id).limit(1)
# With the largest settings id: a round trip less per file (on PostgreSQL each one
# is a wait for the server, a few ms on a busy machine).
_TOP_ROBOT = select(
    func.max(robot_t.c.id),
    func.max(robot_t.c.position),
    select(func.max(settings_t.c.id)).scalar_subquery(),
)
_NEW_SOURCE = (
    insert(source_t)
    .values(
        path=bindparam("path"),
        sha256=bindparam("sha256"),
        format=bindparam("format"),
        imported_at=bindparam("imported_at"),
    )
    .returning(source_t.c.id)
)


def find_conflicts(conn: Connection, fleet: Fleet) -> Conflicts:
    """The fleet's robots and opaque tables that the store already has.

    Only the incoming names are looked up, so the cost follows the file, not the
    store (a bulk import of many small files stays linear).
    """
    robots: dict[str, str | None] = {}
    for chunk in _chunks([r.name for r in fleet.robots]):
        for name, path in conn.execute(_CLASHING_ROBOTS, {"names": list(chunk)}):
            robots[name] = path
    robots = {r.name: robots[r.name] for r in fleet.robots if r.name in robots}  # file order
    tables: dict[str, str | None] = {}
    owner = opaque_t.outerjoin(robot_t, robot_t.c.id == opaque_t.c.robot_id).outerjoin(
        source_t, source_t.c.id == opaque_t.c.source_file_id
    )
    owner_name: str | None
    for chunk in _chunks([o.name for o in fleet.opaque]):
        q = select(opaque_t.c.name, robot_t.c.name, source_t.c.path).select_from(owner)
        for name, owner_name, path in conn.execute(q.where(opaque_t.c.name.in_(chunk))):
            # A table travelling with a clashing robot goes (or stays) with it.
            if owner_name is None or owner_name not in robots:
                tables[name] = path
    return Conflicts(robots, tables)


def without(fleet: Fleet, conflicts: Conflicts) -> Fleet:
    """``fleet`` less what conflicts (``--on-conflict skip``): the store keeps its own."""
    robots = tuple(r for r in fleet.robots if r.name not in conflicts.robots)
    opaque = tuple(
        o
        for o in fleet.opaque
        if o.name not in conflicts.tables and (o.robot is None or o.robot not in conflicts.robots)
    )
    return Fleet(robots, fleet.selected, opaque, fleet.warnings)


def _next(conn: Connection, column: Any, *, start: int = 0) -> int:
    """One past the column's largest value (``start`` in an empty table)."""
    top = conn.execute(select(func.max(column))).scalar()
    return start if top is None else int(top) + 1


def save_fleet(
    conn: Connection,
    fleet: Fleet,
    *,
    source: Source,
    replace: bool,
    conflicts: Conflicts | None = None,
    rec: Recorder | None = None,
) -> SaveResult:
    """Add ``fleet`` to the store inside the caller's transaction.

    A robot already in the store is a :class:`ConflictError` unless ``replace``,
    which replaces that robot whole (its parameters, settings and opaque tables);
    other robots are untouched.  Opaque tables not bound to a robot conflict by
    name the same way.  ``fleet.selected`` may name a robot already in the store.
    ``conflicts`` is :func:`find_conflicts`'s answer when the caller already has it
    (in the same transaction).  ``rec`` records what the save touches, as it
    was before (``rpdstore.db.history``).
    """
    if conflicts is None:
        conflicts = find_conflicts(conn, fleet)
    if conflicts and not replace:
        raise ConflictError(conflicts.message(source.path))
    existing: dict[str, tuple[int, int]] = {}
    for chunk in _chunks(list(conflicts.robots)):
        q = select(robot_t.c.id, robot_t.c.name, robot_t.c.position)
        for rid, name, pos in conn.execute(q.where(robot_t.c.name.in_(chunk))):
            existing[name] = (rid, pos)
    clash = list(existing)
    replaced_ids = {rid for rid, _pos in existing.values()}
    opaque_clash = conflicts.tables
    notes: list[str] = []
    # The selection matters only if a replaced robot may hold it or the file
    # selects one (most files of a bulk run do neither: no query then).
    previously_selected = (
        _selected_name(conn) if replaced_ids or fleet.selected is not None else None
    )
    # Before the deletes: a replaced robot may hold the highest id or position,
    # and a new robot must not be given it again.
    top_id, top_pos, top_sid = conn.execute(_TOP_ROBOT).one()
    next_id = 1 if top_id is None else int(top_id) + 1
    next_pos = 0 if top_pos is None else int(top_pos) + 1
    next_opos = _next(conn, opaque_t.c.position) if fleet.opaque else 0
    # A clashing table may travel with a robot this file does not bring: it
    # changes that robot (recorded as its image, its devices derived again).
    owners = _table_owners(conn, list(opaque_clash)) if opaque_clash else {}
    if rec is not None:
        rec.robots(conn, clash)  # before the deletes: their images
        rec.new_robots(r.name for r in fleet.robots if r.name not in existing)
        rec.robots(conn, sorted(set(owners.values())))
        rec.tables(conn, [n for n in opaque_clash if n not in owners])
        rec.new_tables(o.name for o in fleet.opaque if o.robot is None)
    from rpdstore.db import layered_writes  # a layered robot keeps its profiles (cascade below)

    layered = layered_writes.layerings_before_replace(conn, clash, rec)
    for chunk in _chunks(sorted(replaced_ids)):
        conn.execute(delete(robot_t).where(robot_t.c.id.in_(chunk)))
    for names in _chunks(list(opaque_clash)):
        conn.execute(delete(opaque_t).where(opaque_t.c.name.in_(names)))

    source_id = conn.execute(
        _NEW_SOURCE,
        {
            "path": source.path,
            "sha256": source.sha256,
            "format": source.format,
            "imported_at": datetime.now(UTC),
        },
    ).scalar_one()

    robot_rows: list[tuple[Any, ...]] = []
    ids: dict[str, int] = {}
    for r in fleet.robots:
        if r.name in existing:
            rid, pos = existing[r.name]
        else:
            rid, pos = next_id, next_pos
            next_id += 1
            next_pos += 1
        ids[r.name] = rid
        robot_rows.append((rid, r.name, pos, r.encoding, source_id))
    _bulk_insert(
        conn, robot_t, ("id", "name", "position", "encoding", "source_file_id"), robot_rows
    )
    _bulk_insert(
        conn,
        param_t,
        ("robot_id", "position", "name", "value"),
        ((ids[r.name], i, p.name, p.value) for r in fleet.robots for i, p in enumerate(r.params)),
    )
    bound = fleet.bound()
    # A device table that cannot be read was a warning of the mapping already.
    write_settings(
        conn,
        ((ids[r.name], r, bound.get(r.name, ())) for r in fleet.robots),
        # Read before the deletes: still the largest unless a robot was replaced.
        next_sid=None if replaced_ids else 1 if top_sid is None else int(top_sid) + 1,
    )
    opaque_rows = [
        {
            "name": o.name,
            "position": next_opos + i,
            "fields": list(o.fields),
            "records": [list(rec) for rec in o.records],
            "encoding": o.encoding,
            "robot_id": ids[o.robot] if o.robot is not None else None,
            "source_file_id": source_id,
        }
        for i, o in enumerate(fleet.opaque)
    ]
    if opaque_rows:
        conn.execute(insert(opaque_t), opaque_rows)
    # Robots this file does not bring whose device table it took or gave (unbound).
    others = set(owners.values()) | derived.device_table_robots(
        o.name for o in fleet.opaque if o.robot is None
    )
    if others - set(ids):
        derived.refresh_devices(conn, others - set(ids), _bulk_insert)

    relayered = layered_writes.layer_replaced(conn, layered, ids, rec)
    if relayered is not None:
        notes.append(relayered)
    # Only deleting a robot can have cleared the selection (ON DELETE CASCADE).
    current = _selected_name(conn) if replaced_ids else previously_selected
    if current is None and previously_selected is not None and previously_selected in ids:
        # The selected robot was replaced: it stays selected.
        set_selection(conn, ids[previously_selected])
        current = previously_selected
    if fleet.selected is not None:
        if current is None:
            set_selection(conn, ids.get(fleet.selected) or robot_id(conn, fleet.selected))
            current = fleet.selected
        elif current != fleet.selected:
            notes.append(
                f"the store keeps {current!r} selected; the file selects {fleet.selected!r} "
                f"(run 'rpdstore select {fleet.selected}' to change)"
            )
    if rec is not None and current != previously_selected:
        rec.selection_was(previously_selected)
    tables = sum(len(r.settings) + (1 if r.params else 0) for r in fleet.robots)
    return SaveResult(
        source_id=int(source_id),
        robots=len(fleet.robots),
        replaced=tuple(clash),
        tables=tables,
        opaque=len(fleet.opaque),
        notes=tuple(notes),
    )


def _table_owners(conn: Connection, names: list[str]) -> dict[str, str]:
    """Of the opaque tables ``names``, those bound to a robot, with its name."""
    out: dict[str, str] = {}
    q = select(opaque_t.c.name, robot_t.c.name).join(robot_t, robot_t.c.id == opaque_t.c.robot_id)
    for chunk in _chunks(names):
        out.update({t: r for t, r in conn.execute(q.where(opaque_t.c.name.in_(chunk)))})
    return out


def robot_ids(conn: Connection, names: Sequence[str] | None = None) -> dict[str, int]:
    """Robot name -> id, for all robots or only those of ``names`` that exist."""
    q = select(robot_t.c.id, robot_t.c.name)
    if names is None:
        return {name: rid for rid, name in conn.execute(q)}
    out: dict[str, int] = {}
    for chunk in _chunks(list(names)):
        out.update({name: rid for rid, name in conn.execute(q.where(robot_t.c.name.in_(chunk)))})
    return out


def last_imports(conn: Connection) -> dict[str, str]:
    """Every imported path (resolved) -> the checksum of its last import."""
    q = select(source_t.c.path, source_t.c.sha256).order_by(source_t.c.id)
    return {path: sha for path, sha in conn.execute(q)}  # later rows win


def last_import_sha256(conn: Connection, path: str) -> str | None:
    """The checksum of what was last imported from ``path`` (a resolved path), if anything."""
    q = (
        select(source_t.c.sha256)
        .where(source_t.c.path == path)
        .order_by(source_t.c.id.desc())
        .limit(1)
    )
    return conn.execute(q).scalar()


def opaque_owners(conn: Connection, names: Iterable[str]) -> dict[str, int | None]:
    """Of ``names``, the opaque tables the store has, with the robot each travels with.

    Costs what the names cost, not what the store holds: a store with no opaque
    table (the usual case) answers with one cheap query.
    """
    if conn.execute(_ANY_OPAQUE).first() is None:
        return {}
    out: dict[str, int | None] = {}
    q = select(opaque_t.c.name, opaque_t.c.robot_id)
    for chunk in _chunks(list(names)):
        out.update({n: rid for n, rid in conn.execute(q.where(opaque_t.c.name.in_(chunk)))})
    return out


def delete_opaque(conn: Connection, name: str) -> None:
    conn.execute(delete(opaque_t).where(opaque_t.c.name == name))


def has_table(conn: Connection, robot_id: int, module: str | None, alias: str | None) -> bool:
    """Whether the robot has global parameters (module None) or that settings table."""
    if module is None:
        q = select(func.count()).select_from(param_t).where(param_t.c.robot_id == robot_id)
    else:
        q = (
            select(func.count())
            .select_from(settings_t)
            .where(
                settings_t.c.robot_id == robot_id,
                settings_t.c.module == module,
                settings_t.c.alias == alias,
            )
        )
    return bool(conn.execute(q).scalar())


def store_has_robots(conn: Connection) -> bool:
    return conn.execute(select(robot_t.c.id).limit(1)).first() is not None


def selected_name(conn: Connection) -> str | None:
    return _selected_name(conn)


def robot_names(conn: Connection) -> list[str]:
    return list(conn.execute(select(robot_t.c.name).order_by(robot_t.c.position)).scalars())


def robot_name(conn: Connection, rid: int) -> str:
    return str(conn.execute(select(robot_t.c.name).where(robot_t.c.id == rid)).scalar_one())


def robot_id(conn: Connection, name: str) -> int:
    """The id of robot ``name``; NotFoundError naming the robots there are."""
    rid = conn.execute(select(robot_t.c.id).where(robot_t.c.name == name)).scalar()
    if rid is None:
        raise unknown_robot(name, robot_names(conn))
    return int(rid)


def robot_rows(conn: Connection, robots: Sequence[str] | None = None) -> list[Any]:
    """(id, name, encoding, position) of every robot, or of ``robots``, in ``RPD_list``
    order; an unknown name raises :class:`NotFoundError`."""
    q = select(robot_t.c.id, robot_t.c.name, robot_t.c.encoding, robot_t.c.position)
    if robots is None:
        return list(conn.execute(q.order_by(robot_t.c.position)).all())
    # Only the robots asked for: what one robot costs must not grow with the fleet.
    wanted = list(dict.fromkeys(robots))
    rows: list[Any] = []
    for chunk in _chunks(wanted):
        rows += conn.execute(q.where(robot_t.c.name.in_(chunk))).all()
    rows.sort(key=lambda r: r[3])
    known = {r[1] for r in rows}
    missing = [n for n in wanted if n not in known]
    if missing:
        raise unknown_robot(missing[0], robot_names(conn))
    return rows


def load_fleet(conn: Connection, robots: Sequence[str] | None = None) -> Fleet:
    """The store (or only ``robots``, with their bound opaque tables) as a Fleet.

    Unknown robot names raise :class:`NotFoundError`.  The selection is the
    store's, whether or not the selected robot is among ``robots``.
    """
    rows = robot_rows(conn, robots)
    ids = [r[0] for r in rows]
    params: dict[int, list[GlobalParam]] = defaultdict(list)
    settings: dict[int, list[ModuleSettings]] = defaultdict(list)
    opaque_rows: list[Any] = []
    whole = robots is None

    def by_robot(stmt: Any, col: Any) -> Iterable[Any]:
        if whole:
            return conn.execute(stmt)
        out: list[Any] = []
        for chunk in _chunks(ids):
            out += conn.execute(stmt.where(col.in_(chunk))).all()
        return out

    for rid, name, value in by_robot(
        select(param_t.c.robot_id, param_t.c.name, param_t.c.value).order_by(
            param_t.c.robot_id, param_t.c.position
        ),
        param_t.c.robot_id,
    ):
        params[rid].append(GlobalParam(name, value))
    for rid, module, alias, config in by_robot(
        select(
            settings_t.c.robot_id, settings_t.c.module, settings_t.c.alias, settings_t.c.config
        ).order_by(settings_t.c.id),
        settings_t.c.robot_id,
    ):
        settings[rid].append(ModuleSettings(module, alias, config))
    ostmt = select(
        opaque_t.c.name,
        opaque_t.c.fields,
        opaque_t.c.records,
        opaque_t.c.encoding,
        opaque_t.c.robot_id,
    ).order_by(opaque_t.c.position)
    opaque_rows = list(conn.execute(ostmt)) if whole else list(by_robot(ostmt, opaque_t.c.robot_id))
    name_of = {r[0]: r[1] for r in rows}
    fleet_robots = tuple(
        Robot(name, tuple(params[rid]), tuple(settings[rid]), enc) for rid, name, enc, _pos in rows
    )
    opaque = tuple(
        OpaqueTable(
            name,
            tuple(fields),
            tuple(tuple(rec) for rec in records),
            enc,
            name_of.get(rid) if rid is not None else None,
        )
        for name, fields, records, enc, rid in opaque_rows
    )
    return Fleet(fleet_robots, _selected_name(conn), opaque)


def load_opaque(conn: Connection, names: Sequence[str]) -> tuple[OpaqueTable, ...]:
    """The store's opaque tables bound to no robot among ``names``."""
    out: list[OpaqueTable] = []
    cols = (opaque_t.c.name, opaque_t.c.fields, opaque_t.c.records, opaque_t.c.encoding)
    for chunk in _chunks(list(names)):
        q = select(*cols).where(opaque_t.c.name.in_(chunk), opaque_t.c.robot_id.is_(None))
        for name, fields, records, enc in conn.execute(q):
            out.append(OpaqueTable(name, tuple(fields), tuple(tuple(r) for r in records), enc))
    return tuple(out)


def unknown_robot(name: str, names: Sequence[str]) -> NotFoundError:
    """The error for a robot the store lacks: the robots there are, and the likeliest one."""
    return NotFoundError(
        f"unknown robot {name!r}; {robot_listing(names)}{did_you_mean(name, names)}"
    )


def robot_listing(names: Iterable[str], limit: int = 10) -> str:
    """``robots: 'A', 'B' and 3 more`` for error messages that say what exists."""
    items = list(names)
    if not items:
        return "the store has no robots"
    shown = ", ".join(repr(n) for n in items[:limit])
    more = f" and {len(items) - limit} more" if len(items) > limit else ""
    return f"robots: {shown}{more}"
