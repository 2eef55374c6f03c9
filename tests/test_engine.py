"""Engine behaviour: URLs, real transactions, locking.

Tests taking ``store_url`` run on every backend of ``tests/conftest.py``; the rest
are about SQLite itself (file paths, pragmas, WAL, SQLite's own locks and
foreign-key switch) and run on SQLite files only.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import create_engine, inspect, text
from sqlalchemy.exc import IntegrityError

from rpdstore.db.engine import (
    display_name,
    make_engine,
    migration_transaction,
    read_connection,
    resolve_url,
    sqlite_path,
    store_exists,
    write_transaction,
)
from rpdstore.errors import StoreError


def sqlite_url(path: Path) -> str:
    return f"sqlite:///{path}"


# -- URLs ---------------------------------------------------------------------------------------


def test_resolve_url_makes_paths_absolute(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert resolve_url("fleet.sqlite") == f"sqlite:///{tmp_path / 'fleet.sqlite'}"
    assert resolve_url(tmp_path / "sub" / "x.db") == f"sqlite:///{tmp_path / 'sub' / 'x.db'}"
    assert resolve_url(str(tmp_path / "a.db")) == f"sqlite:///{tmp_path / 'a.db'}"


def test_resolve_url_passes_urls_through() -> None:
    for url in ("postgresql+psycopg://u@host:5432/db", "sqlite:///relative.db", "sqlite://"):
        assert resolve_url(url) == url


def test_resolve_url_default_and_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    assert resolve_url(None) == f"sqlite:///{tmp_path / 'rpdstore.sqlite'}"
    monkeypatch.setenv("RPDSTORE_DB", "elsewhere.db")
    assert resolve_url(None) == f"sqlite:///{tmp_path / 'elsewhere.db'}"
    monkeypatch.setenv("RPDSTORE_DB", "postgresql+psycopg://postgres@127.0.0.1/test")
    assert resolve_url(None) == "postgresql+psycopg://postgres@127.0.0.1/test"
    # An explicit value wins over the environment.
    assert resolve_url("x.db") == f"sqlite:///{tmp_path / 'x.db'}"


def test_sqlite_path_and_store_exists(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    assert sqlite_path(sqlite_url(path)) == path
    assert sqlite_path("sqlite://") is None
    assert sqlite_path("sqlite:///:memory:") is None
    assert sqlite_path("postgresql+psycopg://postgres@127.0.0.1/test") is None
    assert not store_exists(sqlite_url(path))
    path.touch()
    assert store_exists(sqlite_url(path))
    assert store_exists("postgresql+psycopg://postgres@127.0.0.1/test")


# -- transactions -------------------------------------------------------------------------------


def test_ddl_rolls_back(store_url: str) -> None:
    engine = make_engine(resolve_url(store_url), create=True)
    with pytest.raises(RuntimeError, match="boom"), write_transaction(engine) as conn:
        conn.exec_driver_sql("CREATE TABLE t (x INTEGER)")
        conn.exec_driver_sql("INSERT INTO t VALUES (1)")
        raise RuntimeError("boom")
    with read_connection(engine) as conn:
        assert inspect(conn).get_table_names() == []
    engine.dispose()


def test_write_transaction_commits(store_url: str) -> None:
    engine = make_engine(resolve_url(store_url), create=True)
    with write_transaction(engine) as conn:
        conn.exec_driver_sql("CREATE TABLE t (x INTEGER)")
        conn.exec_driver_sql("INSERT INTO t VALUES (1)")
    engine.dispose()
    plain = create_engine(resolve_url(store_url))  # not ours: no hooks
    with plain.connect() as raw:
        assert raw.exec_driver_sql("SELECT x FROM t").all() == [(1,)]
    plain.dispose()


def test_connection_pragmas(tmp_path: Path) -> None:
    engine = make_engine(sqlite_url(tmp_path / "s.db"), create=True)
    with write_transaction(engine) as conn:
        conn.exec_driver_sql("CREATE TABLE p (id INTEGER PRIMARY KEY)")
        conn.exec_driver_sql("CREATE TABLE c (p_id INTEGER REFERENCES p (id))")
    with read_connection(engine) as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
    with pytest.raises(IntegrityError), write_transaction(engine) as conn:
        conn.exec_driver_sql("INSERT INTO c VALUES (42)")
    engine.dispose()


def test_missing_file_is_not_created(tmp_path: Path) -> None:
    path = tmp_path / "missing.db"
    engine = make_engine(sqlite_url(path))
    with pytest.raises(StoreError, match=r"no store at .*missing\.db"), read_connection(engine):
        pass
    engine.dispose()
    assert not path.exists()


COUNTER_SCRIPT = """
import sys, time
from pathlib import Path
from sqlalchemy import text
from rpdstore.db.engine import make_engine, write_transaction

url, go = sys.argv[1], Path(sys.argv[2])
engine = make_engine(url, wait=60)
while not go.exists():
    time.sleep(0.005)
for _ in range(200):
    with write_transaction(engine) as conn:
        n = conn.execute(text("SELECT n FROM counter WHERE id = 1")).scalar_one()
        conn.execute(text("UPDATE counter SET n = :n WHERE id = 1"), {"n": n + 1})
