"""A store you may read but not write: every read works, every write says why in one line.

Root may write anything, so these tests run the real ``rpdstore`` as the
unprivileged user ``nobody`` (``setpriv``) on a store root made and then closed
to writes; they are skipped when the tests do not run as root.  What nobody
is denied is checked first, so a test cannot pass because nobody could write
after all.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest
from helpers import RPDSTORE

from rpdstore import StoreError, open_store
from rpdstore.db import direct

SAMPLE = Path(str(files("rpdstore.data").joinpath("sample.db")))
SETPRIV = shutil.which("setpriv")
NOBODY = [SETPRIV or "setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"]

needs_root = pytest.mark.skipif(
    os.geteuid() != 0 or SETPRIV is None, reason="runs rpdstore as 'nobody' through setpriv"
)


def as_nobody(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    env["HOME"] = str(cwd)  # nobody's home does not exist
    return subprocess.run(
        [*NOBODY, str(RPDSTORE), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=60,
        check=False,
    )


def nobody_can_write(path: Path) -> bool:
    done = subprocess.run([*NOBODY, "test", "-w", str(path)], check=False)
    return done.returncode == 0


@pytest.fixture
def shared() -> Iterator[Path]:
    """A folder everyone may enter (pytest's tmp_path is root's alone)."""
    folder = Path(tempfile.mkdtemp(prefix="rpdstore-ro-"))
    folder.chmod(0o755)
    yield folder
    for p in folder.rglob("*"):
        p.chmod(0o700 if p.is_dir() else 0o600)
    shutil.rmtree(folder)


def make_store(folder: Path) -> Path:
    db = folder / "fleet.sqlite"
    with open_store(db) as store:
        store.import_file(SAMPLE)
    return db


READS: list[tuple[list[str | Path], str]] = [
    (["selected"], "Picasso"),
    (["param", "shape_2D"], "[ -0.30 -0.30 0.30 0.30; -0.20 0.20 0.20 -0.20 ]"),
    (["param", "HAD_SONAR:num_alias", "--robot", "Sancho"], "3"),
    (["settings", "HAD_SONAR", "1", "--robot", "Sancho"], "COM_port"),
    (["robots"], "Sancho"),
    (["history"], "import"),
    (["report", "run", "fleet-summary"], "(fleet)"),
    (["sql", "SELECT count(*) AS n FROM robot"], "4"),
    (["aliases", "HAD_SONAR", "--robot", "Sancho"], "3"),
    (["diff", "store", SAMPLE], "hold the same robots"),
    (["db", "current"], "head"),
]


def _check_reads(db: Path, cwd: Path) -> None:
    for args, expected in READS:
        done = as_nobody("--db", db, *args, cwd=cwd)
        assert done.returncode == 0, (args, done.stderr)
        assert "Traceback" not in done.stderr
        assert expected in done.stdout, (args, done.stdout)


def _check_write_refused(db: Path, cwd: Path, why: str) -> None:
    before = db.read_bytes()
    done = as_nobody("--db", db, "select", "Sancho", cwd=cwd)
    assert done.returncode == 1, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: store {db} is read-only for you: {why}"), lines[0]
    assert db.read_bytes() == before


@needs_root
def test_a_mode_444_store_reads_and_refuses_writes(shared: Path) -> None:
    db = make_store(shared)
    shared.chmod(0o777)  # the folder is writable: only the file is closed
    db.chmod(0o444)
    assert not nobody_can_write(db)
    _check_reads(db, shared)
    _check_write_refused(db, shared, "the file is not writable for you")
    assert not Path(f"{db}-journal").exists()


@needs_root
def test_a_store_in_a_folder_you_cannot_write_reads_immutable(shared: Path) -> None:
    db = make_store(shared)
    db.chmod(0o644)
    assert not Path(f"{db}-wal").exists()  # closed cleanly: checkpointed
    assert not nobody_can_write(shared)
    _check_reads(db, shared)
    # SQLite could create no -shm here: the read connection was immutable.
    assert sorted(p.name for p in shared.iterdir()) == ["fleet.sqlite"]
    _check_write_refused(db, shared, "the file is not writable for you")


@needs_root
def test_a_writable_file_in_a_closed_folder_refuses_writes_naming_the_folder(
    shared: Path,
) -> None:
    db = make_store(shared)
    db.chmod(0o666)
    assert nobody_can_write(db) and not nobody_can_write(shared)
    _check_write_refused(db, shared, f"its folder {shared} is not writable for you")


@needs_root
def test_a_store_you_cannot_read_is_one_line(shared: Path) -> None:
    db = make_store(shared)
    db.chmod(0o600)
    done = as_nobody("--db", db, "selected", cwd=shared)
    assert done.returncode == 1
    assert done.stderr.splitlines() == [
        f"error: store {db} is not readable for you (permission denied)"
    ]


@needs_root
def test_import_into_a_new_store_in_a_closed_folder_creates_nothing(shared: Path) -> None:
    copy = shared / "in.db"
    shutil.copy(SAMPLE, copy)
    copy.chmod(0o644)
    db = shared / "new.sqlite"
    done = as_nobody("--db", db, "import", copy, cwd=shared)
    assert done.returncode == 1
    lines = done.stderr.splitlines()
    assert len(lines) == 1, lines
    assert "is read-only for you: cannot create files in folder" in lines[0]
    assert not db.exists()


def test_read_only_store_refuses_writes_and_still_reads(tmp_path: Path) -> None:
    db = make_store(tmp_path)
    with open_store(db, read_only=True) as store:
        assert store.robot_name() == "Picasso"
        assert store.history()[0].command == "import"
        with pytest.raises(StoreError, match="opened read-only"):
            store.select("Sancho")
    with open_store(db) as store:
        assert store.robot_name() == "Picasso"


def test_reads_leave_the_file_untouched(tmp_path: Path) -> None:
    """No read writes: not the journal mode, not a -wal, not a byte of the file."""
    db = make_store(tmp_path)
    before = (db.read_bytes(), db.stat().st_mtime_ns)
    with open_store(db) as store:
        store.robot_name()
        store.settings_for_module("HAD_SONAR", "1", "Sancho")
        store.history()
        store.sql("SELECT 1")
    assert (db.read_bytes(), db.stat().st_mtime_ns) == before


def test_write_problem_names_what_stops_a_write(tmp_path: Path) -> None:
    db = make_store(tmp_path)
    assert direct.write_problem(db) is None
    assert direct.write_problem(tmp_path / "missing.sqlite") is None
    if os.geteuid() == 0:
        return  # root may write anything: the cases below need another user
    db.chmod(0o444)
    assert direct.write_problem(db) == "the file is not writable for you"


def test_a_read_connection_cannot_write_and_leaves_no_side_files(tmp_path: Path) -> None:
    """Where you may write, reads open read-write but query_only: SQLite can then remove
    the -wal and -shm files when the last connection closes (a mode=ro one cannot, and
    a reader's leftovers would lock the owner out)."""
    db = make_store(tmp_path)
    assert direct.read_only_uri(db).endswith("?mode=rw")  # writable: not mode=ro
    conn = direct.connect_read_only(db)
    try:
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            conn.execute("DELETE FROM robot")
    finally:
        conn.close()
    with open_store(db) as store:
        store.robot_name()
        store.history()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fleet.sqlite"]


@needs_root
def test_a_long_lived_reader_in_a_closed_folder_sees_the_owners_writes(shared: Path) -> None:
    """An immutable connection never sees the file change: the store opens it anew."""
    db = make_store(shared)
    db.chmod(0o644)
    reader = (
        "import sys, rpdstore\n"
        f"s = rpdstore.open_store({str(db)!r})\n"
        "print(s.get_param('shape_2D'), s.revision(), flush=True)\n"
        "sys.stdin.readline()\n"
        "print(s.get_param('shape_2D'), s.revision(), flush=True)\n"
    )
    proc = subprocess.Popen(
        [*NOBODY, sys.executable, "-c", reader],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=shared,
    )
    assert proc.stdin is not None and proc.stdout is not None
    before = proc.stdout.readline().split()
    with open_store(db) as store:  # the owner (root) writes meanwhile
        store.set_param("shape_2D", "[0 1 1; 0 0 1]", robots=["Picasso"])
        revision = store.revision()
    out, _ = proc.communicate("go\n", timeout=60)
    assert before[-1] != str(revision)
    assert out.split() == ["[0", "1", "1;", "0", "0", "1]", str(revision)]


def test_schema_head_is_alembics_head() -> None:
    """Reads compare the store with SCHEMA_HEAD instead of loading Alembic: it must be the head."""
    from rpdstore.db import migrate

    assert migrate.head_revision() == direct.SCHEMA_HEAD


def test_reading_loads_neither_sqlalchemy_nor_alembic(tmp_path: Path) -> None:
    db = make_store(tmp_path)
    code = (
        "import sys, rpdstore\n"
        f"s = rpdstore.open_store({str(db)!r})\n"
        "s.robot_name(); s.get_param('shape_2D')\n"
        "s.settings_for_module('HAD_SONAR', '1', 'Sancho')\n"
        "print(sorted(m for m in ('sqlalchemy', 'alembic', 'lxml') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


@needs_root
def test_a_stranded_wal_in_a_closed_folder_says_what_to_do(shared: Path, tmp_path: Path) -> None:
    """A copy taken while a writer had writes only in its -wal: SQLite needs a -shm to read
    them, which it cannot create in a folder you cannot write."""
    db = make_store(tmp_path)
    writer = sqlite3.connect(db)
    writer.execute("PRAGMA wal_autocheckpoint = 0")
    writer.execute("UPDATE robot SET name = name")
    writer.commit()
    shutil.copy(db, shared / db.name)
    shutil.copy(f"{db}-wal", shared / f"{db.name}-wal")
    writer.close()
    copy = shared / db.name
    for p in (copy, Path(f"{copy}-wal")):
        p.chmod(0o644)
    done = as_nobody("--db", copy, "selected", cwd=shared)
    assert done.returncode == 1
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: store {copy} has a -wal file"), lines
    assert "ask its owner to open it once" in lines[0]
