"""Replace a file so that readers (and crashes) see either the old or the new bytes.

Measured on this kind of machine (DESIGN.md §6): ``open(path, "w")`` tore under
SIGKILL in 10 of 200 runs; a temporary file in the same folder, fsync, ``os.replace``
and an fsync of the folder tore in none.

Temporary files are named ``.<target name>.rpdstore-<8 characters>.tmp`` (the 8
from ``[a-z0-9_]``, as :func:`tempfile.mkstemp` draws them; :data:`TEMP_PATTERN`)
in the target's folder.  A run killed between creating one and renaming it
leaves it behind; the next write into that folder removes it
(:func:`remove_stale_temps`); a target name over 200 bytes is carried as
``~`` and a hash.  Writers hold an exclusive ``flock`` on the folder
while they create, write and rename their temporary files
(:func:`folder_lock`), so a temporary file found while holding that lock is
one no live rpdstore process is still writing.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import BinaryIO

from rpdstore.errors import OutputError

#: The names of rpdstore's temporary files (group ``target``: the file they replace,
#: or ``~`` and 32 hex digits of its SHA-256 where the name is too long to carry).
TEMP_PATTERN = re.compile(r"\.(?P<target>.+)\.rpdstore-[a-z0-9_]{8}\.tmp", re.DOTALL)
#: Bytes of a target name a temporary file's name carries (255-byte name limits).
_LONGEST = 200


def _umask() -> int:
    """The process's umask, read where Linux shows it: setting it to read it back would
    leave other threads (the server's) creating files under umask 0 for a moment."""
    try:
        with open("/proc/self/status", "rb") as f:
            for line in f:
                if line.startswith(b"Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    current = os.umask(0)
    os.umask(current)
    return current


def new_file_mode(target: Path) -> int:
    """The permission bits a rewrite of ``target`` gets: its own, or ``0o666 & ~umask``."""
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except (FileNotFoundError, NotADirectoryError):
        return 0o666 & ~_umask()


@contextlib.contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``folder`` (blocking) while rpdstore writes in it.

    Not reentrant: a process holding it must not take it again for the same folder.
    """
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError as e:
        raise OutputError(f"{folder}: cannot open the folder: {e.strerror}") from None
    try:
        with contextlib.suppress(OSError):  # a file system without flock: unlocked
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _temp_target(name: str) -> str:
    """``name`` as a temporary file's name carries it: hashed if too long for one."""
    if len(name.encode("utf-8", "surrogateescape")) <= _LONGEST:
        return name
    return "~" + hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()[:32]


def remove_stale_temps(folder: Path, target: str | None = None) -> list[str]:
    """Remove rpdstore's temporary files in ``folder`` (those of ``target`` only, if given).

    Call it holding :func:`folder_lock`.  Only regular files whose whole name
    matches :data:`TEMP_PATTERN` go; a file that cannot be removed is left
    (the write that follows reports a folder it cannot write in).  Returns the
    names removed.
    """
    removed: list[str] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        m = TEMP_PATTERN.fullmatch(entry.name)
        if m is None or (target is not None and m["target"] != _temp_target(target)):
            continue
        with contextlib.suppress(OSError):
            if entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
                removed.append(entry.name)
    return removed


def write_temp(folder: Path, target_name: str, data: bytes, mode: int) -> Path:
    """A new temporary file in ``folder`` for ``target_name`` holding ``data``, fsynced.

    On any failure nothing is left behind; an OSError becomes a one-line
    :class:`OutputError` naming ``folder / target_name``.
    """
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{_temp_target(target_name)}.rpdstore-", suffix=".tmp", dir=folder
        )
    except OSError as e:
        raise OutputError(f"{folder / target_name}: cannot write: {e.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise OutputError(f"{folder / target_name}: cannot write: {e.strerror}") from None
        raise
    return Path(tmp)


def _syncfs() -> Callable[[int], int] | None:
    """Linux's ``syncfs(2)``, if this system has it."""
    import ctypes  # here: most commands never flush a file system

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn: Callable[[int], int] = libc.syncfs
    except (OSError, AttributeError):
        return None
    return fn


def sync_file_systems(folders: Iterable[Path]) -> bool:
    """Make everything written in ``folders`` durable, one ``syncfs(2)`` per file system.

    For a run that writes many thousands of small files: one flush of the file
    system instead of an fsync per file and per folder (whose journal commits
    are most of such a run's time).  ``syncfs`` waits for the data and the
    metadata of the whole file system, so afterwards every file and rename in
    those folders is on disk, as fsyncs of each would leave them.  False where
    there is no ``syncfs`` (not Linux): the caller fsyncs file by file instead.
    An error flushing is a one-line :class:`OutputError`.
    """
    fn = _syncfs()
    if fn is None:
        return False
    devices: dict[int, Path] = {}
    for folder in folders:
        devices.setdefault(os.stat(folder).st_dev, folder)
    for folder in devices.values():
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            if fn(fd) != 0:
                import ctypes

                err = ctypes.get_errno()
                raise OutputError(f"{folder}: cannot flush to disk: {os.strerror(err)}")
        finally:
            os.close(fd)
    return True


def fsync_folder(folder: Path) -> None:
    dir_fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file + fsync + rename + fsync dir).

    A symbolic link is written through (its target is replaced, the link stays);
    an existing file keeps its permission bits, a new one gets the usual
    ``0o666 & ~umask`` (a temporary file would otherwise leave it 0600).
    Temporary files of ``path`` left by a killed earlier write are removed first.
    """
    with atomic_writer(path) as f:
        f.write(data)


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """:func:`atomic_write` for a writer that streams: the block writes the temporary
    file it is given; when it ends, the file is fsynced and renamed into place.

    If the block raises, the temporary file is removed and ``path`` is untouched.
    The folder's lock (:func:`folder_lock`) is held while the block runs.
    """
    shown = Path(path)
    target = Path(os.path.realpath(path))
    folder = target.parent
    if not folder.is_dir():
        problem = "is not a folder" if folder.exists() else "does not exist"
        raise OutputError(f"{shown}: folder {folder} {problem}")
    if target.is_dir():
        raise OutputError(f"{shown}: is a directory; give a file name to write")
    if target.exists() and not target.is_file():
        raise OutputError(f"{shown}: not a regular file; give a file name to write")
    mode = new_file_mode(target)
    with folder_lock(folder):
        remove_stale_temps(folder, target.name)
        try:
            fd, name = tempfile.mkstemp(
                prefix=f".{_temp_target(target.name)}.rpdstore-", suffix=".tmp", dir=folder
            )
        except OSError as e:
            raise OutputError(f"{target}: cannot write: {e.strerror}") from None
        tmp = Path(name)
        try:
            with os.fdopen(fd, "wb") as f:
                os.fchmod(f.fileno(), mode)
                yield f
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException as e:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            if isinstance(e, OSError):
                raise OutputError(f"{target}: cannot write: {e.strerror}") from None
            raise
    fsync_folder(folder)
