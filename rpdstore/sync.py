"""Two-way sync between the store and the legacy files linked to it.

Importing a file links it: the link records the file's checksum and the
changeset after which the store held exactly the file's robots and tables (the
*sync base*; the base content itself comes from the history, so nothing is
stored twice).  Syncing a linked file then compares three states per item
(parameter, settings table, opaque table; ``rpdstore.merge``):

* only the file changed -> its changes go into the store (one changeset);
* only the store changed -> the file is rewritten atomically;
* both -> a three-way merge: changes to different items merge, the same item
  changed differently is a conflict.  A file with conflicts is left untouched,
  and the store too for that file, unless ``prefer`` settles them.

The file's ``selected_RPD`` is the file's own (a deployment file selects its
robot): it is kept when the file is rewritten, and not pushed into the store.
Robots and tables the import skipped (``--on-conflict skip``) stay the file's
own, too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, cast

from sqlalchemy import Connection, Engine

from rpdstore.atomic import atomic_write
from rpdstore.bulk import expand
from rpdstore.db import history as h
from rpdstore.db import layering, timeline
from rpdstore.db.engine import read_connection, write_transaction
from rpdstore.db.links import Link, links, put_link
from rpdstore.db.load import Source, opaque_owners, robot_ids
from rpdstore.diff import FleetDiff, diff_fleets
from rpdstore.errors import ConflictError, InputError, Interrupted, RemovalError, RpdstoreError
from rpdstore.history import describe
from rpdstore.importers.csimpledb.files import decode, encode, read_bytes, read_fleet
from rpdstore.importers.csimpledb.mapping import document_to_fleet, fleet_to_document
from rpdstore.merge import Conflict, Prefer, merge_robot, merge_table
from rpdstore.model import Fleet
from rpdstore.pipeline import (
    Format,
    ImportSummary,
    OnConflict,
    gc_paused,
    import_file,
    link_for,
    preview_import,
)
from rpdstore.robot_writes import refuse_written_names

Side = Literal["store", "file"]
Status = Literal["unchanged", "to-store", "to-file", "merged", "conflict", "linked", "failed"]


@dataclass(frozen=True, slots=True)
class FileSync:
    """What sync did (or, in a dry run, would do) with one file."""

    path: str
    status: Status
    to_store: FleetDiff | None = None  # what the store takes from the file
    to_file: FleetDiff | None = None  # what the file takes from the store
    conflicts: tuple[Conflict, ...] = ()
    changeset: int | None = None
    error: str = ""
    notes: tuple[str, ...] = ()
    #: Robots the sync removes (or would) from the store, and from the file.
    removes_from_store: tuple[str, ...] = ()
    removes_from_file: tuple[str, ...] = ()

    def _linked(self, dry_run: bool) -> str:
        if self.to_store is None and self.changeset is None:
            return "would link: the store holds its content" if dry_run else "linked as it is"
        return "not linked: would import and link" if dry_run else "imported and linked"

    def lines(self, dry_run: bool = False) -> list[str]:
        verb = {
            "unchanged": "unchanged",
            "to-store": "file changed: store updated"
            if not dry_run
            else "file changed: would update the store",
            "to-file": "store changed: file rewritten"
            if not dry_run
            else "store changed: would rewrite the file",
            "merged": "both changed: merged" if not dry_run else "both changed: would merge",
            "conflict": f"{_plural(len(self.conflicts), 'conflict')}: left as it was",
            "linked": self._linked(dry_run),
            "failed": f"failed: {self.error}",
        }[self.status]
        if self.changeset is not None:
            verb += f" (changeset {self.changeset})"
        out = [f"{self.path}: {verb}"]
        out += [
            f"  conflict: {line}"
            for line in describe(list(self.conflicts), ("base", "store", "file"))
        ]
        shown = () if self.status == "conflict" else (self.to_store, self.to_file)
        for title, d in zip(("into the store", "into the file"), shown, strict=False):
            if d is not None and not d.equal:
                out.append(f"  {title}:")
                out += ["    " + line for line in d.lines()[2:]]
        out += [f"  note: {n}" for n in self.notes]
        return out


@dataclass
class SyncResult:
    files: list[FileSync] = field(default_factory=list)

    @property
    def conflicts(self) -> list[FileSync]:
        return [f for f in self.files if f.status == "conflict"]

    @property
    def failed(self) -> list[FileSync]:
        return [f for f in self.files if f.status == "failed"]

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for f in self.files:
            out[f.status] = out.get(f.status, 0) + 1
        return out


Progress = Callable[[FileSync], None]


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'s' if n != 1 else ''}"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sync_paths(
    engine: Engine,
    paths: Sequence[str | os.PathLike[str]],
    *,
    pattern: str = "*",
    dry_run: bool = False,
    prefer: Side | None = None,
    on_conflict: OnConflict = "error",
    actor: str | None = None,
    message: str | None = None,
    progress: Progress | None = None,
    force: bool = False,
) -> SyncResult:
    """Sync each file (folders: recursively, matching ``pattern``); no paths: every linked file.

    Each file is one transaction (and at most one changeset).  ``prefer``
    settles conflicts ("store" or "file" wins); ``on_conflict`` is for the
    import of files not linked yet.  A file whose sync would remove robots from
    the store or from the file fails (:class:`RemovalError`, nothing changed)
    unless ``force``; a dry run says so in its notes.
    """
    with read_connection(engine) as conn:
        known = links(conn)
        since = min((link.changeset for link in known.values()), default=0)
        last = timeline.last_changes(conn, since)
    files = [Path(p) for p in known] if not paths else list(expand(paths, pattern))
    result = SyncResult()
    try:
        for path in files:
            resolved = str(path.resolve())
            try:
                link = known.get(resolved)
                if link is None:
                    outcome = _link_new(
                        engine,
                        path,
                        dry_run=dry_run,
                        on_conflict=on_conflict,
                        actor=actor,
                        message=message,
                    )
                else:
                    outcome = _sync_one(
                        engine,
                        path,
                        link,
                        last,
                        dry_run=dry_run,
                        prefer=prefer,
                        actor=actor,
                        message=message,
                        force=force,
                    )
            except RpdstoreError as e:
                outcome = FileSync(os.fspath(path), "failed", error=str(e))
            if outcome.changeset is not None:
                # This file changed the store: files later in the run that share its
                # robots must see that (one query, only after a write).
                with read_connection(engine) as conn:
                    last.update(timeline.last_changes(conn, since))
            result.files.append(outcome)
            if progress is not None:
                progress(outcome)
    except KeyboardInterrupt as e:
        # Ctrl-C or SIGTERM: the file in progress rolled back; the ones before stay synced.
        done = sum(f.status not in ("failed", "conflict") for f in result.files)
        raise Interrupted(
            f"{done} of {len(files)} file{'s' if len(files) != 1 else ''} synced; "
            "the rest unchanged"
        ) from e
    return result


def _link_new(
    engine: Engine,
    path: Path,
    *,
    dry_run: bool,
    on_conflict: OnConflict,
    actor: str | None,
    message: str | None,
) -> FileSync:
    """A file not linked yet: link it as it is if the store holds exactly its content
    (e.g. a deployment file ``export --per-robot`` wrote), else import and link it."""
    data = read_bytes(path)
    with gc_paused():
        source, fleet = read_fleet(path)
    if fleet.robots:
        if dry_run:
            with read_connection(engine) as conn:
                same = _store_holds(conn, fleet)
        else:
            with write_transaction(engine) as conn:
                same = _store_holds(conn, fleet)
                if same:
                    put_link(
                        conn,
                        link_for(
                            Source(str(path.resolve()), _sha256(data), source.format),
                            fleet,
                            timeline.latest(conn),
                        ),
                    )
        if same:
            return FileSync(os.fspath(path), "linked")
    if dry_run:
        preview = preview_import(engine, path, on_conflict=on_conflict)
        return FileSync(os.fspath(path), "linked", to_store=preview)
    summary: ImportSummary = import_file(
        engine,
        path,
        on_conflict=on_conflict,
        force=True,
        actor=actor,
        message=message or f"sync {os.fspath(path)} (first import)",
    )
    with read_connection(engine) as conn:
        cs = timeline.latest(conn)
    return FileSync(
        os.fspath(path),
        "linked",
        changeset=cs if summary.status == "imported" else None,
        notes=summary.warnings,
    )


def _store_holds(conn: Connection, fleet: Fleet) -> bool:
    """Whether the store holds exactly the fleet's robots (with their tables) and tables."""
    names = [r.name for r in fleet.robots]
    tables = [o.name for o in fleet.opaque if o.robot is None]
    robots = h.robot_states(conn, names)
    shared = h.table_states(conn, tables)
    if len(robots) != len(names) or len(shared) != len(tables):
        return False
    mine = _robot_states(fleet)
    return all(robots[n] == state for n, state in mine.items()) and all(
        shared[o.name].table == o for o in fleet.opaque if o.robot is None
    )


