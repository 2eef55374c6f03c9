"""Import and export: legacy file <-> codec <-> model <-> store, one transaction per import."""

from __future__ import annotations

import dataclasses
import gc
import hashlib
import io
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sqlalchemy import Connection, Engine

from rpdstore.atomic import atomic_writer
from rpdstore.db.engine import read_connection, sqlite_files, sqlite_path, write_transaction
from rpdstore.db.history import Recorder
from rpdstore.db.links import Link, links, put_link
from rpdstore.db.load import (
    Conflicts,
    SaveResult,
    Source,
    delete_opaque,
    find_conflicts,
    has_table,
    last_import_sha256,
    load_fleet,
    load_opaque,
    opaque_owners,
    robot_ids,
    robot_name,
    save_fleet,
    selected_name,
    store_has_robots,
    without,
)
from rpdstore.db.timeline import latest
from rpdstore.diff import FleetDiff, diff_fleets
from rpdstore.errors import (
    ConflictError,
    ExportError,
    InputError,
    LinkedFileError,
)
from rpdstore.export_stream import plan_export, write_export
from rpdstore.importers.csimpledb.files import read_fleet, scan_file
from rpdstore.importers.csimpledb.mapping import (
    GLOBAL_PARAMS,
    RPD_LIST,
    SELECTED,
    split_robot_table,
)
from rpdstore.model import Fleet

Format = Literal["xml", "binary", "gzip"]


@contextmanager
def gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while building large acyclic structures.

    Import and export create millions of tuples and strings and no reference
    cycles; with the collector on, its repeated passes over the growing heap
    tripled the time of a 20,000-robot read (measured: 5.9 s -> 2.8 s read,
    1.3 s -> 0.35 s mapping).  Reference counting still frees everything.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


OnConflict = Literal["error", "skip", "replace"]
ON_CONFLICT: tuple[OnConflict, ...] = ("error", "skip", "replace")
Status = Literal["imported", "unchanged", "skipped"]


@dataclass(frozen=True, slots=True)
class ImportSummary:
    """What one import did; ``str()`` is the one-line summary the CLI prints.

    ``status``: "imported" (something was written), "unchanged" (the file's
    content is what was last imported from that path: nothing was written), or
    "skipped" (``on_conflict="skip"`` left nothing new to write).
    """

    path: str
    format: str
    status: Status
    robots: int
    tables: int
    opaque: int
    replaced: tuple[str, ...] = ()
    skipped: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    size: int = 0
    sha256: str = ""

    def __str__(self) -> str:
        if self.status == "unchanged":
            return f"{self.path}: unchanged since it was last imported"
        parts = [f"{self.robots} robot{'s' if self.robots != 1 else ''}"]
        if self.replaced:
            parts[0] += f" ({len(self.replaced)} replaced)"
        if self.skipped:
            parts.append(f"{len(self.skipped)} skipped (already in the store)")
        parts.append(f"{self.tables + self.opaque} tables")
        if self.opaque:
            parts[-1] += f" ({self.opaque} kept verbatim)"
        parts.append(f"{len(self.warnings)} warning{'s' if len(self.warnings) != 1 else ''}")
        return f"{self.path}: {self.status} {self.format}: " + ", ".join(parts)


@dataclass(frozen=True, slots=True)
class ReadFile:
    """A legacy file read for import (the part that needs no store): see :func:`read_for_import`."""

    path: str | os.PathLike[str]
    resolved: str
    source: Source
    size: int
    fleet: Fleet | None  # None: unchanged since its last import (not read)


def read_for_import(
    engine: Engine | None,
    path: str | os.PathLike[str],
    *,
    force: bool = False,
    last_imported: dict[str, str] | None = None,
) -> ReadFile:
    """Checksum ``path`` and, unless it is unchanged since its last import, read it.

    Only reads the store (the last import's checksum, when ``last_imported`` is
    None), so a bulk run can read the next file while the current one is written.
    """
    resolved = str(Path(path).resolve())
    with gc_paused():
        scanned = scan_file(path)
        info = scanned[0]
        source = Source(resolved, info.sha256, info.format)
        if not force:
            if last_imported is None:
                assert engine is not None, "pass the engine or last_imported"
                with read_connection(engine) as conn:
                    previous = last_import_sha256(conn, resolved)
            else:
                previous = last_imported.get(resolved)
            if previous == info.sha256:
                return ReadFile(path, resolved, source, info.size, None)
        _source, fleet = read_fleet(path, scanned=scanned)
    return ReadFile(path, resolved, source, info.size, fleet)


