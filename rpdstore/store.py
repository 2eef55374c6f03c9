"""The store as one object: ``open_store(path_or_url)`` is the Python API's front door."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from sqlalchemy import Connection, Engine

from rpdstore import bulk, devices, diff, edit, ini, pipeline, reports, sync
from rpdstore import history as changes
from rpdstore.db import engine as db_engine
from rpdstore.db import history as db_history
from rpdstore.db import migrate
from rpdstore.db.history import Expect
from rpdstore.db.load import load_fleet, robot_id, robot_ids
from rpdstore.db.readonly import ResultTable, run_readonly
from rpdstore.devices import LogicalDevice
from rpdstore.errors import ConflictError, EditError, NotFoundError, ShapeError, UsageError
from rpdstore.model import Fleet, Shape2D
from rpdstore.query import DevicePose, Queries
from rpdstore.view import FleetView, RobotView, fleet_view, robot_view

PathOrUrl = str | os.PathLike[str] | None


@dataclass(frozen=True, slots=True)
class Plotted:
    """What :meth:`Store.plot` drew."""

    robot: str
    devices: int
    problem: str | None  # why the footprint is missing, if it is


@dataclass(frozen=True, slots=True)
class Edited:
    """What an edit wrote: its changeset (None: nothing changed) and the robots it changed."""

    changeset: int | None
    robots: tuple[str, ...]

    def __str__(self) -> str:
        if self.changeset is None:
            return "nothing to change"
        n = len(self.robots)
        return f"changeset {self.changeset}: {n} robot{'s' if n != 1 else ''} changed"


class Store:
    """An rpdstore store: RPD_Server services, import and export.

    Reads need an existing store at head; the first write creates a missing
    SQLite file at head.  Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path_or_url: PathOrUrl = None, *, wait: float = db_engine.DEFAULT_WAIT):
        self.url = db_engine.resolve_url(path_or_url)
        self.wait = wait
        self._engine: Engine | None = None
        self._writable = False
        self._stack = contextlib.ExitStack()
        self._queries: Queries | None = None

    # -- lifecycle ---------------------------------------------------------------------

    def __enter__(self) -> Store:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._stack.close()
        self._queries = None
        if self._engine is not None:
            self._engine.dispose()
            self._engine = None

    @property
    def display(self) -> str:
        return db_engine.display_name(self.url)

    def engine(self, *, write: bool = False) -> Engine:
        """The store's engine; ``write=True`` creates and migrates a new store first."""
        if self._engine is None or (write and not self._writable):
            if self._engine is not None:
                self.close()
            opener = migrate.open_for_write if write else migrate.open_for_read
            self._engine = opener(self.url, wait=self.wait)
            self._writable = write
        return self._engine

    @property
    def queries(self) -> Queries:
        if self._queries is None:
            eng = self.engine()
            raw = self._stack.enter_context(db_engine.autocommit_dbapi(eng))
            self._queries = Queries(eng, raw)
        return self._queries

    # -- RPD_Server services -----------------------------------------------------------

    def robot_name(self) -> str:
        return self.queries.robot_name()

    def revision(self) -> int:
        """The newest changeset's id (0 before any): what the HTTP ETags are made of."""
        return self.queries.revision()

    def robots(self) -> list[str]:
        return self.queries.robots()

    def get_param(self, name: str, robot: str | None = None) -> str:
        return self.queries.get_param(name, robot)

    def settings_for_module(self, module: str, alias: str = "", robot: str | None = None) -> str:
        return self.queries.settings_for_module(module, alias, robot)

    def alias_count(self, module: str, robot: str | None = None) -> int:
        return self.queries.alias_count(module, robot)

    def aliases(self, module: str, robot: str | None = None) -> list[str]:
        return self.queries.aliases(module, robot)

    def shape_2d(self, robot: str | None = None) -> Shape2D:
        return self.queries.shape_2d(robot)

    def setting(
        self,
        module: str,
        alias: str,
        key: str,
        section: str | None = None,
        robot: str | None = None,
    ) -> ini.Entry:
        """One key of a module's settings, as MRPT's CConfigFile reads it."""
        return self.queries.setting(module, alias, key, section, robot)

    # -- reporting ---------------------------------------------------------------------

    def sql(self, text: str, params: Mapping[str, Any] | None = None) -> ResultTable:
        """Run one query on a read-only connection: any write is refused, nothing changes."""
        self.engine()  # a missing store or one behind the code's revision: one clear error
        return run_readonly(self.url, text, params)

    def report(self, name: str, params: Mapping[str, str] | None = None) -> reports.Ran:
        """Run a built-in report (``rpdstore.reports``), read-only."""
        self.engine()
        return reports.run(self.url, name, params)

    def plot(
        self,
        out: str | os.PathLike[str],
        robot: str | None = None,
        joints: Mapping[int, float] | None = None,
    ) -> Plotted:
        """Draw a top view of the robot (its shape_2D and every device at its pose) to ``out``.

        ``joints`` as for :meth:`logical_device_pose`; a robot whose shape_2D is
        missing or malformed is drawn without a footprint (``Plotted.problem``).
        """
        from rpdstore import plot as pictures  # matplotlib only when drawing

        who = robot if robot is not None else self.robot_name()
        joints = dict(joints or {})
        found = self.all_logical_devices(who)
        joint_ids = {d.id for d in found if d.joint is not None}
        unknown = [j for j in joints if j not in joint_ids]
        if unknown:
            raise UsageError(f"robot {who!r}: --joint {unknown[0]}: no joint device of that id")
        problem: str | None = None
        try:
            shape: Shape2D | None = self.shape_2d(who)
        except (NotFoundError, ShapeError) as e:
            shape, problem = None, str(e)
        placed = []
        for d in found:
            where = self.logical_device_pose(d.id, joints, who).pose
            module = "" if d.module is None else f" ({d.module}:{d.alias})"
            placed.append(
                pictures.PlacedDevice(
                    label=f"{d.id} {d.type}{module}",
                    type=d.type,
                    x=where.x,
                    y=where.y,
                    yaw=where.yaw,
                    inferred=d.inferred,
                )
            )
        pictures.plot_robot(who, shape, placed, Path(out))
        return Plotted(who, len(placed), problem)

    # -- logical devices ---------------------------------------------------------------

    def all_logical_devices(self, robot: str | None = None) -> list[LogicalDevice]:
        return self.queries.all_logical_devices(robot)

    def find_logical_devices_by_type(
        self, type: str, robot: str | None = None
    ) -> list[LogicalDevice]:
        """The robot's devices of ``type`` (sonar, laser, ...; any case)."""
        return self.queries.find_logical_devices_by_type(type, robot)

    def logical_device_pose(
        self,
        device_id: int,
        joints: Mapping[int, float] | None = None,
        robot: str | None = None,
    ) -> DevicePose:
        """Device ``device_id``'s pose in the robot frame for the given joint values."""
        return self.queries.logical_device_pose(device_id, joints, robot)

    def select(
        self,
        robot: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Make ``robot`` the selected one (``selected_RPD``), as one changeset."""

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            robot_id(conn, robot)  # NotFoundError naming the robots there are
            db_history.put_selection(conn, robot, rec)
            return []

        return self._edit("select", actor, message or f"select {robot}", run, expect=expect)

    # -- history -----------------------------------------------------------------------

    def history(self, robot: str | None = None) -> list[db_history.ChangesetInfo]:
        """Changesets, newest first (only those touching ``robot``, if given)."""
        with db_engine.read_connection(self.engine()) as conn:
            return db_history.changesets(conn, robot=robot)

    def show(self, changeset: int) -> changes.Shown:
        """A changeset and exactly what it changed (before -> after)."""
        with db_engine.read_connection(self.engine()) as conn:
            return changes.show(conn, changeset)

    def revert(
        self,
        changeset: int,
        *,
        force: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> changes.Reverted:
        """Undo ``changeset`` as a new changeset (refused if later ones touched the same rows)."""
        self.engine()
        with db_engine.write_transaction(self.engine(write=True)) as conn:
            if expect is not None:
                expect.check(conn)
            return changes.revert(conn, changeset, force=force, actor=actor, message=message)

    def fleet_at(self, changeset: int) -> Fleet:
        """The whole store as it was right after ``changeset``."""
        with db_engine.read_connection(self.engine()) as conn:
            return db_history.fleet_at(conn, changeset)

    # -- editing -----------------------------------------------------------------------

    def _edit(
        self,
        command: str,
        actor: str | None,
        message: str,
        run: Callable[[Connection, db_history.Recorder], list[str]],
        *,
        create: bool = False,
        expect: Expect | None = None,
    ) -> Edited:
        if not create:
            self.engine()  # an existing store: an edit must not create an empty one
        with (
            self._removed_if_new_and_failing(),
            db_engine.write_transaction(self.engine(write=True)) as conn,
        ):
            if expect is not None:
                expect.check(conn)
            rec = db_history.Recorder()
            robots = run(conn, rec)
            cs = rec.commit(conn, command=command, actor=actor, message=message)
        return Edited(cs, tuple(robots))

    def _bulk_edit(
        self,
        change: edit.Edit,
        what: str,
        robots: Sequence[str],
        all_robots: bool,
        with_module: str | None,
        actor: str | None,
        message: str | None,
        expect: Expect | None,
    ) -> Edited:
        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            chosen = edit.choose(conn, robots, all_robots=all_robots, with_module=with_module)
            return edit.apply(conn, chosen, change, rec)

        return self._edit("edit", actor, message or what, run, expect=expect)

    def _robot_edit(
        self,
        robot: str,
        change: edit.Edit,
        what: str,
        actor: str | None,
        message: str | None,
        expect: Expect | None,
        *,
        check: Callable[[Connection], None] | None = None,
    ) -> Edited:
        """``change`` on exactly ``robot`` (a name, never a glob), as one changeset."""

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            robot_id(conn, robot)  # NotFoundError naming the robots there are
            if check is not None:
                check(conn)
            return edit.apply(conn, [robot], change, rec)

        return self._edit("edit", actor, message or what, run, expect=expect)

    def set_param(
        self,
        name: str,
        value: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Set a global parameter on the robots named (globs allowed) or all."""
        return self._bulk_edit(
            edit.set_param(name, value),
            f"param set {name}={value}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def replace_params(
        self,
        robot: str,
        params: Sequence[tuple[str, str]],
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Make ``robot``'s global parameters exactly ``params`` (name, value), in order."""
        return self._robot_edit(
            robot, edit.replace_params(params), f"param table of {robot}", actor, message, expect
        )

    def unset_param(
        self,
        name: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        return self._bulk_edit(
            edit.unset_param(name),
            f"param unset {name}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def set_settings(
        self,
        module: str,
        alias: str,
        config: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        allow_named_alias: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Set (or add) the settings table MODULE:ALIAS's text on the robots named."""
        return self._bulk_edit(
            edit.set_settings(module, alias, config, allow_named_alias=allow_named_alias),
            f"settings set {module}:{alias}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def remove_settings(
        self,
        module: str,
        alias: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        return self._bulk_edit(
            edit.remove_settings(module, alias),
            f"settings remove {module}:{alias}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def set_key(
        self,
        module: str,
        alias: str,
        key: str,
        value: str,
        *,
        section: str | None = None,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Set one key in the text of MODULE:ALIAS (ALIAS may be a glob) on robots having it."""
        where = f"[{section}] " if section is not None else ""
        return self._bulk_edit(
            edit.set_key(module, alias, key, value, section),
            f"settings set-key {module}:{alias} {where}{key}={value}",
            robots,
            all_robots,
            module,
            actor,
            message,
            expect,
        )

    def add_robot(
        self,
        name: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """A new robot with no parameters or settings (the store is created if missing)."""

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            edit.add_robot(conn, name, rec)
            return [name]

        return self._edit(
            "edit", actor, message or f"robot add {name}", run, create=True, expect=expect
        )

    def remove_robots(
        self,
        robots: Sequence[str],
        *,
        all_robots: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            if not robots and not all_robots:  # choose()'s hint names --robot, not arguments
                raise EditError("name the robots to remove (globs allowed) or pass --all")
            chosen = edit.choose(conn, robots, all_robots=all_robots)
            edit.remove_robots(conn, chosen, rec)
            return chosen

        what = "all robots" if all_robots else " ".join(robots)
        return self._edit("edit", actor, message or f"robot remove {what}", run, expect=expect)

    def rename_robot(
        self,
        old: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            edit.rename_robot(conn, old, new, rec)
            return [new]

        return self._edit("edit", actor, message or f"robot rename {old} {new}", run, expect=expect)

    def copy_robot(
        self,
        source: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            edit.copy_robot(conn, source, new, rec)
            return [new]

        return self._edit(
            "edit", actor, message or f"robot copy {source} {new}", run, expect=expect
        )

    def add_device(
        self,
        robot: str,
        device: edit.NewDevice,
        *,
        settings: tuple[str, str, str] | None = None,
        allow_named_alias: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Add a logical device to ``robot`` ("add sensor"), with its module's settings
        (``(module, alias, config)``) if given: one changeset.  Settings that exist
        already are kept (an empty or equal config) or refused, never overwritten."""
        # The device first: a robot without a device table gets one holding the
        # devices inferred from its modules as they were, not with the new one.
        steps = [edit.add_device(device)]
        if settings is not None:
            module, alias, config = settings
            steps.append(
                edit.add_settings(module, alias, config, allow_named_alias=allow_named_alias)
            )

        def bound_device_table(conn: Connection) -> None:
            name = devices.table_name(robot)
            if db_history.table_states(conn, [name]):
                raise ConflictError(
                    f"the store keeps table {name!r} unbound (from a file that did not list "
                    f"robot {robot!r}); re-import that file with the robot to edit its devices"
                )

        what = f"device add {device.type} to {robot}"
        return self._robot_edit(
            robot, edit.compose(*steps), what, actor, message, expect, check=bound_device_table
        )

    def remove_device(
        self,
        robot: str,
        device_id: int,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Remove logical device ``device_id`` from ``robot``'s device table."""
        what = f"device remove {device_id} from {robot}"
        return self._robot_edit(robot, edit.remove_device(device_id), what, actor, message, expect)

    def has_robot(self, robot: str) -> bool:
        """Whether the store has a robot of exactly that name."""
        with db_engine.read_connection(self.engine()) as conn:
            return bool(robot_ids(conn, [robot]))

    def robot_revision(self, robot: str) -> int:
        """``robot``'s revision: the newest changeset that touched it (its HTTP ETag)."""
        with db_engine.read_connection(self.engine()) as conn:
            robot_id(conn, robot)
            return db_history.robot_revisions(conn, [robot])[robot]

    def fleet_view(self, text: str = "", limit: int = 500) -> FleetView:
        """The robots whose name or model contains ``text``, with counts (the fleet page)."""
        with db_engine.read_connection(self.engine()) as conn:
            return fleet_view(conn, text, limit)

    def robot_view(self, robot: str) -> RobotView:
        """Everything about ``robot`` in one snapshot (see ``rpdstore.view``)."""
        with db_engine.read_connection(self.engine()) as conn:
            return robot_view(conn, robot)

    # -- import / export ---------------------------------------------------------------

    def import_file(
        self,
        path: str | os.PathLike[str],
        *,
        on_conflict: pipeline.OnConflict = "error",
        replace: bool = False,
        force: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> pipeline.ImportSummary:
        """Import one legacy file in one transaction (``replace=True``: on_conflict "replace")."""
        with self._removed_if_new_and_failing():
            return pipeline.import_file(
                self.engine(write=True),
                path,
                on_conflict="replace" if replace else on_conflict,
                force=force,
                actor=actor,
                message=message,
            )

    @contextlib.contextmanager
    def _removed_if_new_and_failing(self) -> Iterator[None]:
        """Remove a SQLite store that this call created, if the call fails.

        A failed import must leave things as they were, and "as they were" for a
        store that did not exist is no file at all.
        """
        path = db_engine.sqlite_path(self.url)
        fresh = path is not None and not path.exists()
        try:
            yield
        except BaseException:
            if fresh:
                self._remove_store()
            raise

    def _remove_store(self) -> None:
        self.close()
        path = db_engine.sqlite_path(self.url)
        if path is not None:
            db_engine.remove_sqlite_store(path)

    def preview_import(
        self, path: str | os.PathLike[str], *, on_conflict: pipeline.OnConflict = "replace"
    ) -> diff.FleetDiff:
        """What importing ``path`` (replacing its robots) would change; writes nothing.

        A store that does not exist yet counts as empty (and is not created).
        """
        if not db_engine.store_exists(self.url):
            return pipeline.preview_import(None, path, on_conflict=on_conflict)
        return pipeline.preview_import(self.engine(), path, on_conflict=on_conflict)

    def import_paths(
        self,
        paths: Sequence[str | os.PathLike[str]],
        *,
        pattern: str = "*",
        on_conflict: pipeline.OnConflict = "error",
        force: bool = False,
        progress: bulk.Progress | None = None,
        actor: str | None = None,
        message: str | None = None,
    ) -> bulk.BulkResult:
        """Import files and folders (recursively), each file in its own transaction.

        A store that this call creates is removed again if no file was imported.
        """
        path = db_engine.sqlite_path(self.url)
        fresh = path is not None and not path.exists()
        with self._removed_if_new_and_failing():
            result = bulk.import_paths(
                self.engine(write=True),
                paths,
                pattern=pattern,
                on_conflict=on_conflict,
                force=force,
                progress=progress,
                actor=actor,
                message=message,
            )
        if fresh and not any(
            isinstance(r, pipeline.ImportSummary) and r.status == "imported" for r in result.results
        ):
            self._remove_store()
        return result

    def export_file(
        self,
        out: str | os.PathLike[str],
        *,
        fmt: str | None = None,
        robots: list[str] | None = None,
        select: str | None = None,
        at: int | None = None,
    ) -> str:
        """Write the store (or ``robots``) as one legacy file; see ``pipeline.export_file``.

        ``at``: the store as it was right after that changeset.
        """
        return pipeline.export_file(
            self.engine(), out, fmt=fmt, robots=robots, select=select, at=at
        )

    def diff(self, a: str, b: str) -> diff.FleetDiff:
        """Compare two sides: legacy files, ``store``, ``store:ROBOT`` or ``@CHANGESET``.

        With a ``store:ROBOT`` side, both sides are narrowed to that robot.
        """

        def load(robots: list[str] | None, at: int | None = None) -> Fleet:
            with db_engine.read_connection(self.engine()) as conn:
                if at is not None:
                    return db_history.fleet_at(conn, at)
                return load_fleet(conn, robots)

        a_name, a_fleet = diff.resolve_side(a, load)
        b_name, b_fleet = diff.resolve_side(b, load)
        scoped = [s.split(":", 1)[1] for s in (a, b) if s.startswith("store:")]
        if scoped:
            a_fleet, b_fleet = diff.only(a_fleet, scoped), diff.only(b_fleet, scoped)
        return diff.diff_fleets(a_fleet, b_fleet, a_name, b_name)

    def sync(
        self,
        paths: Sequence[str | os.PathLike[str]] = (),
        *,
        pattern: str = "*",
        dry_run: bool = False,
        prefer: sync.Side | None = None,
        on_conflict: pipeline.OnConflict = "error",
        actor: str | None = None,
        message: str | None = None,
        progress: sync.Progress | None = None,
    ) -> sync.SyncResult:
        """Two-way sync of linked legacy files (no paths: all of them); see ``rpdstore.sync``."""
        if dry_run and not db_engine.store_exists(self.url):
            eng = None
        else:
            eng = self.engine(write=not dry_run)
        if eng is None:
            return sync.SyncResult(
                [
                    sync.FileSync(str(p), "linked", to_store=pipeline.preview_import(None, p))
                    for p in bulk.expand(paths, pattern)
                ]
            )
        with self._removed_if_new_and_failing():
            return sync.sync_paths(
                eng,
                paths,
                pattern=pattern,
                dry_run=dry_run,
                prefer=prefer,
                on_conflict=on_conflict,
                actor=actor,
                message=message,
                progress=progress,
            )

    def export_per_robot(
        self,
        folder: str | os.PathLike[str],
        *,
        fmt: str | None = None,
        robots: list[str] | None = None,
    ) -> list[pipeline.DeployedFile]:
        """One deployment file per robot in ``folder`` (see ``pipeline.export_per_robot``)."""
        return pipeline.export_per_robot(self.engine(), folder, fmt=fmt, robots=robots)


def open_store(path_or_url: PathOrUrl = None, *, wait: float = db_engine.DEFAULT_WAIT) -> Store:
    """The store at ``path_or_url``.

    A plain path means SQLite; None means ``$RPDSTORE_DB``, else ``./rpdstore.sqlite``.
    """
    return Store(path_or_url, wait=wait)