def _robot_states(fleet: Fleet) -> dict[str, h.RobotState]:
    """A file's robots as store states (no positions: a file has none)."""
    bound = fleet.bound()
    return {
        r.name: h.RobotState(r, None, tuple((o, None) for o in bound.get(r.name, ())))
        for r in fleet.robots
    }


def _sync_one(
    engine: Engine,
    path: Path,
    link: Link,
    last: dict[tuple[str, str], int],
    *,
    dry_run: bool,
    prefer: Side | None,
    actor: str | None,
    message: str | None,
    force: bool = False,
) -> FileSync:
    data = read_bytes(path)
    file_changed = _sha256(data) != link.sha256
    keys = [("robot", r) for r in link.robots] + [("table", t) for t in link.tables]
    store_changed = any(last.get(k, 0) > link.changeset for k in keys)
    if not file_changed and not store_changed:
        return FileSync(os.fspath(path), "unchanged")
    with gc_paused():
        # From the bytes just checksummed: what is merged is what the link records.
        file_fleet = document_to_fleet(decode(data, path)[1])
    if dry_run:
        with read_connection(engine) as conn:
            return _merge(
                conn, path, link, file_fleet, data, prefer=prefer, write=None, force=force
            )
    with write_transaction(engine) as conn:

        def write(new: bytes) -> None:
            atomic_write(path, new)

        outcome = _merge(
            conn,
            path,
            link,
            file_fleet,
            data,
            prefer=prefer,
            write=write,
            actor=actor,
            message=message,
            force=force,
        )
    return outcome


