"""A store URL that cannot be used is one line saying why: a missing driver, a malformed URL."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import one_error
from typer.testing import CliRunner

from rpdstore import StoreError, open_store
from rpdstore.cli import app

RUNNER = CliRunner()

#: Runs the CLI with psycopg unimportable, as on an install without the extra.
WITHOUT_PSYCOPG = (
    "import sys\n"
    "sys.modules['psycopg'] = None  # import psycopg now raises ImportError\n"
    "from rpdstore.cli import main\n"
    "sys.argv = ['rpdstore', *sys.argv[1:]]\n"
    "main()\n"
)


def test_a_missing_driver_names_the_extra_to_install(tmp_path: Path) -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            WITHOUT_PSYCOPG,
            "--db",
            "postgresql+psycopg://rpd:secret@dbhost/fleet",
            "selected",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
    )
    assert done.returncode == 1, done.stderr
    assert done.stderr.splitlines() == [
        "error: store postgresql+psycopg://rpd:***@dbhost/fleet needs the database driver "
        "'psycopg', not installed: pip install 'rpdstore[postgresql]'"
    ]


@pytest.mark.parametrize(
    ("url", "problem"),
    [
        ("postgresql+psycopg://rpd:secret@dbhost:port/fleet", "its port is not a number"),
        ("postgresql+nodriver://dbhost/fleet", "Can't load plugin"),
        ("nosuchdb://dbhost/fleet", "Can't load plugin"),
    ],
)
def test_a_malformed_url_is_one_line_without_its_password(url: str, problem: str) -> None:
    line = one_error(RUNNER.invoke(app, ["--db", url, "selected"]))
    assert problem in line
    assert "secret" not in line
    assert line.startswith("error: cannot use store URL")


def test_the_library_raises_store_error_for_a_malformed_url() -> None:
    with open_store("postgresql+psycopg://u:pw@h:x/db") as store, pytest.raises(StoreError) as e:
        store.robots()
    assert "its port is not a number" in str(e.value) and "pw" not in str(e.value)


def test_a_fifo_given_as_the_store_is_refused_not_waited_on(tmp_path: Path) -> None:
    fifo = tmp_path / "store.sqlite"
    os.mkfifo(fifo)
    for args in (["selected"], ["history"], ["select", "A"]):
        line = one_error(RUNNER.invoke(app, ["--db", str(fifo), *args]))
        assert line == f"error: store {fifo} is not a regular file; give the path of a store file"


def test_a_damaged_store_is_one_line(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    with open_store(db) as store:
        store.add_robot("A")
        store.set_param("p", "1", robots=["A"])
        store.select("A")
    conn = sqlite3.connect(db)
    (root,) = conn.execute(
        "SELECT rootpage FROM sqlite_master WHERE name = 'global_param'"
    ).fetchone()
    (size,) = conn.execute("PRAGMA page_size").fetchone()
    conn.close()
    with db.open("r+b") as f:  # the parameters' table page, overwritten
        f.seek((root - 1) * size)
        f.write(b"\xff" * size)
    line = one_error(RUNNER.invoke(app, ["--db", str(db), "param", "p"]))
    assert line.startswith(f"error: store {db} is damaged (database disk image is malformed)")
