"""Migrations: head, drift, atomic failure, revision checks.

Tests taking ``store_url`` run on every backend of ``tests/conftest.py``; those
about SQLite files (file bytes, WAL, paths, batch rebuilds by copy with the
foreign-key pragma) run on SQLite only.
"""

from __future__ import annotations

import shutil
import sqlite3
import textwrap
from datetime import UTC, datetime, timedelta, timezone
from importlib.resources import files
from pathlib import Path

import pytest
from alembic import command
from sqlalchemy import Engine, create_engine, insert, inspect, select, text

from rpdstore.db import migrate
from rpdstore.db.engine import make_engine, read_connection, resolve_url, write_transaction
from rpdstore.db.schema import GlobalParam, Robot, SourceFile, metadata
from rpdstore.errors import StoreError, StoreVersionError

TABLES = {
    "source_file",
    "robot",
    "selection",
    "global_param",
    "module_settings",
    "opaque_table",
    "changeset",
    "change",
    "sync_link",
    "settings_entry",
    "logical_device",
    "device_param",
    "profile",
    "robot_profile",
    "layer_param",
    "layer_table",
    "layer_key",
}


def sqlite_url(path: Path) -> str:
    return f"sqlite:///{path}"


def table_names(engine: Engine) -> set[str]:
    with read_connection(engine) as conn:
        return set(inspect(conn).get_table_names())


def schema_sql(path: Path | str) -> list[tuple[str, str]]:
    """Every schema object as (name, definition): SQLite's sqlite_master, or on
    PostgreSQL the current schema's tables (their columns) and indexes."""
    url = resolve_url(path)
    if url.startswith("sqlite"):
        with sqlite3.connect(path) as raw:
            rows = raw.execute("SELECT name, sql FROM sqlite_master ORDER BY name").fetchall()
        raw.close()
        return rows
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            tables = conn.execute(
                text(
                    "SELECT table_name, string_agg(column_name || ' ' || data_type, ', ' "
                    "ORDER BY ordinal_position) FROM information_schema.columns "
                    "WHERE table_schema = current_schema() GROUP BY table_name"
                )
            ).all()
            indexes = conn.execute(
                text(
                    "SELECT indexname, indexdef FROM pg_indexes WHERE schemaname = current_schema()"
                )
            ).all()
    finally:
        engine.dispose()
    return sorted((str(n), str(d)) for n, d in [*tables, *indexes])