"""


def test_two_processes_lose_no_update(tmp_path: Path, store_url: str) -> None:
    url = resolve_url(store_url)
    engine = make_engine(url, create=True)
    with write_transaction(engine) as conn:
        conn.exec_driver_sql("CREATE TABLE counter (id INTEGER PRIMARY KEY, n INTEGER NOT NULL)")
        conn.exec_driver_sql("INSERT INTO counter VALUES (1, 0)")
    go = tmp_path / "go"
    workers = [
        subprocess.Popen([sys.executable, "-c", COUNTER_SCRIPT, url, str(go)]) for _ in range(2)
    ]
    go.touch()  # start both at once, so their transactions interleave
    assert [worker.wait(timeout=120) for worker in workers] == [0, 0]
    with read_connection(engine) as conn:
        assert conn.execute(text("SELECT n FROM counter")).scalar_one() == 400
    engine.dispose()


def test_busy_store_says_so(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    engine = make_engine(sqlite_url(path), create=True, wait=0.05)
    with write_transaction(engine) as conn:
        conn.exec_driver_sql("CREATE TABLE t (x INTEGER)")
    holder = sqlite3.connect(path, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # another process writing
    try:
        started = time.monotonic()
        with pytest.raises(StoreError) as caught, write_transaction(engine) as conn:
            conn.exec_driver_sql("INSERT INTO t VALUES (1)")
        assert time.monotonic() - started < 2
        assert str(caught.value) == (
            f"store {path} is busy: another process is writing it; retry or pass --wait SECONDS"
        )
        # Readers are not blocked by the writer (WAL).
        with read_connection(engine) as conn:
            assert conn.exec_driver_sql("SELECT count(*) FROM t").scalar() == 0
    finally:
        holder.execute("ROLLBACK")
        holder.close()
        engine.dispose()


def test_a_writer_waits_for_another_writer_then_says_busy(store_url: str) -> None:
    # On SQLite the write lock is BEGIN IMMEDIATE's; on PostgreSQL the store's
    # advisory lock: either way one writer at a time, and a clear message.
    url = resolve_url(store_url)
    holder_engine = make_engine(url, create=True)
    with write_transaction(holder_engine) as conn:
        conn.exec_driver_sql("CREATE TABLE t (x INTEGER)")
    engine = make_engine(url, wait=0.05)
    try:
        with write_transaction(holder_engine) as holder:
            holder.exec_driver_sql("INSERT INTO t VALUES (1)")  # another writer, still open
            started = time.monotonic()
            with pytest.raises(StoreError) as caught, write_transaction(engine) as conn:
                conn.exec_driver_sql("INSERT INTO t VALUES (2)")
            assert time.monotonic() - started < 2
            assert str(caught.value) == (
                f"store {display_name(url)} is busy: another process is writing it; "
                "retry or pass --wait SECONDS"
            )
            # Readers are not blocked by the writer, and see only committed rows.
            with read_connection(engine) as conn:
                assert conn.exec_driver_sql("SELECT count(*) FROM t").scalar() == 0
        with read_connection(engine) as conn:
            assert conn.exec_driver_sql("SELECT x FROM t").scalars().all() == [1]
    finally:
        engine.dispose()
        holder_engine.dispose()


# -- migration transactions ---------------------------------------------------------------------


def make_parent_child(engine_url: str) -> None:
    engine = make_engine(engine_url, create=True)
    with write_transaction(engine) as conn:
        conn.exec_driver_sql("CREATE TABLE p (id INTEGER PRIMARY KEY)")
        conn.exec_driver_sql("CREATE TABLE c (p_id INTEGER REFERENCES p (id) ON DELETE CASCADE)")
        conn.exec_driver_sql("INSERT INTO p VALUES (1)")
        conn.exec_driver_sql("INSERT INTO c VALUES (1)")
    engine.dispose()


def test_migration_transaction_suspends_foreign_keys(tmp_path: Path) -> None:
    url = sqlite_url(tmp_path / "s.db")
    make_parent_child(url)
    engine = make_engine(url)
    # A batch-mode rebuild of the parent: with foreign keys on, DROP would cascade.
    with migration_transaction(engine) as conn:
        conn.exec_driver_sql("CREATE TABLE p_new (id INTEGER PRIMARY KEY, extra TEXT)")
        conn.exec_driver_sql("INSERT INTO p_new (id) SELECT id FROM p")
        conn.exec_driver_sql("DROP TABLE p")
        conn.exec_driver_sql("ALTER TABLE p_new RENAME TO p")
    with read_connection(engine) as conn:
        assert conn.exec_driver_sql("SELECT count(*) FROM c").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1  # back on
    engine.dispose()


def test_migration_transaction_checks_foreign_keys(tmp_path: Path) -> None:
    url = sqlite_url(tmp_path / "s.db")
    make_parent_child(url)
    engine = make_engine(url)
    with (
        pytest.raises(StoreError, match=r"1 row\(s\) breaking foreign keys.*'c'"),
        migration_transaction(engine) as conn,
    ):
        conn.exec_driver_sql("INSERT INTO c VALUES (99)")
    with read_connection(engine) as conn:
        assert conn.exec_driver_sql("SELECT p_id FROM c").scalars().all() == [1]
    engine.dispose()


def test_odd_characters_in_path(tmp_path: Path) -> None:
    # Both the SQLAlchemy URL and the SQLite URI of no-create mode must escape ?, # and %.
    path = tmp_path / "fleet 50% #1?.db"
    assert sqlite_path(resolve_url(path)) == path
    writer = make_engine(resolve_url(path), create=True)
    with write_transaction(writer) as conn:
        conn.exec_driver_sql("CREATE TABLE t (x INTEGER)")
    writer.dispose()
    reader = make_engine(resolve_url(path))
    with read_connection(reader) as conn:
        assert inspect(conn).get_table_names() == ["t"]
    reader.dispose()
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
