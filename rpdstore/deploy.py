"""Deployment folders: one legacy file per robot (``export --per-robot``)."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import Engine

from rpdstore.atomic import atomic_write
from rpdstore.db.engine import read_connection
from rpdstore.db.links import links
from rpdstore.db.load import load_fleet
from rpdstore.errors import EditedLinkedFileError, ExportError, InputError
from rpdstore.filenames import deployment_names, inside
from rpdstore.importers.csimpledb.files import encode
from rpdstore.importers.csimpledb.mapping import fleet_to_document
from rpdstore.model import Fleet
from rpdstore.pipeline import _refuse_store_path, format_for, gc_paused

SUFFIX: dict[str, str] = {"xml": ".db", "binary": ".bin", "gzip": ".bin.gz"}


@dataclass(frozen=True, slots=True)
class DeployedFile:
    robot: str
    path: Path
    written: bool  # False: the file already held exactly these bytes


def export_per_robot(
    engine: Engine,
    folder: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    robots: list[str] | None = None,
    force: bool = False,
) -> list[DeployedFile]:
    """One legacy file per robot in ``folder``, each selecting its own robot.

    So the old RPD_Server on each robot reads exactly its own descriptor: its
    RPD_list entry, global parameters, settings and the opaque tables that
    travel with it (tables bound to no robot are not deployed).  File names
    come from robot names through ``rpdstore.filenames`` (safe, distinct, inside
    ``folder``).  A file that would not change is not rewritten; each written
    file is replaced atomically.  Files of robots no longer in the store are
    left alone.  A file linked for sync that was edited since its last sync
    (its bytes are not those the link recorded) would lose those edits: the
    export is refused before any file is written (:class:`EditedLinkedFileError`)
    unless ``force``.
    """
    chosen = format_for("", fmt)
    target = Path(folder)
    try:
        target.mkdir(exist_ok=True)
    except FileExistsError:
        raise ExportError(f"{target}: exists and is not a folder") from None
    except OSError as e:
        raise ExportError(f"{target}: cannot create the folder: {e.strerror}") from None
    with gc_paused():
        with read_connection(engine) as conn:
            fleet = load_fleet(conn, robots or None)
        names = deployment_names([r.name for r in fleet.robots], SUFFIX[chosen])
        bound = fleet.bound()
        planned: list[tuple[str, Path, bytes | None]] = []  # None: unchanged
        for r in fleet.robots:
            path = inside(target, names[r.name])
            _refuse_store_path(engine, path)
            one = Fleet((r,), r.name, bound.get(r.name, ()))
            try:
                data = encode(fleet_to_document(one), chosen)
            except InputError as e:
                raise e.with_path(path) from None
            planned.append((r.name, path, None if _same_bytes(path, data) else data))
        if not force:
            _refuse_edited_links(engine, [p for _, p, new in planned if new is not None])
        out = []
        for name, path, new in planned:
            if new is not None:
                atomic_write(path, new)
            out.append(DeployedFile(name, path, new is not None))
    return out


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
