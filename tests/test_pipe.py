"""A reader that stops early (``rpdstore robots | head -1``): exit 0, no traceback.

Real processes on a real pipe: the reader takes one line and closes its end while
rpdstore still has far more than a pipe holds (64 KiB on Linux) to write.  Both with
Python's usual buffered standard output and with ``PYTHONUNBUFFERED`` set (where a
short write is silently cut and only the next write fails).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import rpd_file

from rpdstore.store import open_store


@pytest.fixture(params=["buffered", "unbuffered"])
def buffering(request: pytest.FixtureRequest) -> str:
    return str(request.param)


def first_line_then_close(*args: str | Path, cwd: Path, buffering: str) -> tuple[bytes, int, str]:
    """Run ``python -m rpdstore ARGS``, read one line of its output, close the pipe."""
    env = {k: v for k, v in os.environ.items() if k not in ("RPDSTORE_DB", "PYTHONUNBUFFERED")}
    if buffering == "unbuffered":
        env["PYTHONUNBUFFERED"] = "1"
    proc = subprocess.Popen(
        [sys.executable, "-m", "rpdstore", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=cwd,
        env=env,
    )
    assert proc.stdout is not None and proc.stderr is not None
    line = proc.stdout.readline()
    proc.stdout.close()  # as head does after its line
    try:
        err = proc.stderr.read().decode()
        code = proc.wait(timeout=120)
    finally:
        proc.kill()
    return line, code, err


@pytest.fixture
def big_file(tmp_path: Path) -> Path:
    """3,000 robots with long names and a long settings text: megabytes of output."""
    names = [f"AGV-{i:05d}-{'x' * 40}" for i in range(3000)]
    return rpd_file(
        tmp_path / "big.db",
        names,
        selected=names[0],
        settings={names[0]: {("HAD_LOG", "0"): "line = 1234567890\n" * 50_000}},
    )


@pytest.fixture
def big_store(big_file: Path, tmp_path: Path) -> str:
    store = str(tmp_path / "big.sqlite")
    with open_store(store) as s:
        s.import_file(big_file)
    return store


@pytest.mark.parametrize(
    "args",
    [
        ("robots",),  # a rich table
        ("robots", "--json"),
        ("settings", "HAD_LOG"),  # one value, written as it is
        ("sql", "SELECT name FROM robot", "--csv"),
    ],
)
def test_a_store_read_into_a_reader_that_stops_early(
    big_store: str, tmp_path: Path, buffering: str, args: tuple[str, ...]
) -> None:
    line, code, err = first_line_then_close(
        "--db", big_store, *args, cwd=tmp_path, buffering=buffering
    )
    assert line.strip()
    assert (code, err) == (0, "")


def test_legacy_dump_into_a_reader_that_stops_early(
    big_file: Path, tmp_path: Path, buffering: str
) -> None:
    line, code, err = first_line_then_close(
        "legacy", "dump", big_file, cwd=tmp_path, buffering=buffering
    )
    assert line.strip() == b"{"
    assert (code, err) == (0, "")


def test_an_error_keeps_its_exit_code(tmp_path: Path, buffering: str) -> None:
    line, code, err = first_line_then_close(
        "--db", tmp_path / "missing.sqlite", "robots", cwd=tmp_path, buffering=buffering
    )
    assert (line, code) == (b"", 1) and err.startswith("error: ")
