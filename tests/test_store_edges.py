"""Edge cases found in review: each once a traceback, a silent loss or a wrong answer."""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path

import pytest
from helpers import one_error
from typer.testing import CliRunner, Result

import rpdstore
from rpdstore.cli import app
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.files import read_legacy
from rpdstore.importers.csimpledb.writer import write_xml

#: conftest's ``new_store`` fixture: a fresh store location from a short name.
NewStore = Callable[[str], str]

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"


def run(*args: object) -> Result:
    return CliRunner().invoke(app, [str(a) for a in args])


def fleet_file(path: Path, robots: dict[str, str], aliases: tuple[str, ...] = ("0",)) -> Path:
    """An XML file: robot name -> its one parameter's value; module M with ``aliases``."""
    tables = [LegacyTable("RPD_list", ("robot_name",), tuple((r,) for r in robots))]
    for r, v in robots.items():
        tables.append(LegacyTable(f"{r}:global_params", ("param", "value"), (("k", v),)))
        for a in aliases:
            tables.append(LegacyTable(f"{r}:M:{a}", ("config",), ((f"alias {a}",),)))
    path.write_bytes(write_xml(LegacyDocument.from_tables(tables)))
    return path


def test_an_empty_robot_name_is_a_robot_like_any_other(tmp_path: Path, store_url: str) -> None:
    db = store_url
    assert (
        run("--db", db, "import", fleet_file(tmp_path / "f.db", {"": "empty", "A": "a"})).exit_code
        == 0
    )
    r = run("--db", db, "param", "k", "--robot", "", "--json")
    assert r.exit_code == 0, r.output
    assert '"robot": ""' in r.stdout and '"value": "empty"' in r.stdout
    with rpdstore.open_store(db) as store:
        assert store.get_param("k", robot="") == "empty"
        assert store.settings_for_module("M", robot="") == "alias 0"


def test_unknown_empty_robot_is_a_one_error(store_url: str) -> None:
    db = store_url
    assert run("--db", db, "import", SEED).exit_code == 0
    for cmd in (["param", "shape_2D"], ["settings", "HAD_GPS"], ["aliases", "HAD_GPS"]):
        assert "unknown robot ''" in one_error(run("--db", db, *cmd, "--robot", ""))


def test_non_ascii_digit_aliases_sort_without_crashing(tmp_path: Path, store_url: str) -> None:
    db = store_url
    f = fleet_file(tmp_path / "f.db", {"A": "a"}, aliases=("10", "2", "²", "x"))
    assert run("--db", db, "import", f).exit_code == 0
    with rpdstore.open_store(db) as store:
        # Numeric aliases in numeric order, then the others as text.
        assert store.aliases("M", robot="A") == ["2", "10", "x", "²"]
    assert run("--db", db, "aliases", "M", "--robot", "A").stdout == "4\n"


def test_export_never_overwrites_the_store(tmp_path: Path) -> None:
    # SQLite only: a PostgreSQL store is no file an export could overwrite.
    db = tmp_path / "s.sqlite"
    assert run("--db", db, "import", SEED).exit_code == 0
    before = db.read_bytes()
    assert "the store itself" in one_error(run("--db", db, "export", db))
    assert db.read_bytes() == before
    assert run("--db", db, "robots").exit_code == 0


def test_a_failed_import_creates_no_store(tmp_path: Path) -> None:
    # SQLite only: "no store" is a file that does not exist.
    db = tmp_path / "new.sqlite"
    one_error(run("--db", db, "import", tmp_path / "missing.db"))
    one_error(run("--db", db, "import", LEGACY / "quirks" / "raw_ampersand.db"))
    assert not any(p.name.startswith("new.sqlite") for p in tmp_path.iterdir())
    with rpdstore.open_store(db) as store, pytest.raises(rpdstore.InputError):
        store.import_file(LEGACY / "quirks" / "unclosed_record.db")
    assert not db.exists()
    # A store that already existed stays, of course.
    assert run("--db", db, "import", SEED).exit_code == 0
    one_error(run("--db", db, "import", tmp_path / "missing.db"))
    assert db.exists()


def test_exports_keep_file_modes_and_follow_symlinks(tmp_path: Path, store_url: str) -> None:
    db = store_url
    assert run("--db", db, "import", SEED).exit_code == 0
    old = os.umask(0o022)
    try:
        out = tmp_path / "out.db"
        assert run("--db", db, "export", out).exit_code == 0
        assert stat.S_IMODE(out.stat().st_mode) == 0o644  # not mkstemp's 0600
        out.chmod(0o640)
        assert run("--db", db, "export", out).exit_code == 0
        assert stat.S_IMODE(out.stat().st_mode) == 0o640
        link = tmp_path / "link.db"
        link.symlink_to(out)
        assert run("--db", db, "export", link, "--format", "binary").exit_code == 0
        assert link.is_symlink() and read_legacy(out).format == "binary"
        os.umask(0o027)  # a new file takes the umask in force (read, not set, by atomic)
        assert run("--db", db, "export", tmp_path / "new.db").exit_code == 0
        assert stat.S_IMODE((tmp_path / "new.db").stat().st_mode) == 0o640
        assert os.umask(0o027) == 0o027
    finally:
        os.umask(old)


