"""Bulk import: many legacy files and folders, each file in its own transaction."""

from __future__ import annotations

import fnmatch
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy import Engine

from rpdstore.db.engine import flush_to_disk, read_connection
from rpdstore.db.load import last_imports
from rpdstore.errors import InputError, RpdstoreError
from rpdstore.pipeline import ImportSummary, OnConflict, import_file


@dataclass(frozen=True, slots=True)
class Failure:
    path: str
    error: str
    size: int = 0


#: Called after each file with its size and either its summary or its failure.
Progress = Callable[[ImportSummary | Failure], None]


@dataclass
class BulkResult:
    """Every file's outcome, in the order they were imported."""

    results: list[ImportSummary | Failure] = field(default_factory=list)

    @property
    def failed(self) -> list[Failure]:
        return [r for r in self.results if isinstance(r, Failure)]

    def totals(self) -> dict[str, tuple[int, int, int]]:
        """status -> (files, robots, tables); statuses imported, unchanged, skipped, failed."""
        out = {s: (0, 0, 0) for s in ("imported", "unchanged", "skipped", "failed")}
        for r in self.results:
            status = "failed" if isinstance(r, Failure) else r.status
            files, robots, tables = out[status]
            if isinstance(r, ImportSummary):
                robots += r.robots
                tables += r.tables + r.opaque
            out[status] = (files + 1, robots, tables)
        return out


def expand(paths: Sequence[str | os.PathLike[str]], pattern: str = "*") -> Iterator[Path]:
    """The paths in the order given, each folder replaced by its files matching ``pattern``.

    Folders are walked recursively in sorted order; hidden files and folders
    (a leading '.') are passed over.  A path that does not exist is yielded as is
    so that importing it reports the error.
    """
    for p in map(Path, paths):
        if not p.is_dir():
            yield p
            continue
        for root, dirs, files in os.walk(p):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            for name in sorted(files):
                if not name.startswith(".") and fnmatch.fnmatch(name, pattern):
                    yield Path(root) / name


def import_paths(
    engine: Engine,
    paths: Sequence[str | os.PathLike[str]],
    *,
    pattern: str = "*",
    on_conflict: OnConflict = "error",
    force: bool = False,
    actor: str | None = None,
    message: str | None = None,
    progress: Progress | None = None,
) -> BulkResult:
    """Import every file of ``paths``; a file that fails is recorded and the rest go on.

    Each file is its own transaction, so a failing file leaves the store exactly
    as it was before that file.  Robots that appear in two files conflict like a
    robot already in the store (the second file names the first as the source).
    """
    result = BulkResult()
    with read_connection(engine) as conn:
        last = last_imports(conn)  # one query for the run instead of one per file
    try:
        for path in expand(paths, pattern):
            outcome: ImportSummary | Failure
            try:
                # Each file commits atomically; the fsync waits for the end of
                # the run (one flush instead of one per file).
                outcome = import_file(
                    engine,
                    path,
                    on_conflict=on_conflict,
                    force=force,
                    actor=actor,
                    message=message,
                    durable=False,
                    last_imported=last,
                )
                if isinstance(outcome, ImportSummary) and outcome.status == "imported":
                    # Named twice in one run, the file is unchanged the second time.
                    last[str(path.resolve())] = outcome.sha256
            except RpdstoreError as e:
                outcome = Failure(os.fspath(path), str(e), _size(path))
            result.results.append(outcome)
            if progress is not None:
                progress(outcome)
    finally:
        flush_to_disk(engine)
    if not result.results:
        raise InputError(
            ", ".join(os.fspath(p) for p in paths) or "<none>",
            f"no files to import (pattern {pattern!r})",
        )
    return result


def _size(path: Path) -> int:
    try:
        return path.stat().st_size if path.is_file() else 0
    except OSError:
        return 0


def total_bytes(paths: Sequence[str | os.PathLike[str]], pattern: str = "*") -> tuple[int, int]:
    """(files, bytes) that :func:`import_paths` would read, for a progress bar."""
    files = list(expand(paths, pattern))
    return len(files), sum(_size(p) for p in files)