def migrations_copy(tmp_path: Path, extra_revision: str) -> Path:
    """The packaged migrations copied under tmp_path, plus a revision 9999 on top of head."""
    target = tmp_path / "migrations"
    shutil.copytree(
        Path(str(files("rpdstore.migrations"))),
        target,
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    header = """
        import sqlalchemy as sa
        from alembic import op

        revision = "9999"
        down_revision = "%s"
        branch_labels = None
        depends_on = None
    """
    code = textwrap.dedent(header % migrate.head_revision()) + textwrap.dedent(extra_revision)
    (target / "versions" / "9999_test.py").write_text(code)
    return target


def populated_store(path: Path | str) -> None:
    """A store at head holding one robot with one parameter, fully checkpointed."""
    engine = migrate.open_for_write(path)
    with write_transaction(engine) as conn:
        conn.execute(insert(Robot).values(id=1, name="Sancho", position=0))
        conn.execute(insert(GlobalParam).values(robot_id=1, position=0, name="a", value="1"))
    engine.dispose()  # the last connection closing folds the WAL into the file


def test_upgrade_empty_file_reaches_head(store_url: str) -> None:
    engine = make_engine(resolve_url(store_url), create=True)
    assert migrate.current_revision(engine) is None
    assert not migrate.is_current(engine)
    migrate.upgrade(engine)
    assert migrate.current_revision(engine) == migrate.head_revision() == "0004"
    assert migrate.is_current(engine)
    assert table_names(engine) == TABLES | {"alembic_version"}
    assert set(metadata.tables) == TABLES
    engine.dispose()


def test_no_drift_on_fresh_store(store_url: str) -> None:
    engine = migrate.open_for_write(store_url)
    assert migrate.check_drift(engine) == []
    with read_connection(engine) as conn:
        command.check(migrate.alembic_config(conn))  # raises on drift
    engine.dispose()


def test_downgrade_and_upgrade_again(store_url: str) -> None:
    engine = migrate.open_for_write(store_url)
    migrate.downgrade(engine, "base")
    assert migrate.current_revision(engine) is None
    assert table_names(engine) == {"alembic_version"}
    migrate.upgrade(engine)
    assert migrate.is_current(engine)
    engine.dispose()


def test_failing_migration_leaves_file_untouched(
    tmp_path: Path, store_url: str, backend: str
) -> None:
    path = store_url
    populated_store(path)
    location = migrations_copy(
        tmp_path,
        """
        def upgrade() -> None:
            op.create_table("scratch", sa.Column("id", sa.Integer, primary_key=True))
            op.execute("INSERT INTO scratch (id) VALUES (1)")
            with op.batch_alter_table("robot") as batch:  # a full table rebuild on SQLite
                batch.add_column(sa.Column("extra", sa.Text))
            raise RuntimeError("migration 9999 failed")
        """,
    )
    sqlite = backend == "sqlite"
    before, schema_before = Path(path).read_bytes() if sqlite else b"", schema_sql(path)
    engine = make_engine(resolve_url(path))
    with pytest.raises(RuntimeError, match="migration 9999 failed"):
        migrate.upgrade(engine, script_location=location)
    assert migrate.current_revision(engine) == migrate.head_revision()
    assert "scratch" not in table_names(engine)
    engine.dispose()
    assert schema_sql(path) == schema_before
    if sqlite:  # the file itself, byte for byte, and no WAL left behind
        assert Path(path).read_bytes() == before
        assert not Path(f"{path}-wal").exists()


def test_batch_migration_keeps_child_rows(tmp_path: Path) -> None:
    # SQLite only: batch mode rebuilds a table by copy only on SQLite (plain
    # ALTERs on PostgreSQL), and the foreign-key pragma is SQLite's.
    path = tmp_path / "s.db"
    populated_store(path)
    location = migrations_copy(
        tmp_path,
        """
        def upgrade() -> None:
            # Rebuilding robot drops it; with foreign keys on that would
            # cascade-delete every global_param row.
            with op.batch_alter_table("robot", recreate="always") as batch:
                batch.add_column(sa.Column("extra", sa.Text))
        """,
    )
    engine = make_engine(sqlite_url(path))
    migrate.upgrade(engine, script_location=location)
    assert migrate.current_revision(engine) == "9999"
    with read_connection(engine) as conn:
        assert conn.execute(select(GlobalParam.value)).scalars().all() == ["1"]
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    engine.dispose()


def test_migrations_found_from_any_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # SQLite only: a relative store path is a file in the working directory.
    monkeypatch.chdir(tmp_path)
    engine = migrate.open_for_write("here.sqlite")
    assert (tmp_path / "here.sqlite").is_file()
    assert migrate.current_revision(engine) == migrate.head_revision()
    assert migrate.check_drift(engine) == []
    engine.dispose()


def test_open_for_write_creates_and_reopens(store_url: str) -> None:
    path = store_url
    migrate.open_for_write(path).dispose()
    engine = migrate.open_for_write(path)  # already at head: nothing to do
    assert migrate.is_current(engine)
    engine.dispose()
    engine = migrate.open_for_read(path)
    migrate.ensure_current(engine, str(path))
    engine.dispose()


def test_open_for_write_needs_the_folder(tmp_path: Path) -> None:
    # SQLite only (as the next test): a SQLite store is a file in a folder.
    path = tmp_path / "no" / "such" / "s.db"
    with pytest.raises(StoreError, match=r"folder .* does not exist"):
        migrate.open_for_write(path)
    assert not path.parent.exists()


def test_open_for_read_missing_store(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    with pytest.raises(StoreError) as caught:
        migrate.open_for_read(path)
    assert str(caught.value) == (
        f"no store at {path}: import a file first or run 'rpdstore db upgrade'"
    )
    assert list(tmp_path.iterdir()) == []


def old_store(path: str) -> None:
    """A store claiming an older revision than this code's head."""
    engine = create_engine(resolve_url(path))
    with engine.begin() as raw:
        raw.execute(text("CREATE TABLE alembic_version (version_num VARCHAR(32) PRIMARY KEY)"))
        raw.execute(text("INSERT INTO alembic_version VALUES ('0000')"))
    engine.dispose()


def test_open_for_write_refuses_old_store(store_url: str) -> None:
    path = store_url
    old_store(path)
    schema_before = schema_sql(path)
    with pytest.raises(StoreVersionError) as caught:
        migrate.open_for_write(path)
    assert caught.value.current == "0000"
    assert caught.value.head == migrate.head_revision()
    assert "run 'rpdstore db upgrade'" in str(caught.value)
    assert str(path) in str(caught.value)
    assert schema_sql(path) == schema_before


def test_open_for_read_refuses_old_store(store_url: str) -> None:
    path = store_url
    old_store(path)
    with pytest.raises(StoreVersionError, match="is at 0000, code expects 0004"):
        migrate.open_for_read(path)


def test_open_for_write_refuses_foreign_database(store_url: str) -> None:
    path = store_url
    engine = create_engine(resolve_url(path))
    with engine.begin() as raw:
        raw.execute(text("CREATE TABLE mine (x INTEGER)"))
    engine.dispose()
    with pytest.raises(StoreError, match="not an rpdstore store"):
        migrate.open_for_write(path)
    assert [name for name, _ in schema_sql(path)] == ["mine"]


def test_imported_at_comes_back_aware_utc(store_url: str) -> None:
    engine = migrate.open_for_write(store_url)
    local = datetime(2024, 5, 1, 12, 30, tzinfo=timezone(timedelta(hours=2)))
    with write_transaction(engine) as conn:
        conn.execute(
            insert(SourceFile).values(
                path="f.xml", sha256="0" * 64, format="xml", imported_at=local
            )
        )
    with read_connection(engine) as conn:
        stored = conn.execute(select(SourceFile.imported_at)).scalar_one()
    assert stored == local
    assert stored.tzinfo is UTC
    engine.dispose()


def test_upgrade_from_0001_keeps_robots_without_history(store_url: str) -> None:
    # A store made before history existed: its robots stay, with no changesets.
    engine = make_engine(resolve_url(store_url), create=True)
    migrate.upgrade(engine, "0001")
    with write_transaction(engine) as conn:
        conn.execute(insert(Robot).values(id=1, name="Sancho", position=0))
    migrate.upgrade(engine)
    assert migrate.current_revision(engine) == migrate.head_revision()
    with read_connection(engine) as conn:
        assert conn.execute(select(Robot.name)).scalars().all() == ["Sancho"]
        assert conn.exec_driver_sql("SELECT count(*) FROM changeset").scalar() == 0
    engine.dispose()