def test_a_merged_store_re_imports_its_own_export_with_the_same_names(
    tmp_path: Path, new_store: NewStore
) -> None:
    """Robots from a UTF-8 file and a cp1252 file: the export mixes encodings, and
    reading it back must not turn "José" into mojibake."""
    utf = fleet_file(tmp_path / "utf.db", {"José": "utf"})
    latin = tmp_path / "latin.db"
    latin.write_bytes(
        write_xml(
            LegacyDocument.from_tables(
                [
                    LegacyTable("RPD_list", ("robot_name",), (("Se\udcf1or",),)),
                    LegacyTable(
                        "Se\udcf1or:global_params", ("param", "value"), (("k", "caf\udce9"),)
                    ),
                ]
            )
        )
    )
    with rpdstore.open_store(new_store("a")) as a:
        a.import_file(utf)
        a.import_file(latin)
        assert a.robots() == ["José", "Señor"]
        a.export_file(tmp_path / "merged.db")
    with rpdstore.open_store(new_store("b")) as b:
        b.import_file(tmp_path / "merged.db")
        assert b.robots() == ["José", "Señor"]
        assert b.get_param("k", robot="Señor") == "café"
        b.export_file(tmp_path / "again.db")
    assert (tmp_path / "again.db").read_bytes() == (tmp_path / "merged.db").read_bytes()


def test_a_bad_store_location_is_a_one_error(tmp_path: Path) -> None:
    # SQLite paths and bad URLs: each used to end in a traceback.
    not_a_store = tmp_path / "legacy.db"
    not_a_store.write_bytes(SEED.read_bytes())  # a legacy file is no SQLite database
    cases: list[tuple[list[object], str]] = [
        (["--db", not_a_store, "robots"], "not an rpdstore store"),
        (["--db", not_a_store, "import", SEED], "not an rpdstore store"),
        (["--db", tmp_path, "import", SEED], "is a directory"),
        (["--db", "foo://bar", "robots"], "cannot use store URL"),
    ]
    for args, needle in cases:
        assert needle in one_error(run(*args)), args
    assert not_a_store.read_bytes() == SEED.read_bytes()


def test_db_upgrade_refuses_a_foreign_database(tmp_path: Path) -> None:
    import sqlite3

    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (x)")
    assert "not an rpdstore store" in one_error(run("--db", other, "db", "upgrade"))
    with sqlite3.connect(other) as conn:
        tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")]
    assert tables == ["t"]


def test_deferred_commits_are_atomic_and_later_writes_are_durable_again(tmp_path: Path) -> None:
    """A bulk run commits each file without an fsync (synchronous=NORMAL) and flushes
    at the end; a normal write afterwards is back to synchronous=FULL."""
    from rpdstore.db import engine as db_engine
    from rpdstore.db import migrate

    eng = migrate.open_for_write(tmp_path / "s.sqlite")
    try:
        with db_engine.write_transaction(eng, durable=False) as conn:
            assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 1  # NORMAL
        db_engine.flush_to_disk(eng)
        with db_engine.write_transaction(eng) as conn:
            assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 2  # FULL
        with pytest.raises(RuntimeError), db_engine.write_transaction(eng, durable=False) as conn:
            conn.exec_driver_sql("CREATE TABLE scratch (x)")
            raise RuntimeError("fail half-way")
        with db_engine.read_connection(eng) as conn:
            names = [r[0] for r in conn.exec_driver_sql("SELECT name FROM sqlite_master")]
        assert "scratch" not in names  # rolled back whole, deferred or not
    finally:
        eng.dispose()


def _doc_file(path: Path, tables: list[LegacyTable]) -> Path:
    path.write_bytes(write_xml(LegacyDocument.from_tables(tables)))
    return path


def test_verbatim_tables_that_a_robot_would_write_are_refused_or_give_way(
    tmp_path: Path, store_url: str
) -> None:
    params = ("param", "value")
    # a.db: robot A, and B:global_params, kept verbatim (no robot B in a.db's RPD_list).
    a = _doc_file(
        tmp_path / "a.db",
        [
            LegacyTable("RPD_list", ("robot_name",), (("A",),)),
            LegacyTable("A:global_params", params, (("k", "a"),)),
            LegacyTable("B:global_params", params, (("k", "kept verbatim"),)),
        ],
    )
    # b.db brings robot B, whose own table has that name.
    b = _doc_file(
        tmp_path / "b.db",
        [
            LegacyTable("RPD_list", ("robot_name",), (("B",),)),
            LegacyTable("B:global_params", params, (("k", "b"),)),
        ],
    )
    assert run("--db", store_url, "import", a).exit_code == 0
    line = one_error(run("--db", store_url, "import", b))
    assert "'B:global_params'" in line and "verbatim" in line and "--on-conflict replace" in line
    r = run("--db", store_url, "import", b, "--on-conflict", "replace")
    assert r.exit_code == 0, r.output
    assert "gave way" in r.stderr  # reported, not dropped silently
    assert run("--db", store_url, "param", "k", "--robot", "B").stdout == "b\n"
    assert run("--db", store_url, "export", tmp_path / "all.db").exit_code == 0
    # The other way round: a verbatim table named like a robot's table in the store.
    c = _doc_file(
        tmp_path / "c.db",
        [
            LegacyTable("RPD_list", ("robot_name",), (("C",),)),
            LegacyTable("A:global_params", ("other",), (("x",),)),
        ],
    )
    line = one_error(run("--db", store_url, "import", c))
    assert "'A:global_params'" in line and "robot 'A'" in line


def test_db_commands_honour_wait(tmp_path: Path) -> None:
    """`--wait` bounds how long `db upgrade` waits for another writer (default 5 s)."""
    import sqlite3
    import time

    db = tmp_path / "s.sqlite"
    assert run("--db", db, "import", SEED).exit_code == 0
    other = sqlite3.connect(db, isolation_level=None)
    try:
        other.execute("BEGIN IMMEDIATE")  # another process holds the write lock
        start = time.monotonic()
        line = one_error(run("--db", db, "--wait", "0.2", "db", "upgrade"))
        assert time.monotonic() - start < 3
        assert "busy" in line and "--wait" in line
    finally:
        other.execute("ROLLBACK")
        other.close()