def import_file(
    engine: Engine,
    path: str | os.PathLike[str],
    *,
    on_conflict: OnConflict = "error",
    force: bool = False,
    durable: bool = True,
    last_imported: dict[str, str] | None = None,
    actor: str | None = None,
    message: str | None = None,
) -> ImportSummary:
    """Read ``path`` like MRPT and add it to the store in one transaction.

    Raises InputError for a file MRPT would not load, and ConflictError for a
    robot or table already in the store when ``on_conflict`` is "error" (naming
    both files); the store is then unchanged.  "replace" replaces such robots
    whole, "skip" keeps the store's.  A file whose content is what was last
    imported from the same path is not read again, unless ``force``.
    ``durable=False`` defers the fsync (see ``engine.write_transaction``); the
    caller must then call ``engine.flush_to_disk`` before it reports success.
    ``last_imported`` (resolved path -> checksum of its last import) saves a bulk
    run one lookup per file.  The import is one changeset (``actor``: default
    the OS user; ``message``: default "import PATH") and links the file for
    ``rpdstore sync`` with its content as the sync base.
    """
    if on_conflict not in ON_CONFLICT:
        raise ValueError(f"on_conflict must be one of {ON_CONFLICT}, not {on_conflict!r}")
    read = read_for_import(engine, path, force=force, last_imported=last_imported)
    return write_import(
        engine, read, on_conflict=on_conflict, durable=durable, actor=actor, message=message
    )


def write_import(
    engine: Engine,
    read: ReadFile,
    *,
    on_conflict: OnConflict = "error",
    durable: bool = True,
    actor: str | None = None,
    message: str | None = None,
) -> ImportSummary:
    """The write half of :func:`import_file`: ``read``'s fleet into the store, one transaction."""
    path, source = read.path, read.source
    fleet = read.fleet
    if fleet is None:
        return ImportSummary(
            os.fspath(path),
            source.format,
            "unchanged",
            0,
            0,
            0,
            size=read.size,
            sha256=source.sha256,
        )
    with gc_paused():
        warnings = fleet.warnings
        skipped: tuple[str, ...] = ()
        skipped_tables: tuple[str, ...] = ()
        with write_transaction(engine, durable=durable) as conn:
            conflicts = find_conflicts(conn, fleet)
            if conflicts and on_conflict == "error":
                raise ConflictError(conflicts.message(os.fspath(path)))
            if conflicts and on_conflict == "skip":
                skipped = tuple(conflicts.robots)
                skipped_tables = tuple(conflicts.tables)
                fleet = without(fleet, conflicts)
                conflicts = Conflicts({}, {})  # what clashed is no longer in the fleet
                if not fleet.robots and not fleet.opaque:
                    return ImportSummary(
                        os.fspath(path),
                        source.format,
                        "skipped",
                        0,
                        0,
                        0,
                        skipped=skipped,
                        warnings=warnings,
                        size=read.size,
                    )
            replace = on_conflict == "replace"
            rec = Recorder()
            gave_way = _refuse_duplicate_names(
                conn, fleet, replace=replace, path=os.fspath(path), rec=rec
            )
            result: SaveResult = save_fleet(
                conn, fleet, source=source, replace=replace, conflicts=conflicts, rec=rec
            )
            cs = rec.commit(
                conn,
                command="import",
                actor=actor,
                message=message or f"import {os.fspath(path)}",
                source_file_id=result.source_id,
            )
            link = link_for(source, fleet, cs or latest(conn), skipped + skipped_tables)
            put_link(conn, link)
    return ImportSummary(
        path=os.fspath(path),
        format=source.format,
        status="imported",
        robots=result.robots,
        tables=result.tables + (1 if fleet.robots else 0) + (1 if fleet.selected else 0),
        opaque=result.opaque,
        replaced=result.replaced,
        skipped=skipped,
        warnings=warnings + gave_way + result.notes,
        size=read.size,
        sha256=source.sha256,
    )


def link_for(source: Source, fleet: Fleet, cs: int, skipped: tuple[str, ...] = ()) -> Link:
    """The sync link of a file whose content ``fleet`` the store holds as of ``cs``."""
    return Link(
        source.path,
        source.format,
        source.sha256,
        cs,
        tuple(r.name for r in fleet.robots),
        tuple(o.name for o in fleet.opaque if o.robot is None),
        skipped,
    )