def _merge(
    conn: Connection,
    path: Path,
    link: Link,
    file_fleet: Fleet,
    data: bytes,
    *,
    prefer: Side | None,
    write: Callable[[bytes], None] | None,
    actor: str | None = None,
    message: str | None = None,
    force: bool = False,
) -> FileSync:
    """Merge base, store and file for one link; with ``write``, apply it (same transaction).

    Robots the merge removes from the store or from the file need ``force``.
    """
    how: Prefer = None if prefer is None else ("ours" if prefer == "store" else "theirs")
    skipped = set(link.skipped)
    file_robots = {n: s for n, s in _robot_states(file_fleet).items() if n not in skipped}
    file_tables = {
        o.name: o for o in file_fleet.opaque if o.robot is None and o.name not in skipped
    }
    robot_names = list(dict.fromkeys([*link.robots, *file_robots]))
    table_names = list(dict.fromkeys([*link.tables, *file_tables]))
    keys: list[h.Key] = [("robot", n) for n in robot_names] + [("table", n) for n in table_names]
    linked = {("robot", n) for n in link.robots} | {("table", n) for n in link.tables}
    base_known = timeline.states_after(conn, link.changeset, [k for k in keys if k in linked])
    current_robots = h.robot_states(conn, robot_names)
    current_tables = h.table_states(conn, table_names)
    merged: dict[h.Key, h.State] = {}
    to_store: dict[h.Key, h.State] = {}
    conflicts: list[Conflict] = []
    before_store: dict[h.Key, h.State] = {}
    for key in keys:
        scope, name = key
        base = base_known.get(key)
        value: h.State
        if scope == "robot":
            ours = current_robots.get(name)
            theirs = file_robots.get(name)
            value, clash = merge_robot(
                name,
                cast(h.RobotState | None, base),
                ours,
                theirs,
                how,
            )
            before_store[key] = ours
        else:
            ours_t = current_tables.get(name)
            theirs_t = h.TableState(file_tables[name]) if name in file_tables else None
            value, clash = merge_table(name, cast(h.TableState | None, base), ours_t, theirs_t, how)
            before_store[key] = ours_t
        conflicts += clash
        merged[key] = value
        if value != before_store[key]:
            to_store[key] = value
    new_fleet = _file_content(file_fleet, robot_names, table_names, merged, skipped)
    store_diff = diff_fleets(*_as_fleets(before_store, merged), "store", os.fspath(path))
    file_diff = diff_fleets(
        _without_selection(file_fleet), _without_selection(new_fleet), os.fspath(path), "store"
    )
    if conflicts:
        return FileSync(os.fspath(path), "conflict", store_diff, file_diff, tuple(conflicts))
    new_bytes = None
    if not file_diff.equal or new_fleet.selected != file_fleet.selected:
        try:
            new_bytes = encode(fleet_to_document(new_fleet), cast(Format, link.format))
        except InputError as e:
            raise e.with_path(path) from None
    status: Status = "unchanged"
    if to_store and new_bytes is not None:
        status = "merged"
    elif to_store:
        status = "to-store"
    elif new_bytes is not None:
        status = "to-file"
    notes: tuple[str, ...] = ()
    if new_fleet.selected != file_fleet.selected:
        notes = (
            f"the file's selected robot {file_fleet.selected!r} is gone; "
            f"it now selects {new_fleet.selected!r}",
        )
    notes += _kept_as_own(conn, store_diff, dry_run=write is None)
    _refuse_clashes(conn, to_store, before_store, path)
    from_store, from_file = _removals(link, base_known, current_robots, file_robots, merged)
    if (from_store or from_file) and not force:
        if write is not None:
            raise RemovalError(os.fspath(path), from_store, from_file)
        notes += (f"{RemovalError.plan(from_store, from_file)}: needs --force",)
    planned = FileSync(
        os.fspath(path),
        status,
        store_diff,
        file_diff,
        notes=notes,
        removes_from_store=from_store,
        removes_from_file=from_file,
    )
    if write is None:
        return planned
    rec = h.Recorder()
    h.put_state(conn, to_store, rec)
    cs = rec.commit(conn, command="sync", actor=actor, message=message or f"sync {os.fspath(path)}")
    content = new_bytes if new_bytes is not None else data  # the bytes merged, not re-read
    put_link(
        conn,
        Link(
            link.path,
            link.format,
            _sha256(content),
            cs or timeline.latest(conn),
            tuple(r.name for r in new_fleet.robots if r.name not in skipped),
            tuple(o.name for o in new_fleet.opaque if o.robot is None and o.name not in skipped),
            tuple(r.name for r in new_fleet.robots if r.name in skipped)
            + tuple(o.name for o in new_fleet.opaque if o.robot is None and o.name in skipped),
        ),
    )
    if new_bytes is not None:
        # Before the commit: if the commit then fails, the next sync sees the
        # file changed (with the store's changes in it) and merges them cleanly.
        write(new_bytes)
    return dataclasses.replace(planned, changeset=cs)


