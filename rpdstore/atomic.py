"""Replace a file so that readers (and crashes) see either the old or the new bytes.

Measured on this kind of machine (DESIGN.md §6): ``open(path, "w")`` tore under
SIGKILL in 10 of 200 runs; a temporary file in the same folder, fsync, ``os.replace``
and an fsync of the folder tore in none.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path

from rpdstore.errors import OutputError


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current


def atomic_write(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file + fsync + rename + fsync dir).

    A symbolic link is written through (its target is replaced, the link stays);
    an existing file keeps its permission bits, a new one gets the usual
    ``0o666 & ~umask`` (a temporary file would otherwise leave it 0600).
    """
    shown = Path(path)
    target = Path(os.path.realpath(path))
    folder = target.parent
    if target.is_dir():
        raise OutputError(f"{shown}: is a directory; give a file name to write")
    if target.exists() and not target.is_file():
        raise OutputError(f"{shown}: not a regular file; give a file name to write")
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    if not folder.is_dir():
        raise OutputError(f"{shown}: folder {folder} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    except OSError as e:
        raise OutputError(f"{target}: cannot write: {e.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise OutputError(f"{target}: cannot write: {e.strerror}") from None
        raise
    dir_fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
