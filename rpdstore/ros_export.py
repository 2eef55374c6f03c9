"""``export-ros``: one ROS 2 folder per robot, every file written or none.

A robot's folder (its name through ``rpdstore.filenames``, as ``export
--per-robot`` names its file, without a suffix) holds:

* ``<folder>.urdf``: its links and joints (``rpdstore.ros_urdf``);
* ``static_transforms.yaml``: its static devices' transforms;
* ``params/<MODULE>_<ALIAS>.yaml``: one ROS 2 parameter file per settings table
  (``rpdstore.ros_params``; the file names through ``rpdstore.filenames`` too).

As for ``export --per-robot`` (``rpdstore.deploy``): every file is made and
every path checked before anything is renamed; each new file is written as a
temporary file beside its target, and only when all of them are written and on
disk are they renamed into place, and the renames made durable.  A failure
before the renames removes the temporary files (and the folders the run
created): no file changed.  A file that already holds the same bytes is left as
it is.  Files the run does not write (a settings table removed since the last
run, a robot no longer in the store) are left alone.

Durability without an fsync per file: a fleet is hundreds of thousands of
small files, and an fsync each (then one per folder) made the journal's commits
most of the run.  Instead the run calls ``syncfs(2)`` once on the folder's file
system when every temporary file is written, and once after the renames
(``rpdstore.atomic.sync_file_systems``): the same guarantee, old or new bytes
after a crash, for one flush.  Where there is no ``syncfs`` (not Linux) each
file and folder is fsynced, :data:`WRITERS` at a time.

The robots are read and written :data:`BATCH` at a time, all from one read
transaction: a run's memory is one batch's (and a few hundred bytes for each
file it writes).  The names are safe by
construction (``rpdstore.filenames``) and the top folder is resolved once; a
robot's folder, its ``params/`` or a file that is a symbolic link is refused,
never followed.  The run holds ``rpdstore.atomic.folder_lock`` on the top
folder.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import Engine

from rpdstore.atomic import (
    folder_lock,
    fsync_folder,
    new_file_mode,
    remove_stale_temps,
    sync_file_systems,
)
from rpdstore.db.engine import read_connection, sqlite_files, sqlite_path
from rpdstore.db.ros_rows import RosRobot, robot_list, ros_robots
from rpdstore.deploy import NO_FILE_CHANGED, output_folder
from rpdstore.errors import ExportError, OutputError, RpdstoreError, ShapeError
from rpdstore.filenames import deployment_names
from rpdstore.model import Shape2D
from rpdstore.pipeline import gc_paused
from rpdstore.query import parse_shape
from rpdstore.ros_params import node_names, parameter_file, ros_name
from rpdstore.ros_urdf import static_transforms, urdf

__all__ = [
    "PARAMS",
    "STATIC",
    "WRITERS",
    "PartialRenameError",
    "RosExport",
    "export_ros",
    "robot_files",
]

#: The folder of a robot's parameter files, and its static transforms' file.
PARAMS = "params"
STATIC = "static_transforms.yaml"
#: Threads fsyncing files one by one where there is no syncfs (module doc).
WRITERS = 32
_TOKEN = "abcdefghijklmnopqrstuvwxyz0123456789_"  # atomic.TEMP_PATTERN's characters
#: Robots read and written at a time: a run's memory is one batch's, not the fleet's.
BATCH = 1_000


@dataclass(frozen=True, slots=True)
class RosExport:
    """One robot's folder: how many files it has, and how many this run wrote."""

    robot: str
    folder: Path
    files: int
    written: int
    problem: str | None = None  # why base_link has no footprint, if it has none


class PartialRenameError(OutputError):
    """A rename failed after others succeeded: those files are new, the rest old."""


def shape_of(robot: RosRobot) -> tuple[Shape2D | None, str | None]:
    """The robot's footprint, or None and why (no ``shape_2D``, or a malformed one)."""
    if robot.shape is None:
        return None, None
    try:
        return parse_shape(robot.shape, robot.name), None
    except ShapeError as e:
        return None, f"{e}: base_link has no geometry"