def _refuse_duplicate_names(
    conn: Connection, fleet: Fleet, *, replace: bool, path: str, rec: Recorder
) -> tuple[str, ...]:
    """Refuse an import after which an export would write one table name twice.

    A verbatim (opaque) table can carry the name of a robot's own table, e.g.
    ``B:global_params`` read from a file whose RPD_list lacks B, before a later
    file brings robot B.  Nothing read may be dropped, so the import that would
    make the store unexportable is refused (with ``replace``, the store's
    verbatim table gives way to the new robot's table, and a note says so).
    Clashes of robots and of opaque names themselves are ``find_conflicts``'s.
    Only the file's own names are looked up, so the cost follows the file.
    """
    notes: list[str] = []
    incoming = [r.name for r in fleet.robots]
    replaced = set(robot_ids(conn, incoming).values()) if replace else set()
    for name, rid in opaque_owners(conn, _generated_names(fleet)).items():
        if rid in replaced:
            continue  # travels with a robot this import replaces
        if not replace:
            raise ConflictError(
                f"{path}: its robots write table {name!r}, which the store keeps "
                "verbatim from an earlier file; pass --on-conflict replace to replace it"
            )
        if rid is None:
            rec.tables(conn, [name])
        else:
            rec.robots(conn, [robot_name(conn, rid)])
        delete_opaque(conn, name)
        notes.append(f"the verbatim table {name!r} from an earlier file gave way to this file's")
    if not fleet.opaque:
        return tuple(notes)
    # Robots a verbatim table's name could belong to: every prefix before a ':'.
    prefixes = {o.name[:i] for o in fleet.opaque for i, c in enumerate(o.name) if c == ":"}
    kept = {n: rid for n, rid in robot_ids(conn, sorted(prefixes)).items() if rid not in replaced}
    has_robots = bool(kept) or store_has_robots(conn)
    has_selection = selected_name(conn) is not None
    for o in fleet.opaque:
        owner = None
        if o.name == RPD_LIST and (has_robots or fleet.robots):
            owner = "the store's robots"
        elif o.name == SELECTED and (has_selection or fleet.selected):
            owner = "the store's selection"
        elif kept and (split := split_robot_table(o.name, set(kept))):
            robot, module, alias = split
            if module == GLOBAL_PARAMS and alias is None:
                found = has_table(conn, kept[robot], None, None)
            else:
                found = bool(module) and alias is not None
                found = found and has_table(conn, kept[robot], module, alias)
            if found:
                owner = f"robot {robot!r} in the store"
        if owner is not None:
            raise ConflictError(
                f"{path}: table {o.name!r} would be kept verbatim, but {owner} already "
                "writes a table of that name; rename or remove it in the file"
            )
    return tuple(notes)


def _generated_names(fleet: Fleet) -> Iterator[str]:
    """The names of the tables an export writes for ``fleet``'s robots."""
    if fleet.robots:
        yield RPD_LIST
    if fleet.selected is not None:
        yield SELECTED
    for r in fleet.robots:
        if r.params:
            yield f"{r.name}:{GLOBAL_PARAMS}"
        for s in r.settings:
            yield f"{r.name}:{s.module}:{s.alias}"


def format_for(path: str | os.PathLike[str], fmt: str | None) -> Format:
    """``fmt`` if given, else from the file name: ``.gz`` gzip, ``.bin`` binary, else XML."""
    if fmt is not None:
        if fmt not in ("xml", "binary", "gzip"):
            raise ExportError(f"unknown format {fmt!r}: use xml, binary or gzip")
        return fmt  # type: ignore[return-value]
    name = os.fspath(path).lower()
    if name.endswith(".gz"):
        return "gzip"
    if name.endswith(".bin"):
        return "binary"
    return "xml"


def export_bytes(
    engine: Engine,
    fmt: Format,
    *,
    robots: list[str] | None = None,
    select: str | None = None,
    at: int | None = None,
) -> bytes:
    """The legacy file's bytes for the store (or ``robots``), now or ``at`` a changeset.

    ``selected_RPD`` is ``select`` if given, else the store's selection.  The
    bytes are gathered from the streaming writer (:mod:`rpdstore.export_stream`);
    :func:`export_file` writes them to a file without holding them.
    """
    buf = io.BytesIO()
    with gc_paused(), read_connection(engine) as conn:
        write_export(conn, plan_export(conn, robots or None, select, at), fmt, buf.write)
    return buf.getvalue()


