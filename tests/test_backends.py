"""What must hold the same on every backend: NUL bytes, ASCII-only case folding,
concurrent writers, and a server that cannot be reached.

Each store test runs on SQLite and, with ``$RPDSTORE_TEST_PG_URL``, on PostgreSQL
(``tests/conftest.py``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from helpers import RPDSTORE
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

import rpdstore
from rpdstore import NotFoundError
from rpdstore.cli import app
from rpdstore.db.engine import NUL_ESCAPE, escape_nul, resolve_url, unescape_nul
from rpdstore.importers.csimpledb.binary import write_binary
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.files import read_legacy

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"

#: Values with NUL and with the escape character itself, in every text column.
ROBOT = "R\x00b"
MODULE = "HAD\x00X"
ALIAS = "0\x00"
CONFIG = "[x]\x00\nk = \u2400 v\x00\x00"
PARAMS = (("p\x00", "a\x00b"), ("lit", "x\u2400y"), ("both", "\u2400\x00\u24000"), ("plain", "v"))
OPAQUE = LegacyTable("log\x00", ("f\x00",), (("r\x00\u2400",),))


def nul_file(path: Path) -> Path:
    doc = LegacyDocument.from_tables(
        [
            LegacyTable("RPD_list", ("robot_name",), ((ROBOT,),)),
            LegacyTable("selected_RPD", ("selected_robot",), ((ROBOT,),)),
            LegacyTable(f"{ROBOT}:global_params", ("param", "value"), PARAMS),
            LegacyTable(f"{ROBOT}:{MODULE}:{ALIAS}", ("config",), ((CONFIG,),)),
            OPAQUE,
        ]
    )
    path.write_bytes(write_binary(doc))
    return path


def raw_values(store: str, sql: str) -> list[tuple[Any, ...]]:
    """What a SQL reader sees (plain SQLAlchemy, no rpdstore types)."""
    engine = sa.create_engine(resolve_url(store))
    try:
        with engine.connect() as conn:
            return [tuple(r) for r in conn.execute(sa.text(sql))]
    finally:
        engine.dispose()


# -- the NUL escape -------------------------------------------------------------------------


@given(st.text())
def test_nul_escape_is_lossless_and_nul_free(value: str) -> None:
    stored = escape_nul(value)
    assert "\x00" not in stored
    assert unescape_nul(stored) == value
    if "\x00" not in value and NUL_ESCAPE not in value:
        assert stored is value  # other text is stored unchanged


def test_nul_escape_spelling() -> None:
    assert escape_nul("a\x00b") == "a\u24000b"
    assert escape_nul("x\u2400y") == "x\u2400\u2400y"
    assert escape_nul("\u2400\x00") == "\u2400\u2400\u24000"
    # Text an SQL user wrote by hand that escape_nul never writes is read as is.
    assert unescape_nul("\u2400x \u2400") == "\u2400x \u2400"


def test_nul_bytes_survive_every_column(tmp_path: Path, store_url: str, backend: str) -> None:
    source = nul_file(tmp_path / "nul.bin")
    out = tmp_path / "out.bin"
    with rpdstore.open_store(store_url) as store:
        store.import_file(source)
        assert store.robots() == [ROBOT]
        assert store.robot_name() == ROBOT
        for name, value in PARAMS:
            assert store.get_param(name) == value
            assert store.get_param(name.upper(), ROBOT) == value
        assert store.settings_for_module(MODULE, ALIAS) == CONFIG
        assert store.alias_count(MODULE) == 1
        assert store.aliases(MODULE, ROBOT) == [ALIAS]
        with pytest.raises(NotFoundError) as err:
            store.get_param("p")
        assert "its parameters: p\x00, lit," in str(err.value)  # the slow path too
        store.export_file(out, fmt="binary")
    assert out.read_bytes() == source.read_bytes()
    assert read_legacy(out).document == read_legacy(source).document

    # What a SQL reader sees: the values themselves on SQLite; on PostgreSQL
    # NUL as U+2400 + "0", a literal U+2400 doubled, anything else unchanged.
    seen = dict(raw_values(store_url, "SELECT name, value FROM global_param"))
    if backend == "sqlite":
        assert seen == dict(PARAMS)
    else:
        assert seen == {
            "p\u24000": "a\u24000b",
            "lit": "x\u2400\u2400y",
            "both": "\u2400\u2400\u24000\u2400\u24000",
            "plain": "v",
        }
        assert raw_values(store_url, "SELECT name FROM robot") == [("R\u24000b",)]
        assert raw_values(store_url, "SELECT module, alias FROM module_settings") == [
            ("HAD\u24000X", "0\u24000")
        ]


# -- case folding -----------------------------------------------------------------------------


def test_parameter_names_fold_ascii_only(tmp_path: Path, store_url: str) -> None:
    # MRPT's query() compares with strcasecmp: only A-Z fold.  PostgreSQL's
    # lower() would also fold É to é under most collations.
    doc = LegacyDocument.from_tables(
        [
            LegacyTable("RPD_list", ("robot_name",), (("R",),)),
            LegacyTable("selected_RPD", ("selected_robot",), (("R",),)),
            LegacyTable("R:global_params", ("param", "value"), (("Énergie", "1"), ("Mode", "2"))),
        ]
    )
    source = tmp_path / "f.bin"
    source.write_bytes(write_binary(doc))
    with rpdstore.open_store(store_url) as store:
        store.import_file(source)
        assert store.get_param("Énergie") == "1"
        assert store.get_param("éNERGIE".replace("é", "É")) == "1"
        assert store.get_param("mODE") == "2"
        with pytest.raises(NotFoundError):
            store.get_param("énergie")


# -- concurrent writers -----------------------------------------------------------------------

IMPORT_SCRIPT = """
import subprocess, sys, time
from pathlib import Path
from typing import Any
go = Path(sys.argv[1])
while not go.exists():
    time.sleep(0.002)
