"""Bulk import: many legacy files and folders, each file in its own transaction."""

from __future__ import annotations

import contextlib
import dataclasses
import fnmatch
import hashlib
import itertools
import os
import pickle
import subprocess
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy import Engine

from rpdstore.db.engine import flush_to_disk, read_connection
from rpdstore.db.load import last_imports
from rpdstore.errors import InputError, Interrupted, RpdstoreError, StoreError
from rpdstore.importers.csimpledb import limits
from rpdstore.pipeline import ImportSummary, OnConflict, ReadFile, read_for_import, write_import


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
    # A folder that cannot be listed is yielded too, where it would have been
    # walked: reading it reports why (os.walk alone passes over it in silence).
    unlisted: list[Path] = []

    def not_listed(error: OSError) -> None:
        unlisted.append(Path(error.filename))

    for p in map(Path, paths):
        if not p.is_dir():
            yield p
            continue
        for root, dirs, files in os.walk(p, onerror=not_listed):
            yield from unlisted
            unlisted.clear()
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            for name in sorted(files):
                if not name.startswith(".") and fnmatch.fnmatch(name, pattern):
                    yield Path(root) / name
        yield from unlisted
        unlisted.clear()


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
    files = list(expand(paths, pattern))
    try:
        for path, read in _read_all(files, last, force):
            outcome: ImportSummary | Failure
            if isinstance(read, Failure):
                outcome = read
            else:
                if (
                    not force
                    and read.fleet is not None
                    and last.get(read.resolved) == read.source.sha256
                ):
                    read = dataclasses.replace(read, fleet=None)  # named twice in one run
                try:
                    # Each file commits atomically; the fsync waits for the end of
                    # the run (one flush instead of one per file).
                    outcome = write_import(
                        engine,
                        read,
                        on_conflict=on_conflict,
                        actor=actor,
                        message=message,
                        durable=False,
                    )
                    if outcome.status == "imported":
                        last[read.resolved] = outcome.sha256
                except RpdstoreError as e:
                    outcome = Failure(os.fspath(path), str(e), _size(path))
            result.results.append(outcome)
            if progress is not None:
                progress(outcome)
    except KeyboardInterrupt as e:
        # Ctrl-C (or SIGTERM, which the CLI turns into the same): the file being
        # written rolled back with its transaction; the files before it stay.
        done = sum(isinstance(r, ImportSummary) and r.status == "imported" for r in result.results)
        raise Interrupted(
            f"{done} of {len(files)} file{'s' if len(files) != 1 else ''} imported; "
            "the rest unchanged"
        ) from e
    finally:
        flush_to_disk(engine)
    if not result.results:
        raise InputError(
            ", ".join(os.fspath(p) for p in paths) or "<none>",
            f"no files to import (pattern {pattern!r})",
        )
    return result


#: From this many files on, a second process reads and parses the next files
#: while this one writes: it costs a process start (~0.3 s), which only a run of
#: many files wins back.
PARALLEL_FROM = 16
#: Files read ahead of the writer at most (bounds the memory held in flight).
READ_AHEAD = 4


def read_one(path: Path, force: bool, previous: str | None) -> ReadFile | Failure:
    """Read one file for import (in the reader process): errors come back as values."""
    resolved = str(path.resolve())
    known = {resolved: previous} if previous is not None else {}
    try:
        return read_for_import(None, path, force=force, last_imported=known)
    except RpdstoreError as e:
        return Failure(os.fspath(path), str(e), _size(path))


def _read_all(
    files: list[Path], last: dict[str, str], force: bool
) -> Iterator[tuple[Path, ReadFile | Failure]]:
    """Each file read for import, in order.

    Reading and parsing is most of an import's work and needs no store, so for a
    run of many files a second process does it, a few files ahead, while this
    process writes: both cores work.  (Threads do not: parsing and SQLAlchemy
    both hold the GIL, and measured slower than one thread.)  The reader is a
    fresh interpreter (``rpdstore._reader``), never a fork of this one with its
    open connections and threads.
    """

    def previous(p: Path) -> str | None:
        return last.get(str(p.resolve()))

    # Only files that must be parsed go to the reader: an unchanged re-run (its
    # files' checksums as last imported) never pays for starting it.
    parse = [p for p in files if force or previous(p) is None or _sha256(p) != previous(p)]
    if len(parse) < PARALLEL_FROM:
        for p in files:
            yield p, read_one(p, force, previous(p))
        return
    try:
        reader = subprocess.Popen(
            [sys.executable, "-m", "rpdstore._reader"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            # The limits in force here (the CLI's --max-* options) hold there too.
            env={**os.environ, limits.ENV: limits.to_env(limits.current())},
        )
    except OSError:  # no second process to be had: read here
        for p in files:
            yield p, read_one(p, force, previous(p))
        return
    assert reader.stdin is not None and reader.stdout is not None
    requests, answers = reader.stdin, reader.stdout
    todo = iter(parse)
    in_flight = 0

    def ask(n: int) -> None:
        nonlocal in_flight
        try:
            for p in itertools.islice(todo, n):
                pickle.dump((p, force, previous(p)), requests)
                in_flight += 1
            requests.flush()
        except BrokenPipeError:
            pass  # it died: reading its next answer reports that

    try:
        ask(READ_AHEAD)  # requests are small: a few never fill the pipe
        wanted = set(parse)
        for p in files:
            if p not in wanted:
                yield p, read_one(p, force, previous(p))
                continue
            try:
                answer = pickle.load(answers)
            except (EOFError, pickle.UnpicklingError, OSError):
                in_flight = 0
                code = reader.poll()
                raise StoreError(
                    f"the bulk import's reader process ended (exit code {code}) before {p}; "
                    "the files before it are imported: run the import again"
                ) from None
            in_flight -= 1
            if isinstance(answer, tuple) and answer[:1] == ("bug",):
                raise RuntimeError(f"the bulk import's reader process failed:\n{answer[1]}")
            ask(1)
            yield p, answer
    finally:
        with contextlib.suppress(OSError):
            requests.close()
        for _ in range(in_flight):  # let it finish what it was asked, then exit on EOF
            try:
                pickle.load(answers)
            except (EOFError, pickle.UnpicklingError, OSError):
                break
        answers.close()
        reader.wait()


def _sha256(path: Path) -> str | None:
    try:
        with path.open("rb") as f:
            return hashlib.file_digest(f, "sha256").hexdigest()
    except OSError:
        return None  # the read reports it


def _size(path: Path) -> int:
    try:
        return path.stat().st_size if path.is_file() else 0
    except OSError:
        return 0


def total_bytes(paths: Sequence[str | os.PathLike[str]], pattern: str = "*") -> tuple[int, int]:
    """(files, bytes) that :func:`import_paths` would read, for a progress bar."""
    files = list(expand(paths, pattern))
    return len(files), sum(_size(p) for p in files)
