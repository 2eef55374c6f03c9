"""The store as one object: ``open_store(path_or_url)`` is the Python API's front door.

:class:`Store` is put together from its parts by concern: ``store_core`` (naming,
opening and closing the store), ``store_edits`` (every edit, one changeset
each), ``store_profiles`` (layered profiles), ``store_files`` (legacy files in and
out), ``store_ros`` (URDF and ROS 2 parameter files out, URDF in), and here the RPD_Server
services, reports, devices, history and views.  ``import rpdstore`` loads none
of SQLAlchemy, Alembic or the codec: each method imports what it needs.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rpdstore.db import direct
from rpdstore.errors import NotFoundError, ShapeError, UsageError
from rpdstore.model import Shape2D
from rpdstore.store_core import PathOrUrl
from rpdstore.store_edits import Edited
from rpdstore.store_files import FileMethods
from rpdstore.store_profiles import ProfileEdit, ProfileMethods
from rpdstore.store_ros import RosMethods

if TYPE_CHECKING:
    from rpdstore import history as changes
    from rpdstore import ini, reports
    from rpdstore.db import changelog, timeline
    from rpdstore.db.readonly import Limits, ResultTable
    from rpdstore.db.timeline import Expect
    from rpdstore.devices import LogicalDevice
    from rpdstore.fleet_edit import BulkChange, BulkPreview
    from rpdstore.fleet_table import FleetFilter, FleetQuery, FleetTable, Selection
    from rpdstore.model import Fleet, Robot
    from rpdstore.query import DevicePose
    from rpdstore.view import RobotView

__all__ = ["Edited", "Plotted", "ProfileEdit", "Store", "open_store"]


@dataclass(frozen=True, slots=True)
class Plotted:
    """What :meth:`Store.plot` drew."""

    robot: str
    devices: int
    problem: str | None  # why the footprint is missing, if it is


class Store(ProfileMethods, FileMethods, RosMethods):
    """An rpdstore store: RPD_Server services, import and export.

    Reads need an existing store at head and never write: on SQLite they need
    read access only, to the file alone (``rpdstore.db.direct``).  The first
    write creates a missing SQLite file at head; ``read_only=True`` refuses
    every write.  Use as a context manager, or call :meth:`close`.
    """

    def __enter__(self) -> Store:
        return self

    # -- RPD_Server services -----------------------------------------------------------

    def robot_name(self) -> str:
        return self.queries.robot_name()

    def revision(self) -> int:
        """The newest changeset's id (0 before any): what the HTTP ETags are made of."""
        return self.queries.revision()

    def answer_revision(self, robot: str | None = None) -> int | None:
        """The newest changeset the services' answers for ``robot`` depend on (None: no
        such robot, or none selected): what the run-time HTTP ETags are made of."""
        return self.queries.answer_revision(robot)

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

    def sql(
        self, text: str, params: Mapping[str, Any] | None = None, limits: Limits | None = None
    ) -> ResultTable:
        """Run one query on a read-only connection: any write is refused, nothing changes.

        ``limits`` bound its time and its result (``rpdstore.db.readonly.Limits``).
        """
        from rpdstore.db.readonly import run_readonly

        self.engine()  # a missing store or one behind the code's revision: one clear error
        return run_readonly(self.url, text, params, limits)

    def report(
        self, name: str, params: Mapping[str, str] | None = None, limits: Limits | None = None
    ) -> reports.Ran:
        """Run a built-in report (``rpdstore.reports``), read-only, within ``limits``."""
        from rpdstore import reports

        self.engine()
        return reports.run(self.url, name, params, limits)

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

    # -- history -----------------------------------------------------------------------

    def history(self, robot: str | None = None) -> list[timeline.ChangesetInfo]:
        """Changesets, newest first (only those touching ``robot``, if given)."""
        from rpdstore.db import engine as db_engine
        from rpdstore.db import timeline

        if robot is not None:
            robot = self.queries.stored_robot(robot)
        with db_engine.read_connection(self.engine()) as conn:
            return timeline.changesets(conn, robot=robot)

    def show(self, changeset: int) -> changes.Shown:
        """A changeset and exactly what it changed (before -> after)."""
        from rpdstore import history as changes
        from rpdstore.db import engine as db_engine

        with db_engine.read_connection(self.engine()) as conn:
            return changes.show(conn, changeset)

    def history_page(
        self,
        where: changelog.HistoryFilter | None = None,
        *,
        before: int | None = None,
        after: int | None = None,
        limit: int = 50,
    ) -> changelog.HistoryPage:
        """One page of the changesets matching ``where``, newest first: those below
        ``before``, or the ``limit`` just above ``after`` (see ``rpdstore.db.changelog``)."""
        from rpdstore.db import changelog
        from rpdstore.db import engine as db_engine

        where = self._stored_filter(where)
        with db_engine.read_connection(self.engine()) as conn:
            return changelog.history_page(conn, where, before=before, after=after, limit=limit)

    def actors(self) -> list[str]:
        """Who made changesets, most recent first (at most 200 names)."""
        from rpdstore.db import changelog
        from rpdstore.db import engine as db_engine

        with db_engine.read_connection(self.engine()) as conn:
            return changelog.actors(conn)

    def changeset_view(
        self,
        changeset: int,
        where: changelog.HistoryFilter | None = None,
        *,
        offset: int = 0,
        limit: int = 100,
        only: str | None = None,
    ) -> changelog.ChangesetView:
        """A changeset for its page, in one snapshot: its changes to a slice of its robots
        (or to robot ``only``) and its neighbours among the changesets matching ``where``."""
        from rpdstore.db import changelog
        from rpdstore.db import engine as db_engine

        where = self._stored_filter(where)
        if only is not None:
            only = self.queries.stored_robot(only)
        with db_engine.read_connection(self.engine()) as conn:
            return changelog.changeset_view(
                conn, changeset, where, offset=offset, limit=limit, only=only
            )

    def _stored_filter(self, where: changelog.HistoryFilter | None) -> changelog.HistoryFilter:
        from dataclasses import replace

        from rpdstore.db import changelog

        where = where or changelog.HistoryFilter()
        if where.robot is None:
            return where
        return replace(where, robot=self.queries.stored_robot(where.robot))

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
        from rpdstore import history as changes
        from rpdstore.db import engine as db_engine

        self.engine()
        with db_engine.write_transaction(self.engine(write=True)) as conn:
            if expect is not None:
                expect.check(conn)
            return changes.revert(conn, changeset, force=force, actor=actor, message=message)

    def preview_revert(self, changeset: int, *, force: bool = False) -> changes.RevertPlan:
        """What :meth:`revert` would write, and the later changesets it would clash with,
        without writing (``plan.revision``: the store's revision it was computed at)."""
        from rpdstore import history as changes
        from rpdstore.db import engine as db_engine

        with db_engine.read_connection(self.engine()) as conn:
            return changes.plan_revert(conn, changeset, force=force)

    def fleet_at(self, changeset: int) -> Fleet:
        """The whole store as it was right after ``changeset``."""
        from rpdstore.db import engine as db_engine
        from rpdstore.db import timeline

        with db_engine.read_connection(self.engine()) as conn:
            return timeline.fleet_at(conn, changeset)

    def robot_at(self, robot: str, changeset: int) -> Robot | None:
        """Robot ``robot`` (exactly that name) as it was right after ``changeset``
        (None: not there then): what the editor merges a conflicting save against."""
        from rpdstore.db import engine as db_engine
        from rpdstore.db import timeline

        with db_engine.read_connection(self.engine()) as conn:
            state = timeline.robot_at(conn, robot, changeset)
        return None if state is None else state.robot

    def has_robot(self, robot: str) -> bool:
        """Whether the store has a robot of exactly that name."""
        from rpdstore.db import engine as db_engine
        from rpdstore.db.load import robot_ids

        robot = self.queries.stored_robot(robot)
        with db_engine.read_connection(self.engine()) as conn:
            return bool(robot_ids(conn, [robot]))

    def robot_revision(self, robot: str) -> int:
        """``robot``'s revision: the newest changeset that touched it (its HTTP ETag)."""
        from rpdstore.db import engine as db_engine
        from rpdstore.db import timeline
        from rpdstore.db.load import robot_id

        robot = self.queries.stored_robot(robot)
        with db_engine.read_connection(self.engine()) as conn:
            robot_id(conn, robot)
            return timeline.robot_revisions(conn, [robot])[robot]

    def fleet_table(self, query: FleetQuery | None = None) -> FleetTable:
        """One page of the fleet, filtered and sorted, with counts (``rpdstore.fleet_table``)."""
        from rpdstore import fleet_table as ft
        from rpdstore.db import engine as db_engine

        with db_engine.read_connection(self.engine()) as conn:
            return ft.fleet_table(conn, query or ft.FleetQuery())

    def fleet_selection(self, filter: FleetFilter) -> Selection:
        """Every robot ``filter`` matches, with its revision: what a bulk edit over it edits."""
        from rpdstore import fleet_table as ft
        from rpdstore.db import engine as db_engine

        with db_engine.read_connection(self.engine()) as conn:
            return ft.selection(conn, filter)

    def preview_bulk_edit(self, robots: Sequence[str], change: BulkChange) -> BulkPreview:
        """What ``change`` would do to ``robots``, computed in memory: nothing is written."""
        from rpdstore import fleet_edit
        from rpdstore.db import engine as db_engine

        with db_engine.read_connection(self.engine()) as conn:
            return fleet_edit.preview(conn, robots, change)

    def robot_view(self, robot: str) -> RobotView:
        """Everything about ``robot`` in one snapshot (see ``rpdstore.view``)."""
        from rpdstore.db import engine as db_engine
        from rpdstore.view import robot_view

        robot = self.queries.stored_robot(robot)
        with db_engine.read_connection(self.engine()) as conn:
            return robot_view(conn, robot)


def open_store(
    path_or_url: PathOrUrl = None,
    *,
    wait: float = direct.DEFAULT_WAIT,
    read_only: bool = False,
) -> Store:
    """The store at ``path_or_url``.

    A plain path means SQLite; None means ``$RPDSTORE_DB``, else ``./rpdstore.sqlite``.
    Reads never write, whatever ``read_only`` says; ``read_only=True`` also
    refuses every write (a :class:`~rpdstore.StoreError`), for code that must
    not change the store by mistake.
    """
    return Store(path_or_url, wait=wait, read_only=read_only)
