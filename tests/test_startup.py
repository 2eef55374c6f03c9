"""Start-up stays cheap: ``--help`` and the read commands load none of the heavy libraries.

Their time is measured by ``benchmarks/bench_startup.py``; what these tests
hold is the cause of a slow start, which timing on a busy machine cannot:
SQLAlchemy, Alembic, lxml, matplotlib, FastAPI (and pydantic, which a newer
Typer imports for every option) are imported only by the commands that use them.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

import pytest

from rpdstore import open_store

HEAVY = ("sqlalchemy", "alembic", "lxml", "matplotlib", "fastapi", "uvicorn", "pydantic")
PROBE = (
    "import sys, runpy\n"
    "sys.argv = ['rpdstore', *sys.argv[1:]]\n"
    "try:\n"
    "    runpy.run_module('rpdstore', run_name='__main__')\n"
    "except SystemExit:\n"
    "    pass\n"
    f"print('HEAVY', sorted(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)\n"
)


def heavy_imports(*args: str, cwd: Path) -> list[str]:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args], capture_output=True, text=True, cwd=cwd, check=False
    )
    last = [line for line in done.stderr.splitlines() if line.startswith("HEAVY ")]
    assert last, done.stderr
    return list(ast.literal_eval(last[-1][6:]))


@pytest.fixture(scope="module")
def sample_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("startup") / "fleet.sqlite"
    with open_store(db) as store:
        store.import_file(Path(str(files("rpdstore.data").joinpath("sample.db"))))
    return db


def test_help_imports_no_heavy_library(tmp_path: Path) -> None:
    assert heavy_imports("--help", cwd=tmp_path) == []


@pytest.mark.parametrize(
    "args",
    [
        ["selected"],
        ["param", "shape_2D"],
        ["settings", "HAD_SONAR", "1", "--robot", "Sancho"],
        ["aliases", "HAD_SONAR", "--robot", "Sancho"],
        ["robots"],
    ],
)
def test_read_commands_import_no_heavy_library(sample_store: Path, args: list[str]) -> None:
    assert heavy_imports("--db", str(sample_store), *args, cwd=sample_store.parent) == []


def test_an_unknown_name_is_still_one_line(sample_store: Path) -> None:
    """The error path may load more (the robot listing), but answers as before."""
    done = subprocess.run(
        [sys.executable, "-m", "rpdstore", "--db", str(sample_store), "param", "no_such"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 1
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: robot 'Picasso' has no parameter")
