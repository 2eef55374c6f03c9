"""The ROS 2 methods of :class:`rpdstore.Store`: URDF, parameter files, and URDF in.

``export_ros`` writes a folder per robot (``rpdstore.ros_export``), ``urdf``
is one robot's URDF as text (what ``GET /api/v1/robots/{robot}/urdf`` sends),
and ``import_urdf`` reads a URDF's links and joints into a robot's
``RPD_logical_devices`` table as one changeset (``rpdstore.ros_urdf_read``).
The conversion modules are imported by the methods: opening a store to read
does not load lxml.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from rpdstore.errors import InputError, NotFoundError, ShapeError
from rpdstore.store_edits import Edited, EditMethods

if TYPE_CHECKING:
    from sqlalchemy import Connection

    from rpdstore.db import history as db_history
    from rpdstore.db.timeline import Expect
    from rpdstore.model import Shape2D
    from rpdstore.ros_export import RosExport


class RosMethods(EditMethods):
    """ROS 2 out (URDF, parameter files, static transforms) and URDF in."""

    def export_ros(
        self, folder: str | os.PathLike[str], *, robots: list[str] | None = None
    ) -> list[RosExport]:
        """A ROS 2 folder per robot (all, or ``robots``) in ``folder``: all files or none."""
        from rpdstore import ros_export

        return ros_export.export_ros(self.engine(), folder, robots)

    def urdf(self, robot: str | None = None) -> str:
        """The robot's URDF (the selected robot's without ``robot``), as export-ros writes it."""
        from rpdstore import ros_urdf

        who = robot if robot is not None else self.queries.robot_name()
        devices = self.queries.all_logical_devices(who)  # NotFoundError for no such robot
        shape: Shape2D | None
        try:
            shape = self.queries.shape_2d(who)
        except (NotFoundError, ShapeError):  # no footprint, or a malformed one: no geometry
            shape = None
        return ros_urdf.urdf(who, devices, shape)

    def import_urdf(
        self,
        path: str | os.PathLike[str],
        *,
        robot: str,
        create: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Replace ``robot``'s logical devices by a URDF's links and joints: one changeset.

        ``create``: add the robot first if the store has none of that name.
        """
        from rpdstore import devices, edit, robot_writes, ros_urdf_read
        from rpdstore.db import history as db_history
        from rpdstore.db.load import robot_id, robot_ids
        from rpdstore.errors import ConflictError

        found = ros_urdf_read.read_urdf(_read_bounded(Path(path)), path)

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            if create and not robot_ids(conn, [robot]):
                robot_writes.add_robot(conn, robot, rec)
            robot_id(conn, robot)  # NotFoundError naming the robots there are
            name = devices.table_name(robot)
            if db_history.table_states(conn, [name]):
                raise ConflictError(
                    f"the store keeps table {name!r} unbound (from a file that did not list "
                    f"robot {robot!r}); re-import that file with the robot to edit its devices"
                )
            return robot_writes.apply(conn, [robot], edit.replace_devices(found), rec)

        what = f"import-urdf {Path(path).name} into {robot}"
        return self._edit("edit", actor, message or what, run, create=create, expect=expect)


def _read_bounded(path: Path) -> bytes:
    """The file's bytes, refused past the reader's limit before they are all read."""
    from rpdstore.ros_urdf_read import MAX_SIZE

    try:
        with path.open("rb") as f:
            data = f.read(MAX_SIZE + 1)
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror}") from None
    if len(data) > MAX_SIZE:
        raise InputError(path, f"holds more than {MAX_SIZE:,} bytes, the limit of a URDF")
    return data
