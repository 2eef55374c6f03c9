"""Inputs that are not legacy files one can read: one line each, naming the file, exit 1.

* a file or folder the user may not read (run as ``nobody``: root reads mode 000);
* a SQLite database (an rpdstore store) where a legacy file belongs.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest
from helpers import one_error
from typer.testing import CliRunner

from rpdstore import open_store
from rpdstore.cli import app

SAMPLE = Path(str(files("rpdstore.data").joinpath("sample.db")))
SETPRIV = shutil.which("setpriv")
AS_NOBODY = [SETPRIV or "setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"]
DENIED = "cannot be read: permission denied"
UNLISTED = "folder cannot be listed: permission denied"


def rpdstore(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rpdstore", *map(str, args)],
        capture_output=True, text=True, cwd=cwd, timeout=120,
    )  # fmt: skip


# -- unreadable files and folders ------------------------------------------------


@pytest.fixture
def shared() -> Iterator[Path]:
    """A folder under /tmp that ``nobody`` may enter and write (tmp_path is root's, 0700)."""
    if os.geteuid() != 0 or SETPRIV is None:
        pytest.skip("needs root and setpriv, to run the command as the user nobody")
    base = Path(tempfile.mkdtemp(prefix="rpdstore-nobody-"))
    base.chmod(0o777)
    probe = subprocess.run(
        [*AS_NOBODY, sys.executable, "-c", "import rpdstore"], capture_output=True, cwd=base
    )
    if probe.returncode != 0:
        shutil.rmtree(base)
        pytest.skip(f"nobody cannot run this Python: {probe.stderr.decode()[-200:]}")
    try:
        yield base
    finally:
        for p in base.rglob("*"):  # rmtree as root works, but restore modes for clarity
            if p.is_dir():
                p.chmod(0o755)
        shutil.rmtree(base)


def as_nobody(base: Path, *args: str | Path) -> subprocess.CompletedProcess[str]:
    """``rpdstore --db BASE/s.sqlite ARGS`` run by nobody in ``base``."""
    return subprocess.run(
        [*AS_NOBODY, sys.executable, "-m", "rpdstore", "--db", str(base / "s.sqlite"),
         *map(str, args)],
        capture_output=True, text=True, cwd=base, env=nobody_env(base), timeout=120,
    )  # fmt: skip


def nobody_env(base: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    env["HOME"] = str(base)  # nobody's home does not exist
    return env


def legacy(path: Path, mode: int = 0o644) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(SAMPLE, path)
    path.chmod(mode)
    return path


def robots_in(base: Path) -> list[str]:
    with open_store(base / "s.sqlite") as s:
        return s.robots()


def only_error(done: subprocess.CompletedProcess[str]) -> str:
    """Exit 1, and stderr is exactly one ``error:`` line, no traceback."""
    assert "Traceback" not in done.stdout + done.stderr, done.stderr
    assert done.returncode == 1, (done.returncode, done.stdout, done.stderr)
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


def test_an_unreadable_file_in_a_folder_fails_alone(shared: Path) -> None:
    legacy(shared / "fleet" / "a.db", 0o000)
    legacy(shared / "fleet" / "b.db")
    done = as_nobody(shared, "import", "fleet")
    assert only_error(done) == f"error: {Path('fleet', 'a.db')}: {DENIED}"
    assert robots_in(shared)  # b.db was imported


def test_diff_with_an_unreadable_file_is_one_line(shared: Path) -> None:
    legacy(shared / "a.db", 0o000)
    legacy(shared / "b.db")
    assert as_nobody(shared, "import", "b.db").returncode == 0
    assert only_error(as_nobody(shared, "diff", "store", "a.db")) == f"error: a.db: {DENIED}"


# Typer's Path arguments would check readability themselves and stop the whole
# command with a usage error (exit 2): the commands declare readable=False.


def test_an_unreadable_file_named_fails_alone(shared: Path) -> None:
    legacy(shared / "a.db", 0o000)
    legacy(shared / "b.db")
    done = as_nobody(shared, "import", "a.db", "b.db")
    assert only_error(done) == f"error: a.db: {DENIED}"
    assert robots_in(shared)  # b.db was imported


def test_legacy_dump_of_an_unreadable_file_is_one_line(shared: Path) -> None:
    legacy(shared / "a.db", 0o000)
    done = as_nobody(shared, "legacy", "dump", "a.db")
    assert only_error(done) == f"error: a.db: {DENIED}"
    assert done.stdout == ""


def test_a_folder_that_cannot_be_listed_fails_alone(shared: Path) -> None:
    legacy(shared / "fleet" / "b.db")
    legacy(shared / "fleet" / "locked" / "a.db")
    (shared / "fleet" / "locked").chmod(0o000)
    done = as_nobody(shared, "import", "fleet")
    assert only_error(done) == f"error: {Path('fleet', 'locked')}: {UNLISTED}"
    assert robots_in(shared)  # fleet/b.db was imported


def test_reading_a_folder_that_cannot_be_listed_says_so(shared: Path) -> None:
    """What the file reader reports for such a folder (bulk's walk, once fixed, hands it over)."""
    (shared / "locked").mkdir()
    (shared / "locked").chmod(0o000)
    code = (
        "import sys\n"
        "from rpdstore.errors import InputError\n"
        "from rpdstore.importers.csimpledb.files import read_legacy\n"
        "try:\n"
        "    read_legacy(sys.argv[1])\n"
        "except InputError as e:\n"
        "    print(e)\n"
    )
    done = subprocess.run(
        [*AS_NOBODY, sys.executable, "-c", code, "locked"],
        capture_output=True, text=True, cwd=shared, env=nobody_env(shared), timeout=120,
    )  # fmt: skip
    assert (done.stdout, done.stderr) == (f"locked: {UNLISTED}\n", "")


# -- a SQLite database where a legacy file belongs -----------------------------


@pytest.fixture(scope="module")
def store_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real store, made as a user would: rpdstore --db s.sqlite import SAMPLE."""
    path = tmp_path_factory.mktemp("store") / "s.sqlite"
    done = rpdstore("--db", path, "import", SAMPLE)
    assert done.returncode == 0, done.stderr
    assert path.read_bytes()[:16] == b"SQLite format 3\0"
    return path


def not_legacy(path: Path) -> str:
    return (
        f"error: {path}: is a SQLite database (an rpdstore store?), not a legacy "
        f"CSimpleDatabase file; open a store with --db {shlex.quote(str(path))}"
    )


def test_importing_a_store_says_it_is_one(store_file: Path, tmp_path: Path) -> None:
    other = tmp_path / "t.sqlite"
    result = CliRunner().invoke(app, ["--db", str(other), "import", str(store_file)])
    assert one_error(result) == not_legacy(store_file)
    # with another file: that one is still imported
    result = CliRunner().invoke(app, ["--db", str(other), "import", str(store_file), str(SAMPLE)])
    assert one_error(result) == not_legacy(store_file)
    with open_store(other) as s:
        assert s.robots()


def test_legacy_dump_of_a_store_says_it_is_one(store_file: Path) -> None:
    result = CliRunner().invoke(app, ["legacy", "dump", str(store_file)])
    assert one_error(result) == not_legacy(store_file)
    assert result.stdout == ""


def test_diff_with_a_store_file_says_it_is_one(store_file: Path) -> None:
    result = CliRunner().invoke(app, ["--db", str(store_file), "diff", str(store_file), "store"])
    assert one_error(result) == not_legacy(store_file)
    result = CliRunner().invoke(app, ["--db", str(store_file), "diff", "store", str(SAMPLE)])
    assert result.exit_code == 0, result.output  # what the message points to works


def test_a_store_path_with_a_space_is_quoted_in_the_fix(tmp_path: Path) -> None:
    spaced = tmp_path / "my store.sqlite"
    shutil.copyfile(SAMPLE, tmp_path / "x.db")
    with open_store(spaced) as s:
        s.import_file(tmp_path / "x.db")
    result = CliRunner().invoke(app, ["legacy", "dump", str(spaced)])
    assert one_error(result).endswith(f"open a store with --db '{spaced}'")
