"""Ctrl-C and SIGTERM never lose committed work, and end with one line.

A FIFO among the files to import blocks the import on a file of our choosing,
so the signal arrives at a known point: after the files before it committed,
while that one is being read.  The test knows the import reached it when it
can open the FIFO's writing end (which needs a reader), and holds it open
without writing, so the import waits in its read.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest
from helpers import RPDSTORE, rpd_file

from rpdstore import open_store
from rpdstore.errors import Interrupted, RpdstoreError


def changesets(db: Path) -> int:
    if not db.exists():
        return 0
    conn = sqlite3.connect(f"{db.as_uri()}?mode=ro", uri=True)
    try:
        return int(conn.execute("SELECT count(*) FROM changeset").fetchone()[0])
    except sqlite3.OperationalError:
        return 0  # the schema is not there yet
    finally:
        conn.close()


def robots(db: Path) -> list[str]:
    with open_store(db) as store:
        return store.robots()


def as_from_a_terminal() -> None:
    """A preexec_fn: Ctrl-C (SIGINT) as a terminal's command gets it.

    A test run started in the background (``pytest &`` from a script) has SIGINT
    ignored, which children inherit through exec; Python then installs no
    KeyboardInterrupt handler, and the SIGINT these tests send would do nothing."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_import(db: Path, paths: list[Path]) -> subprocess.Popen[str]:
    env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    return subprocess.Popen(
        [str(RPDSTORE), "--db", str(db), "import", *map(str, paths)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=as_from_a_terminal,
    )


def reader_waiting(fifo: Path, timeout: float = 60.0) -> int:
    """Once a process opened ``fifo`` to read: our writing end, held open (close it after)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            return os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
        except OSError:  # ENXIO: nobody reads it yet
            time.sleep(0.02)
    raise AssertionError(f"nothing opened {fifo}")


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_a_bulk_import_keeps_the_files_committed(
    tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    a = rpd_file(tmp_path / "a.db", ["A"])
    b = rpd_file(tmp_path / "b.db", ["B"])
    fifo = tmp_path / "c.db"
    os.mkfifo(fifo)
    d = rpd_file(tmp_path / "d.db", ["D"])
    db = tmp_path / "new.sqlite"  # a new store: the cleanup must not remove it
    proc = start_import(db, [a, b, fifo, d])
    writer = reader_waiting(fifo)
    try:
        assert changesets(db) == 2
        time.sleep(0.2)  # into its read, which waits for our bytes
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        os.close(writer)
    assert proc.returncode == code, err
    assert "Traceback" not in out + err
    assert err.splitlines() == ["interrupted: 2 of 4 files imported; the rest unchanged"]
    assert robots(db) == ["A", "B"]


def test_a_signal_before_anything_is_committed_leaves_no_store(tmp_path: Path) -> None:
    fifo = tmp_path / "only.db"
    os.mkfifo(fifo)
    db = tmp_path / "new.sqlite"
    proc = start_import(db, [fifo])
    writer = reader_waiting(fifo)
    try:
        assert db.exists()  # created before the file is read
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        os.close(writer)
    assert proc.returncode == 130, err
    assert err.splitlines() == ["interrupted: 0 of 1 file imported; the rest unchanged"]
    assert not db.exists()
    assert list(tmp_path.iterdir()) == [fifo]  # no -wal or -shm left either


@pytest.mark.parametrize("command", ["import_paths", "sync"])
def test_an_interrupted_run_in_the_library_keeps_what_it_committed(
    tmp_path: Path, command: str
) -> None:
    """Ctrl-C after the second of three files: the two are in the store, and it says so."""
    files = [rpd_file(tmp_path / f"{n}.db", [n]) for n in ("A", "B", "C")]
    db = tmp_path / "new.sqlite"
    seen: list[object] = []

    def progress(outcome: object) -> None:
        seen.append(outcome)
        if len(seen) == 2:
            raise KeyboardInterrupt

    done = "imported" if command == "import_paths" else "synced"
    with open_store(db) as store, pytest.raises(Interrupted, match=f"2 of 3 files {done}"):
        getattr(store, command)(files, progress=progress)
    assert robots(db) == ["A", "B"]


def test_a_failing_import_into_a_new_store_still_removes_it(tmp_path: Path) -> None:
    bad = tmp_path / "bad.db"
    bad.write_text("<RPD_list>not closed", "utf-8")
    db = tmp_path / "new.sqlite"
    with open_store(db) as store, pytest.raises(RpdstoreError, match=r"bad\.db"):
        store.import_file(bad)
    assert not db.exists()


LONG_QUERY = (
    "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT count(*) FROM c"
)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_a_long_query_inside_sqlite(
    tmp_path: Path, sig: signal.Signals, code: int
) -> None:
    """Python runs signal handlers between bytecodes; a long SQLite call has none, so the
    connections' progress handler lets them in."""
    db = tmp_path / "s.sqlite"
    with open_store(db) as store:
        store.add_robot("A")
    env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    proc = subprocess.Popen(
        [str(RPDSTORE), "--db", str(db), "sql", LONG_QUERY],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=as_from_a_terminal,
    )
    try:
        time.sleep(1.5)  # well into the query, which never ends by itself
        assert proc.poll() is None
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == code, err
    assert "Traceback" not in out + err
    assert err.splitlines() == ["interrupted: stopped before the end; nothing half-done was kept"]