def robot_files(
    robot: RosRobot, stem: str
) -> tuple[dict[str, bytes], dict[str, bytes], str | None]:
    """A robot's files: (in its folder, in its ``params/``) name -> bytes, and a problem."""
    shape, problem = shape_of(robot)
    top = {
        f"{stem}.urdf": urdf(robot.name, robot.devices, shape).encode("utf-8", "surrogatepass"),
        STATIC: static_transforms(robot.name, robot.devices).encode("utf-8", "surrogatepass"),
    }
    nodes = node_names([(m, a) for m, a, _ in robot.settings])
    # A table whose node name is another's too (HAD_A + B_1 and HAD_A_B + 1, HAD-A and
    # HAD_A) is told apart by a hash, in its node's name and its file's; the others
    # keep MODULE_ALIAS.yaml, whatever a clash of one robot's tables renames.
    keys = [
        f"{m}_{a}" if node == ros_name(f"{m}_{a}") else f"{m}:{a}"
        for (m, a, _), node in zip(robot.settings, nodes, strict=True)
    ]
    names = deployment_names(keys, ".yaml")
    params = {
        names[k]: parameter_file(robot.name, m, a, entries, node).encode("utf-8", "surrogatepass")
        for k, (m, a, entries), node in zip(keys, robot.settings, nodes, strict=True)
    }
    return top, params, problem


def export_ros(
    engine: Engine, folder: str | os.PathLike[str], robots: list[str] | None = None
) -> list[RosExport]:
    """A ROS 2 folder per robot (all, or ``robots``) in ``folder``: all files or none."""
    try:
        return _export(engine, Path(folder), robots)
    except PartialRenameError:
        raise
    except RpdstoreError as e:
        e.args = (f"{e}; {NO_FILE_CHANGED}",)
        raise


class _Run:
    """The folders a run created and the temporary files it wrote (to undo a failure)."""

    def __init__(self, engine: Engine) -> None:
        self.created: list[Path] = []
        self.folders: list[Path] = []
        self.temps: list[tuple[str, str]] = []  # (temporary file, its target)
        self.token = "".join(secrets.choice(_TOKEN) for _ in range(8))
        # A new file's mode, 0o666 & ~umask, read once (a path that cannot exist).
        self.new_mode = new_file_mode(Path(os.devnull, "no such file"))
        store = sqlite_path(engine.url.render_as_string(hide_password=False))
        self.store_files = (
            set() if store is None else {str(p) for p in sqlite_files(store.resolve())}
        )

    def folder(self, parent: Path, name: str) -> Path:
        """``parent/name`` (``parent`` resolved), created if missing; never a link."""
        path = parent / _plain(name)
        self.folders.append(path)
        try:
            mode = path.lstat().st_mode
        except FileNotFoundError:
            try:
                path.mkdir()
            except OSError as e:
                raise OutputError(f"{path}: cannot create the folder: {e.strerror}") from None
            self.created.append(path)
            return path
        if stat.S_ISLNK(mode):
            raise ExportError(f"{path}: is a symbolic link; export folders must be plain folders")
        if not stat.S_ISDIR(mode):
            raise OutputError(f"{path}: is not a folder; move it away")
        remove_stale_temps(path)
        return path

    def file(self, folder: Path, name: str, data: bytes) -> bool:
        """Write ``data`` for ``folder/name`` as a temporary file, unless it holds it already.

        Plain ``os`` calls on ``str`` paths: a fleet run does this 300,000 times.
        """
        path = os.path.join(folder, _plain(name))
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            st = None
        except OSError as e:
            raise OutputError(f"{path}: cannot check the file: {e.strerror}") from None
        if st is not None:
            if not stat.S_ISREG(st.st_mode):  # a link too: never written through
                raise OutputError(f"{path}: is not a regular file; move it away")
            if st.st_size == len(data) and _read(path) == data:
                return False
        if path in self.store_files:
            raise ExportError(f"{path}: is the store itself; export to another folder")
        # One name per target (the run holds the folder lock and removed stale temps):
        # the same 8 characters for every file of the run, O_EXCL against anything else.
        tmp = os.path.join(folder, f".{name}.rpdstore-{self.token}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
        except OSError as e:
            raise OutputError(f"{path}: cannot write: {e.strerror}") from None
        try:
            os.fchmod(fd, stat.S_IMODE(st.st_mode) if st is not None else self.new_mode)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
        except OSError as e:
            os.close(fd)
            os.unlink(tmp)
            raise OutputError(f"{path}: cannot write: {e.strerror}") from None
        os.close(fd)
        self.temps.append((tmp, path))
        return True

    def durable(self, target: Path) -> None:
        """The temporary files on disk: one syncfs, or else an fsync each (in threads)."""
        if not sync_file_systems([target, *self.folders]):
            with ThreadPoolExecutor(WRITERS) as pool:
                list(pool.map(_fsync_file, [t for t, _ in self.temps]))

    def undo(self) -> None:
        self.discard(t for t, _ in self.temps)
        for path in reversed(self.created):
            with contextlib.suppress(OSError):
                path.rmdir()

    @staticmethod
    def discard(temps: Iterable[str]) -> None:
        for tmp in temps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)