def export_file(
    engine: Engine,
    out: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    robots: list[str] | None = None,
    select: str | None = None,
    at: int | None = None,
    force: bool = False,
) -> Format:
    """Write the legacy file atomically (a failed export leaves no half file).

    The file is streamed from the store a batch of robots at a time
    (:mod:`rpdstore.export_stream`): what an export holds does not grow with
    the fleet.  Every error the export can know of before writing (unknown
    robots, a selection not exported, a table name written twice) comes before
    the temporary file is made.

    A file the store is linked to for sync (:func:`linked_file`) is refused
    (:class:`LinkedFileError`) unless ``force``: then ``engine`` must be able to
    write, as the link moves to what was written (its base becomes the exported
    robots and tables as of now, or as of ``at``), so that sync takes the export
    for what the file holds instead of merging it as the file's own changes.
    """
    chosen = format_for(out, fmt)
    _refuse_store_path(engine, Path(out))
    link = linked_file(engine, out)
    if link is not None and not force:
        raise LinkedFileError(os.fspath(out), link.robots, link.changeset)
    try:
        with gc_paused():
            if link is None:
                with read_connection(engine) as conn:
                    plan = plan_export(conn, robots or None, select, at)
                    with atomic_writer(out) as f:
                        write_export(conn, plan, chosen, f.write)
                return chosen
            with write_transaction(engine) as conn:
                plan = plan_export(conn, robots or None, select, at)
                base = at if at is not None else latest(conn)
                digest = hashlib.sha256()
                with atomic_writer(out) as f:

                    def write(data: bytes) -> None:
                        digest.update(data)
                        f.write(data)

                    write_export(conn, plan, chosen, write)
                    # Before the rename and the commit, as sync writes: if the commit
                    # then fails, the old link sees a changed file and sync merges it.
                    source = Source(link.path, digest.hexdigest(), chosen)
                    put_link(
                        conn,
                        Link(
                            source.path,
                            source.format,
                            source.sha256,
                            base,
                            plan.robot_names,
                            plan.unbound_tables,
                            (),
                        ),
                    )
    except InputError as e:
        raise e.with_path(out) from None
    return chosen


def linked_file(engine: Engine, path: str | os.PathLike[str]) -> Link | None:
    """The sync link of ``path`` (``rpdstore.sync``), if the store has one."""
    resolved = str(Path(path).resolve())
    with read_connection(engine) as conn:
        return links(conn, [resolved]).get(resolved)


def _refuse_store_path(engine: Engine, out: Path) -> None:
    """An export must never overwrite the store it reads (or its WAL files)."""
    store = sqlite_path(engine.url.render_as_string(hide_password=False))
    if store is None:
        return
    if out.resolve() in sqlite_files(store.resolve()):
        raise ExportError(f"{out}: is the store itself; export to another file")


def preview_import(
    engine: Engine | None, path: str | os.PathLike[str], *, on_conflict: OnConflict = "replace"
) -> FleetDiff:
    """What importing ``path`` would change; nothing is written.

    Side a is the store's current version of the file's robots and of its
    verbatim tables; side b is the file.  The selection changes only where the
    store has none.  ``on_conflict`` as for :func:`import_file`: "error" raises
    the ConflictError the import would, "skip" leaves out what the store keeps.
    """
    _source, fleet = read_fleet(path)
    if engine is None:  # no store yet: everything is new
        return diff_fleets(Fleet(), fleet, "store", os.fspath(path))
    with read_connection(engine) as conn:
        conflicts = find_conflicts(conn, fleet)
    if conflicts and on_conflict == "error":
        raise ConflictError(conflicts.message(os.fspath(path)))
    if conflicts and on_conflict == "skip":
        fleet = without(fleet, conflicts)
    names = [r.name for r in fleet.robots]
    with read_connection(engine) as conn:
        known = robot_ids(conn, names)
        present = [n for n in names if n in known]
        current = load_fleet(conn, present)
        shared = load_opaque(conn, [o.name for o in fleet.opaque if o.robot is None])
        store_selection = selected_name(conn)
    before = Fleet(current.robots, store_selection, current.opaque + shared)
    after = dataclasses.replace(fleet, selected=store_selection or fleet.selected)
    return diff_fleets(before, after, "store", os.fspath(path))
