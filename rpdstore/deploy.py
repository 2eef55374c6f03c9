"""Deployment folders: one legacy file per robot (``export --per-robot``), all or nothing.

A run changes every file it has to or none.  Before anything is written, every
robot is encoded in the chosen format and every target path checked (inside the
folder, no symbolic link, a regular file or nothing, not the store).  Each new
file is then written as a temporary file in the folder (``rpdstore.atomic``:
``.<file name>.rpdstore-<8 of [a-z0-9_]>.tmp``) and fsynced; only when all of
them are written are they renamed into place, and the folder fsynced.  A
failure before the renames removes the temporary files: no file changed.  A
rename failing half-way (which takes the folder changing under the run) is
reported with the exact files renamed before it.

A run holds ``rpdstore.atomic.folder_lock`` on the folder, and first removes
the temporary files (by that exact pattern) of an earlier run that was killed.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import Engine

from rpdstore.atomic import (
    folder_lock,
    fsync_folder,
    new_file_mode,
    remove_stale_temps,
    write_temp,
)
from rpdstore.db.engine import read_connection
from rpdstore.db.export_rows import TableRef, current_rows, robot_contents, table_contents
from rpdstore.db.links import links
from rpdstore.errors import (
    EditedLinkedFileError,
    ExportError,
    InputError,
    OutputError,
    RpdstoreError,
)
from rpdstore.export_stream import BATCH
from rpdstore.filenames import deployment_names, inside
from rpdstore.importers.csimpledb.files import encode
from rpdstore.importers.csimpledb.mapping import fleet_to_document
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, OpaqueTable, Robot
from rpdstore.pipeline import Format, _refuse_store_path, format_for, gc_paused

SUFFIX: dict[str, str] = {"xml": ".db", "binary": ".bin", "gzip": ".bin.gz"}
#: Appended to the one line of an error that stopped a run before any rename.
NO_FILE_CHANGED = "no file changed"


@dataclass(frozen=True, slots=True)
class DeployedFile:
    robot: str
    path: Path
    written: bool  # False: the file already held exactly these bytes


class PartialDeployError(OutputError):
    """A rename failed after others succeeded: those files are new, the rest old."""

    def __init__(self, failed: Path, problem: str, renamed: list[Path], left: int) -> None:
        self.failed = failed
        self.renamed = tuple(renamed)
        if renamed:
            done = (
                f"{len(renamed)} file{'s' if len(renamed) != 1 else ''} renamed before it are "
                f"new ({', '.join(p.name for p in renamed)}), the other {left} old"
            )
        else:
            done = NO_FILE_CHANGED
        super().__init__(f"{failed}: cannot rename into place: {problem}; {done}")


def export_per_robot(
    engine: Engine,
    folder: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    robots: list[str] | None = None,
    force: bool = False,
) -> list[DeployedFile]:
    """One legacy file per robot in ``folder``, each selecting its own robot: all or none.

    So the old RPD_Server on each robot reads exactly its own descriptor: its
    RPD_list entry, global parameters, settings and the opaque tables that
    travel with it (tables bound to no robot are not deployed).  File names
    come from robot names through ``rpdstore.filenames`` (safe, distinct on
    every file system, inside ``folder``).  A file that would not change is not
    rewritten; the others are replaced together (module docstring): an error
    before the renames ends with ``; no file changed`` and leaves every file
    and no temporary file, one during them is a :class:`PartialDeployError`.
    Files of robots no longer in the store are left alone.  A file linked for
    sync that was edited since its last sync (its bytes are not those the link
    recorded) would lose those edits: the export is refused
    (:class:`EditedLinkedFileError`) unless ``force``.
    """
    try:
        return _deploy(engine, Path(folder), format_for("", fmt), robots, force)
    except PartialDeployError:
        raise
    except RpdstoreError as e:
        raise _unchanged(e) from None


def _deploy(
    engine: Engine, folder: Path, chosen: Format, robots: list[str] | None, force: bool
) -> list[DeployedFile]:
    target = output_folder(folder)
    with gc_paused(), folder_lock(target):
        remove_stale_temps(target)
        temps: dict[str, Path] = {}
        try:
            with read_connection(engine) as conn:
                # Names first, contents a batch of robots at a time: a run holds one
                # batch, not the fleet (export_stream.BATCH).
                rows = current_rows(conn, robots or None)
                refs = rows.robots
                names = deployment_names([r.name for r in refs], SUFFIX[chosen])
                paths = {r.name: inside(target, names[r.name]) for r in refs}
                for path in paths.values():
                    _check_target(engine, path)
                bound: dict[str, list[TableRef]] = {}
                for t in rows.opaque:
                    if t.robot is not None:
                        bound.setdefault(t.robot, []).append(t)
                for start in range(0, len(refs), BATCH):
                    batch = refs[start : start + BATCH]
                    tables = table_contents(conn, [t for r in batch for t in bound.get(r.name, ())])
                    own: dict[str, list[OpaqueTable]] = {}
                    for o in tables:
                        own.setdefault(o.robot or "", []).append(o)
                    contents = robot_contents(conn, batch)
                    for ref, (params, settings) in zip(batch, contents, strict=True):
                        robot = Robot(
                            ref.name,
                            tuple(GlobalParam(k, v) for k, v in params),
                            tuple(ModuleSettings(m, a, c) for m, a, c in settings),
                            ref.encoding,
                        )
                        path = paths[ref.name]
                        one = Fleet((robot,), ref.name, tuple(own.get(ref.name, ())))
                        try:
                            data = encode(fleet_to_document(one), chosen)
                        except InputError as e:
                            raise e.with_path(path) from None
                        if not _same_bytes(path, data):
                            temps[ref.name] = write_temp(
                                target, path.name, data, new_file_mode(path)
                            )
            if not force:
                _refuse_edited_links(engine, [paths[n] for n in temps])
        except BaseException:
            _discard(temps.values())
            raise
        _rename_all(target, [(temps[n], paths[n]) for n in sorted(temps, key=names.__getitem__)])
    return [DeployedFile(r.name, paths[r.name], r.name in temps) for r in refs]


def output_folder(target: Path) -> Path:
    """``target``, made if missing; one-line errors for a file there or no permission."""
    try:
        target.mkdir(exist_ok=True)
    except FileExistsError:
        raise ExportError(f"{target}: exists and is not a folder") from None
    except OSError as e:
        raise ExportError(f"{target}: cannot create the folder: {e.strerror}") from None
    return target


def _unchanged(e: RpdstoreError) -> RpdstoreError:
    """``e`` (same type, so callers can tell it), its line ending in "no file changed"."""
    e.args = (f"{e}; {NO_FILE_CHANGED}",)
    return e


def _check_target(engine: Engine, path: Path) -> None:
    """A deployment file is a regular file or nothing (``inside`` refused links)."""
    try:
        mode = path.lstat().st_mode
    except FileNotFoundError:
        mode = None
    except OSError as e:
        raise OutputError(f"{path}: cannot check the file: {e.strerror}") from None
    if mode is not None and stat.S_ISDIR(mode):
        raise OutputError(f"{path}: is a folder, not a deployment file; move it away")
    if mode is not None and not stat.S_ISREG(mode):
        raise OutputError(f"{path}: is not a regular file; move it away")
    _refuse_store_path(engine, path)


def _discard(temps: Iterable[Path]) -> None:
    for tmp in temps:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _rename_all(folder: Path, moves: list[tuple[Path, Path]]) -> None:
    """Rename every temporary file into place, then fsync the folder."""
    renamed: list[Path] = []
    try:
        for i, (tmp, path) in enumerate(moves):
            try:
                os.replace(tmp, path)
            except OSError as e:
                _discard(t for t, _ in moves[i:])
                raise PartialDeployError(
                    path, e.strerror or str(e), renamed, len(moves) - i
                ) from None
            renamed.append(path)
    except BaseException:
        _discard(t for t, _ in moves[len(renamed) :])
        raise
    finally:
        if renamed:
            fsync_folder(folder)


def _refuse_edited_links(engine: Engine, paths: list[Path]) -> None:
    """Refuse to overwrite linked files edited since their last sync (their edits would go)."""
    resolved = {str(p.resolve()): p for p in paths}
    with read_connection(engine) as conn:
        known = links(conn, list(resolved))
    edited = [
        resolved[k]
        for k, link in known.items()
        if _sha256_of(resolved[k]) not in (None, link.sha256)
    ]
    if edited:
        raise EditedLinkedFileError([os.fspath(p) for p in edited])


def _sha256_of(path: Path) -> str | None:
    try:
        with path.open("rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return None


def _same_bytes(path: Path, data: bytes) -> bool:
    try:
        if path.stat().st_size != len(data):
            return False
        return path.read_bytes() == data
    except OSError:
        return False