def _fsync_file(path: str) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as e:
        raise OutputError(f"{path}: cannot write: {e.strerror}") from None


def _plain(name: str) -> str:
    """A name made here (a safe file name), checked once more: never a path elsewhere."""
    if not name or name in (".", "..") or "/" in name or "\0" in name:
        raise ExportError(f"file name {name!r} would leave its folder")
    return name


def _read(path: str) -> bytes | None:
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError:
        return None


def _export(engine: Engine, target: Path, robots: list[str] | None) -> list[RosExport]:
    output_folder(target)
    with gc_paused(), folder_lock(target):
        target = target.resolve()
        remove_stale_temps(target)
        run = _Run(engine)
        done: list[RosExport] = []
        try:
            # One read transaction: every batch from the same snapshot of the store.
            with read_connection(engine) as conn:
                listed = robot_list(conn, robots or None)
                stems = deployment_names([name for _id, name in listed], "")
                for i in range(0, len(listed), BATCH):
                    for r in ros_robots(conn, listed[i : i + BATCH]):
                        done.append(_robot(run, target, r, stems[r.name]))
            run.durable(target)
        except BaseException:
            run.undo()
            raise
        _rename_all(run, target)
    return done


def _robot(run: _Run, target: Path, r: RosRobot, stem: str) -> RosExport:
    top, params, problem = robot_files(r, stem)
    folder = run.folder(target, stem)
    pfolder = run.folder(folder, PARAMS)
    written = sum(run.file(folder, n, b) for n, b in top.items())
    written += sum(run.file(pfolder, n, b) for n, b in params.items())
    return RosExport(r.name, folder, len(top) + len(params), written, problem)


def _rename_all(run: _Run, target: Path) -> None:
    """Every temporary file renamed into place, then the renames made durable."""
    moves = run.temps
    renamed = 0
    try:
        for tmp, path in moves:
            try:
                os.replace(tmp, path)
            except OSError as e:
                done = (
                    f"{renamed:,} files renamed before it are new, the other"
                    f" {len(moves) - renamed:,} old"
                    if renamed
                    else NO_FILE_CHANGED
                )
                raise PartialRenameError(
                    f"{path}: cannot rename into place: {e.strerror or e}; {done}"
                ) from None
            renamed += 1
    finally:
        _Run.discard([t for t, _ in moves[renamed:]])
        if not sync_file_systems([target, *run.folders]):
            touched = [Path(os.path.dirname(p)) for _, p in moves[:renamed]]
            touched += [c.parent for c in run.created]
            with ThreadPoolExecutor(WRITERS) as pool:
                list(pool.map(fsync_folder, dict.fromkeys(touched)))