done = subprocess.run(sys.argv[2:], capture_output=True, text=True)
sys.stdout.write(done.stdout)
sys.stderr.write(done.stderr)
sys.exit(done.returncode)
"""


def test_racing_imports_end_cleanly(tmp_path: Path, new_store: Callable[[str], str]) -> None:
    # Two processes import the same robots (from two files) into one store at
    # once: one imports, the other finds them there, a one-line conflict; never a
    # traceback, never the robots twice.
    env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    for attempt in range(3):
        store_url = new_store(f"race{attempt}")
        with rpdstore.open_store(store_url) as store:
            store.engine(write=True)  # it exists, so both race on the import itself
        go = tmp_path / f"go{attempt}"
        copies = []
        for i in range(2):
            copy = tmp_path / f"seed{attempt}_{i}.db"
            copy.write_bytes(SEED.read_bytes())
            copies.append(copy)
        argv = [[str(RPDSTORE), "--db", store_url, "import", str(c)] for c in copies]
        workers = [
            subprocess.Popen(
                [sys.executable, "-c", IMPORT_SCRIPT, str(go), *a],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=env,
            )
            for a in argv
        ]
        time.sleep(0.5)  # both started and waiting
        go.touch()
        outcomes = [(w.wait(timeout=120), *w.communicate()) for w in workers]
        for code, _out, err in outcomes:
            assert "Traceback" not in err, err
            assert code in (0, 1), err
            if code == 1:
                lines = err.splitlines()
                assert len(lines) == 1 and lines[0].startswith("error: "), lines
                assert "already in the store" in lines[0], lines
        assert sorted(code for code, _, _ in outcomes) == [0, 1]
        with rpdstore.open_store(store_url) as store:
            assert store.robots() == ["SENA", "Sancho", "Picasso", "SimRobot"]


# -- a server that is not there ---------------------------------------------------------------


def test_unreachable_server_is_one_line(tmp_path: Path) -> None:
    url = "postgresql+psycopg://postgres@127.0.0.1:1/test?connect_timeout=2"
    result = CliRunner().invoke(app, ["--db", url, "robots"])
    assert result.exit_code == 1, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: cannot connect to store "), lines
    assert "127.0.0.1:1/test" in lines[0]


def _until_the_import_waits(
    engine: sa.Engine, backend: str, worker: subprocess.Popen[str], store_url: str
) -> None:
    """Return once the import is blocked on the other writer.

    PostgreSQL: its lock request is seen not granted in pg_locks.  SQLite: the
    import has the store file open and sleeps in the kernel, which in an
    import only SQLite's busy handler does (it sleeps between tries of the
    lock BEGIN IMMEDIATE waits for).  Without /proc, a fixed wait.
    """
    deadline = time.monotonic() + 60
    if backend == "sqlite":
        if not Path("/proc/self/wchan").exists():
            time.sleep(1.0)
            return
        store = os.path.realpath(store_url)
        proc = Path("/proc") / str(worker.pid)
        while time.monotonic() < deadline and worker.poll() is None:
            try:
                opened = any(os.readlink(fd) == store for fd in (proc / "fd").iterdir())
                sleeping = "nanosleep" in (proc / "wchan").read_text()
            except OSError:  # a descriptor closed while we looked
                opened = sleeping = False
            if opened and sleeping:
                return
            time.sleep(0.01)
        raise AssertionError("the import never waited for the other writer's lock")
    # This test's store's connections carry its schema as application_name
    # (conftest): the locks of other tests' stores do not count.
    name = sa.make_url(resolve_url(store_url)).query.get("application_name")
    with engine.connect() as watch:
        while time.monotonic() < deadline:
            waiting = watch.execute(
                sa.text(
                    "SELECT count(*) FROM pg_locks l JOIN pg_stat_activity a ON a.pid = l.pid "
                    "WHERE NOT l.granted AND a.application_name = :name"
                ),
                {"name": name},
            ).scalar()
            watch.rollback()
            if waiting:
                return
            time.sleep(0.05)
    raise AssertionError("the import never waited on the other writer's row")


def test_a_writer_racing_outside_rpdstore_is_a_one_line_error(
    tmp_path: Path, store_url: str, backend: str
) -> None:
    # A writer that does not take rpdstore's write lock (a hand-made INSERT, an
    # old tool) adds robot SENA while an import of SENA runs.  The import must
    # end with one line, and the other writer's row must be all there is.
    with rpdstore.open_store(store_url) as store:
        store.engine(write=True)
    other = sa.create_engine(resolve_url(store_url))
    env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    try:
        with other.connect() as conn:
            if backend == "sqlite":
                conn.exec_driver_sql("BEGIN IMMEDIATE")  # pysqlite would defer the lock
            conn.execute(
                sa.text(
                    "INSERT INTO robot (id, name, position, encoding) "
                    "VALUES (99, 'SENA', 0, 'utf-8')"
                )
            )
            worker = subprocess.Popen(
                [str(RPDSTORE), "--db", store_url, "import", str(SEED)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                env=env,
            )
            _until_the_import_waits(other, backend, worker, store_url)
            conn.commit()
        code = worker.wait(timeout=60)
        _out, err = worker.communicate()
    finally:
        other.dispose()
    assert "Traceback" not in err, err
    assert code == 1, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    if backend == "sqlite":  # the import waited for the lock, then found SENA there
        assert "'SENA'" in lines[0] and "already in the store" in lines[0]
    else:  # the import inserted SENA too and waited on the unique index
        assert "another process wrote the same rows" in lines[0]
        assert "uq_robot_name" in lines[0]
    with rpdstore.open_store(store_url) as store:
        assert store.robots() == ["SENA"]