def _kept_as_own(conn: Connection, store_diff: FleetDiff, *, dry_run: bool) -> tuple[str, ...]:
    """A note per layered robot the file changes: its changes become the robot's own
    values over its profiles (``rpdstore.db.layered_writes.reconcile``), the profiles stay."""
    counts = {
        r.robot: sum(c.what in ("param", "settings") for c in r.changes)
        for r in store_diff.robots
        if r.kind == "changed"
    }
    counts = {name: n for name, n in counts.items() if n}
    if not counts:
        return ()
    layered = layering.layerings(conn, list(counts))
    verb = "would be kept" if dry_run else "kept"
    return tuple(
        f"{name}: {_plural(n, 'change')} {verb} as the robot's own "
        f"value{'s' if n != 1 else ''} over {', '.join(layered[name].profiles)}"
        for name, n in counts.items()
        if name in layered
    )


def _removals(
    link: Link,
    base: dict[h.Key, h.State],
    store: dict[str, h.RobotState],
    file: dict[str, h.RobotState],
    merged: dict[h.Key, h.State],
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The robots a merge removes from the store, and from the file.

    A robot renamed in the store is no removal from the file: the rename added
    its new name to the link (``robot_writes.rename_robot``), a name the base lacks and
    the file does not have yet, which the file takes in place of the old one.
    """
    gone = [n for n, s in merged.items() if n[0] == "robot" and s is None]
    from_store = tuple(name for _scope, name in gone if name in store)
    from_file = tuple(name for _scope, name in gone if name in file)
    renamed_to = [
        n
        for n in link.robots
        if base.get(("robot", n)) is None and merged.get(("robot", n)) is not None and n not in file
    ]
    # Only a robot's own old name is excused: the removal from the file of a robot
    # whose base is what a new name now holds in the store (a rename, and nothing
    # else of it changed).  Anything less sure is a removal, which takes --force.
    new_states = [store[n] for n in renamed_to if n in store]
    from_file = tuple(
        name
        for name in from_file
        if not any(_same_but_name(base.get(("robot", name)), s) for s in new_states)
    )
    return from_store, from_file


def _same_but_name(old: h.State, new: h.RobotState) -> bool:
    """Whether robot state ``old`` is ``new`` under another name."""
    if not isinstance(old, h.RobotState):
        return False
    renamed = dataclasses.replace(old.robot, name=new.robot.name)
    return renamed == new.robot and old.opaque == new.opaque


def _refuse_clashes(
    conn: Connection, to_store: dict[h.Key, h.State], before: dict[h.Key, h.State], path: Path
) -> None:
    """Refuse (ConflictError) store changes that would give two tables one name.

    As imports and edits do: a robot's new parameters, settings or own tables
    may carry the name of a table the store keeps for another robot or for no
    robot, and nothing read may be dropped to make room.
    """
    robots = [
        (cast(h.RobotState | None, before[k]), cast(h.RobotState, s))
        for k, s in to_store.items()
        if k[0] == "robot" and s is not None
    ]
    try:
        refuse_written_names(conn, robots)
    except ConflictError as e:
        raise ConflictError(f"{path}: {e}") from None
    ids = robot_ids(conn, [after.robot.name for _b, after in robots])
    for _before, after in robots:
        names = [t.name for t in after.opaque]
        for name, owner in opaque_owners(conn, names).items():
            if owner != ids.get(after.robot.name):
                raise ConflictError(
                    f"{path}: robot {after.robot.name!r} brings table {name!r}, which the "
                    "store already keeps for another robot or for none"
                )
    tables = [k for (scope, k), s in to_store.items() if scope == "table" and s is not None]
    for name, owner in opaque_owners(conn, tables).items():
        if owner is not None:
            raise ConflictError(
                f"{path}: table {name!r} is kept in the store with a robot of that name"
            )


def _without_selection(f: Fleet) -> Fleet:
    return dataclasses.replace(f, selected=None)


def _as_fleets(before: dict[h.Key, h.State], after: dict[h.Key, h.State]) -> tuple[Fleet, Fleet]:
    def fleet(states: dict[h.Key, h.State]) -> Fleet:
        robots = {
            k: cast(h.RobotState | None, s) for (scope, k), s in states.items() if scope == "robot"
        }
        tables = {
            k: cast(h.TableState | None, s) for (scope, k), s in states.items() if scope == "table"
        }
        return timeline.states_to_fleet(robots, tables, None)

    return fleet(before), fleet(after)


def _file_content(
    file_fleet: Fleet,
    robot_names: list[str],
    table_names: list[str],
    merged: dict[h.Key, h.State],
    skipped: set[str],
) -> Fleet:
    """The file after the merge: its own order, robots and tables as merged, its selection."""
    robots = []
    opaque = []
    in_file = {r.name for r in file_fleet.robots}
    order = [r.name for r in file_fleet.robots] + [n for n in robot_names if n not in in_file]
    for name in order:
        if name in skipped:
            robots += [r for r in file_fleet.robots if r.name == name]
            opaque += [o for o in file_fleet.opaque if o.robot == name]
            continue
        state = cast(h.RobotState | None, merged.get(("robot", name)))
        if state is not None:
            robots.append(state.robot)
            opaque += [dataclasses.replace(t, robot=name) for t in state.opaque]
    file_tables = [o.name for o in file_fleet.opaque if o.robot is None]
    for name in [*file_tables, *(n for n in table_names if n not in file_tables)]:
        if name in skipped:  # the file's own, as its import left it
            opaque += [o for o in file_fleet.opaque if o.robot is None and o.name == name]
            continue
        t = cast(h.TableState | None, merged.get(("table", name)))
        if t is not None:
            opaque.append(t.table)
    names = [r.name for r in robots]
    selected = file_fleet.selected
    if selected is not None and selected not in names:
        # Gone (removed or renamed in the store): the robot that took its place
        # at the end, for a one-robot deployment file its new name.
        added = [n for n in names if n not in in_file]
        selected = added[0] if added else (names[0] if names else None)
    return Fleet(tuple(robots), selected, tuple(opaque))
