"""Bulk import (``rpdstore import PATHS...`` and ``Store.import_paths``).

Folders walked recursively, each file its own transaction, conflicts between
files of one run, "unchanged" re-runs, and how a run reports: a rich progress bar
on a terminal (driven through a real pseudo-terminal), plain lines otherwise,
nothing but errors with ``--quiet``, and a summary table after a multi-file run.

Every store test runs on each backend of ``tests/conftest.py`` (SQLite files
under ``tmp_path``; PostgreSQL schemas with ``$RPDSTORE_TEST_PG_URL``), except the
pseudo-terminal ones, which are about terminal output and use SQLite.  "Exactly
as before" is judged by content (a full export plus every table's row count, and the
``source_file`` rows), not by the store file's bytes, which WAL may rewrite.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from helpers import RPDSTORE, no_bug, ok, one_error, row_counts, rpd_file, usage_error
from typer.testing import CliRunner, Result

import rpdstore
import rpdstore.bulk
from rpdstore import InputError, NotFoundError
from rpdstore.bulk import BulkResult, Failure, expand
from rpdstore.cli import app
from rpdstore.db.engine import resolve_url
from rpdstore.importers.csimpledb.document import LegacyTable
from rpdstore.importers.csimpledb.files import read_legacy
from rpdstore.pipeline import ImportSummary

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"
RAW_AMPERSAND = LEGACY / "quirks" / "raw_ampersand.db"  # XML MRPT refuses
TRUNCATED = LEGACY / "quirks" / "binary_truncated.bin"
EXTRA_TABLES = LEGACY / "extra_tables.db"  # imports with warnings
RUNNER = CliRunner()
STATUSES = ("imported", "unchanged", "skipped", "failed")
ANSI = re.compile(r"\x1b(\[[0-9;?]*[ -/]*[@-~]|[@-Z\\-_])")
#: conftest's ``new_store`` fixture: a fresh store location from a short name.
NewStore = Callable[[str], str]
GPS = "// This is a configuration block for HAD_GPS\n[gps]\nCOM_port = COM1\nbaud_rate = 9600"


@pytest.fixture(autouse=True)
def _no_ambient_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # A store named by the developer's environment or cwd must not leak in.
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    monkeypatch.chdir(tmp_path)


# -- helpers ---------------------------------------------------------------------------


def wheels_file(path: Path, robots: list[str], wheels: str = "4") -> Path:
    """A file whose every robot has one parameter, ``wheels``."""
    return rpd_file(path, robots, params={r: [("wheels", wheels)] for r in robots})


def bad_xml(path: Path) -> Path:
    """A file MRPT refuses to load (a raw '&' in the XML)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(RAW_AMPERSAND, path)
    return path


def snapshot(store_path: str) -> tuple[str, dict[str, int]]:
    """The store's content: what a full export reads back as, and every table's row count."""
    with tempfile.TemporaryDirectory(prefix="rpdstore-snapshot-") as scratch:
        out = Path(scratch) / "snapshot.bin"
        with rpdstore.open_store(store_path) as store:
            store.export_file(out, fmt="binary")
        exported = read_legacy(out).document.to_json()
    return exported, row_counts(store_path)


def sql(store_path: str, query: str, **params: Any) -> list[tuple[Any, ...]]:
    engine = sa.create_engine(resolve_url(store_path))
    try:
        with engine.connect() as conn:
            return [tuple(r) for r in conn.execute(sa.text(query), params)]
    finally:
        engine.dispose()


def source_rows(store_path: str) -> list[tuple[Any, ...]]:
    return sql(
        store_path, "SELECT id, path, sha256, format, imported_at FROM source_file ORDER BY id"
    )


def sources_of(store_path: str, file: Path) -> int:
    """How many ``source_file`` rows record an import of ``file``."""
    rows = sql(
        store_path, "SELECT count(*) FROM source_file WHERE path = :p", p=str(file.resolve())
    )
    return int(rows[0][0])


def invoke(*args: str | Path) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args])


def _cells(line: str) -> list[str]:
    """The cells of one row of a rich table ('│ a │ b │' -> ['a', 'b'])."""
    return [c.strip() for c in line.strip().strip("│┃").split("│") if "━" not in c and "─" not in c]


def summary_rows(text: str) -> dict[str, list[int]]:
    """The summary table's rows: status -> [files, robots, tables]."""
    rows: dict[str, list[int]] = {}
    for line in text.splitlines():
        cells = _cells(line)
        if cells and cells[0] in STATUSES:
            rows[cells[0]] = [int(c.replace(",", "")) for c in cells[1:]]
    assert sorted(rows) == sorted(STATUSES), text
    return rows


def file_lines(stdout: str) -> list[str]:
    """The per-file lines of a plain run (everything before the summary table)."""
    lines = stdout.splitlines()
    if "import summary" in lines:
        lines = lines[: lines.index("import summary")]
    return lines


def plain(text: str) -> str:
    """Terminal output as the user ends up reading it, escape sequences removed."""
    return ANSI.sub("", text).replace("\r\n", "\n").replace("\r", "\n")


def clean_env(**extra: str) -> dict[str, str]:
    drop = {"RPDSTORE_DB", "NO_COLOR", "FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE"}
    return {k: v for k, v in os.environ.items() if k not in drop} | extra


def run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The installed executable with its stdio on pipes (no terminal)."""
    return subprocess.run(
        [str(RPDSTORE), *map(str, args)],
        capture_output=True,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=cwd,
        env=clean_env(COLUMNS="120"),
        timeout=60,
        check=False,
    )


@dataclass(frozen=True)
class TtyRun:
    code: int
    raw: str  # everything the terminal received, escape sequences included

    @property
    def text(self) -> str:
        return plain(self.raw)


def run_in_pty(*args: str | Path, cwd: Path) -> TtyRun:
    """The installed executable with stdin, stdout and stderr on one pseudo-terminal."""
    master, slave = os.openpty()
    try:
        proc = subprocess.Popen(
            [str(RPDSTORE), *map(str, args)],
            stdin=slave,
            stdout=slave,
            stderr=slave,
            cwd=cwd,
            env=clean_env(COLUMNS="120", LINES="40", TERM="xterm-256color"),
            start_new_session=True,
        )
    finally:
        os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if not ready:
                if proc.poll() is not None:
                    break
                continue
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every slave end is closed, the child is done
                break
            if not data:
                break
            chunks.append(data)
        else:
            proc.kill()
            pytest.fail(f"rpdstore {args} did not finish under a terminal")
        code = proc.wait(timeout=30)
    finally:
        os.close(master)
    return TtyRun(code, b"".join(chunks).decode("utf-8", "replace"))


def small_fleet(folder: Path, files: int, robots_per_file: int = 2) -> list[Path]:
    """``files`` small files spread over nested folders, robots F<i>R<j>, in import order."""
    made = []
    for i in range(files):
        sub = folder / f"site{i % 3}" if i % 2 else folder
        made.append(
            rpd_file(
                sub / f"f{i:02d}.db",
                [f"F{i:02d}R{j}" for j in range(robots_per_file)],
                params={f"F{i:02d}R0": [("wheels", str(i)), ("robot_description", f"file {i}")]},
            )
        )
    return list(expand([folder]))


# -- which files: folders, hidden files, --glob, files named directly ------------------


def test_expand_walks_folders_recursively_in_sorted_order_skipping_hidden(
    tmp_path: Path,
) -> None:
    fleet = tmp_path / "fleet"
    # Created out of order, so a directory listing's order is not the sorted one.
    for rel in (
        "z.db",
        "m/b.db",
        "notes.txt",
        "b/c.db",
        "a.db",
        "m/a.xml",
        "m/deep/er/x.db",
        ".hidden.db",
        ".git/objects.db",
        "m/.cache/y.db",
    ):
        (fleet / rel).parent.mkdir(parents=True, exist_ok=True)
        (fleet / rel).write_text("x")
    got = [p.relative_to(fleet).as_posix() for p in expand([fleet])]
    # Each folder: its files sorted, then its sub-folders sorted, depth first.
    assert got == ["a.db", "notes.txt", "z.db", "b/c.db", "m/a.xml", "m/b.db", "m/deep/er/x.db"]
    got = [p.relative_to(fleet).as_posix() for p in expand([fleet], "*.db")]
    assert got == ["a.db", "z.db", "b/c.db", "m/b.db", "m/deep/er/x.db"]
    # Files named directly are always taken, whatever the pattern or a leading '.'.
    named = [fleet / "notes.txt", fleet / ".hidden.db", fleet / "missing.db"]
    assert list(expand(named, "*.db")) == named
    assert list(expand([fleet / "m"], "*.xml")) == [fleet / "m" / "a.xml"]


def test_cli_glob_filters_folders_and_named_files_are_always_imported(
    tmp_path: Path, store_url: str
) -> None:
    db = store_url
    fleet = tmp_path / "fleet"
    a = wheels_file(fleet / "a.db", ["A"])
    c = wheels_file(fleet / "sub" / "deeper" / "c.db", ["C"])
    b = wheels_file(fleet / "sub" / "b.db", ["B"])
    wheels_file(fleet / "sub" / "skip.xml", ["NotMatched"])
    wheels_file(fleet / ".hidden.db", ["Hidden"])
    wheels_file(fleet / ".trash" / "old.db", ["Trashed"])
    named_xml = wheels_file(tmp_path / "named.xml", ["NamedXml"])
    named_hidden = wheels_file(tmp_path / ".named_hidden.db", ["NamedHidden"])
    result = invoke("--db", db, "import", fleet, named_xml, named_hidden, "--glob", "*.db")
    out = ok(result)
    assert result.stderr == ""
    assert [line.split(":")[0] for line in file_lines(out)] == [
        str(a),
        str(b),
        str(c),
        str(named_xml),
        str(named_hidden),
    ]
    rows = summary_rows(out)
    assert rows["imported"] == [5, 5, 10]
    with rpdstore.open_store(db) as store:
        assert store.robots() == ["A", "B", "C", "NamedXml", "NamedHidden"]


def test_a_folder_with_no_matching_file_is_a_one_line_error(
    tmp_path: Path, store_url: str, backend: str
) -> None:
    db = store_url
    fleet = tmp_path / "fleet"
    wheels_file(fleet / "readme.xml", ["A"])
    wheels_file(fleet / ".hidden.db", ["B"])
    wheels_file(fleet / ".cache" / "c.db", ["C"])
    line = one_error(invoke("--db", db, "import", fleet, "--glob", "*.db"))
    assert str(fleet) in line and "'*.db'" in line
    empty = tmp_path / "empty"
    empty.mkdir()
    line = one_error(invoke("--db", db, "import", empty))
    assert str(empty) in line and "no files" in line
    if backend != "sqlite" or Path(db).exists():  # (a PostgreSQL store is always there)
        assert sql(db, "SELECT count(*) FROM robot") == [(0,)]
    with rpdstore.open_store(db) as store, pytest.raises(InputError, match="no files to import"):
        store.import_paths([fleet], pattern="*.db")


def test_unknown_on_conflict_is_a_usage_error(tmp_path: Path, store_url: str) -> None:
    f = wheels_file(tmp_path / "a.db", ["A"])
    # A choice Typer checks: its usage error (exit 2) names the value and the choices.
    line = usage_error(invoke("--db", store_url, "import", f, "--on-conflict", "merge"))
    assert "'merge' is not one of 'error', 'skip', 'replace'" in line


# -- each file its own transaction -----------------------------------------------------


def test_a_failing_file_leaves_the_store_as_before_it_and_the_rest_go_on(
    tmp_path: Path, store_url: str, new_store: NewStore
) -> None:
    db = store_url
    src = tmp_path / "in"
    files = [
        rpd_file(
            src / "01_first.db",
            ["A", "B"],
            selected="A",
            params={"A": [("wheels", "4")], "B": [("wheels", "3")]},
            settings={"A": {("HAD_GPS", "0"): GPS}},
        ),
        bad_xml(src / "02_bad_xml.db"),
        # Conflicts on A (from 01): its new robot C must not be written either.
        wheels_file(src / "03_conflict.db", ["C", "A"], wheels="99"),
        wheels_file(src / "04_second.db", ["C", "D"], wheels="6"),
        src / "05_truncated.bin",
        wheels_file(src / "06_third.db", ["E"], wheels="8"),
    ]
    shutil.copy(TRUNCATED, files[4])
    after: list[tuple[tuple[str, dict[str, int]], list[tuple[Any, ...]]]] = []

    def progress(outcome: ImportSummary | Failure) -> None:
        after.append((snapshot(db), source_rows(db)))

    with rpdstore.open_store(db) as store:
        result = store.import_paths([src], progress=progress)
        assert [r.path for r in result.results] == [str(f) for f in files]
        kinds = ["ok" if isinstance(r, ImportSummary) else "failed" for r in result.results]
        assert kinds == ["ok", "failed", "failed", "ok", "failed", "ok"]
        # After each failing file, the store is exactly as it was before that file.
        assert after[1] == after[0]
        assert after[2] == after[1]
        assert after[4] == after[3]
        assert after[3] != after[2] and after[5] != after[4]
        for failure in result.failed:
            assert failure.path in failure.error and "\n" not in failure.error
        assert "Unknown character entity" in result.failed[0].error
        assert "'A'" in result.failed[1].error and str(files[0].resolve()) in result.failed[1].error
        assert store.robots() == ["A", "B", "C", "D", "E"]
        assert store.robot_name() == "A"
        assert store.get_param("wheels", "A") == "4"  # not 03's 99
        assert store.get_param("wheels", "C") == "6"
        assert store.settings_for_module("HAD_GPS", "0", "A") == GPS
    assert [Path(r[1]).name for r in source_rows(db)] == [
        "01_first.db",
        "04_second.db",
        "06_third.db",
    ]
    # The same store as importing only the good files.
    ref = new_store("ref")
    with rpdstore.open_store(ref) as store:
        assert not store.import_paths([files[0], files[3], files[5]]).failed
    assert snapshot(ref) == snapshot(db)


def test_a_file_failing_after_its_first_write_is_rolled_back_whole(
    tmp_path: Path, store_url: str
) -> None:
    # 02 replaces the verbatim table 'B:global_params' (a delete inside its
    # transaction) and only then is refused for its malformed selected_RPD: the
    # delete must be undone, and 03 still imported.
    db = store_url
    first = rpd_file(
        tmp_path / "01.db",
        ["A"],
        selected="A",
        params={"A": [("wheels", "4")]},
        extra=[LegacyTable("B:global_params", ("param", "value"), (("wheels", "9"),))],
    )
    second = rpd_file(
        tmp_path / "02.db",
        ["B"],
        params={"B": [("wheels", "5")]},
        extra=[LegacyTable("selected_RPD", ("selected_robot", "x"), (("B", "y"),))],
    )
    third = wheels_file(tmp_path / "03.db", ["C"])
    after: list[tuple[str, dict[str, int]]] = []
    with rpdstore.open_store(db) as store:
        result = store.import_paths(
            [first, second, third],
            on_conflict="replace",
            progress=lambda _o: after.append(snapshot(db)),
        )
        assert [type(r) for r in result.results] == [ImportSummary, Failure, ImportSummary]
        assert "selected_RPD" in result.failed[0].error
        assert store.robots() == ["A", "C"]
    assert after[1] == after[0]
    assert sql(db, "SELECT name, CAST(records AS TEXT) FROM opaque_table") == [
        ("B:global_params", '[["wheels", "9"]]')
    ]


def test_cli_failures_exit_1_and_the_summary_counts_every_outcome(
    tmp_path: Path, store_url: str, new_store: NewStore
) -> None:
    db = store_url
    old = wheels_file(tmp_path / "old.db", ["Old"])
    ok(invoke("--db", db, "import", old))
    a = rpd_file(
        tmp_path / "a.db",
        ["A", "B"],
        selected="A",
        params={"A": [("wheels", "4")], "B": [("wheels", "3")]},
        settings={"A": {("HAD_GPS", "0"): GPS}},
    )  # RPD_list, selected_RPD, 2 x global_params, 1 settings: 5 tables
    all_skipped = wheels_file(tmp_path / "all_skipped.db", ["A", "Old"])
    bad = bad_xml(tmp_path / "bad.db")
    partly = wheels_file(tmp_path / "partly.db", ["C", "B", "D"])  # B skipped: 3 tables
    missing = tmp_path / "missing.db"
    paths = [old, a, all_skipped, bad, partly, missing]
    result = invoke("--db", db, "import", *paths, "--on-conflict", "skip")
    no_bug(result)
    assert result.exit_code == 1
    errors = result.stderr.splitlines()
    assert len(errors) == 2 and all(e.startswith("error: ") for e in errors), errors
    assert str(bad) in errors[0] and str(missing) in errors[1]
    lines = file_lines(result.stdout)
    assert lines == [
        f"{old}: unchanged since it was last imported",
        f"{a}: imported xml: 2 robots, 5 tables, 0 warnings",
        f"{all_skipped}: skipped xml: 0 robots, 2 skipped (already in the store), 0 tables, "
        "0 warnings",
        f"{partly}: imported xml: 2 robots, 1 skipped (already in the store), 3 tables, 0 warnings",
    ]
    rows = summary_rows(result.stdout)
    assert rows["imported"] == [2, 4, 8]
    assert rows["unchanged"][0] == 1
    assert rows["skipped"][0] == 1
    assert rows["failed"] == [2, 0, 0]
    # The failures left nothing behind: the same store as the good files alone.
    ref = new_store("ref")
    ok(invoke("--db", ref, "import", old, a, all_skipped, partly, "--on-conflict", "skip"))
    assert snapshot(ref) == snapshot(db)


# -- a robot in two files of one run ---------------------------------------------------


@pytest.fixture
def two_files(tmp_path: Path) -> tuple[Path, Path, Path]:
    """first.db and second.db both bring robot R (and second also S); only_r.db only R."""
    first = rpd_file(
        tmp_path / "fleet" / "1_first.db",
        ["R", "P"],
        selected="R",
        params={"P": [("wheels", "2")], "R": [("wheels", "4"), ("robot_description", "old R")]},
        settings={"R": {("HAD_GPS", "0"): GPS}},
    )
    second = rpd_file(
        tmp_path / "fleet" / "2_second.db",
        ["S", "R"],
        params={"S": [("wheels", "5")], "R": [("wheels", "6")]},
        settings={"R": {("HAD_CAMERA", "0"): "[camera]\nid = 1"}},
    )
    only_r = wheels_file(tmp_path / "fleet" / "3_only_r.db", ["R"], wheels="7")
    return first, second, only_r


def test_a_robot_in_two_files_is_an_error_naming_it_and_both_files(
    tmp_path: Path, two_files: tuple[Path, Path, Path], store_url: str
) -> None:
    db = store_url
    first, second, _only_r = two_files
    rel_first, rel_second = first.relative_to(tmp_path), second.relative_to(tmp_path)
    result = invoke("--db", db, "import", rel_first, rel_second)
    line = one_error(result)
    assert "'R'" in line
    assert str(rel_second) in line and str(first.resolve()) in line
    assert "--on-conflict" in line
    assert file_lines(result.stdout) == [
        f"{rel_first}: imported xml: 2 robots, 5 tables, 0 warnings"
    ]
    assert summary_rows(result.stdout)["failed"] == [1, 0, 0]
    with rpdstore.open_store(db) as store:
        assert store.robots() == ["R", "P"]  # no S: the second file wrote nothing
        assert store.get_param("wheels", "R") == "4"
    assert sources_of(db, second) == 0


def test_skip_keeps_the_first_files_robot_and_imports_the_others(
    tmp_path: Path, two_files: tuple[Path, Path, Path], store_url: str
) -> None:
    db = store_url
    first, second, only_r = two_files
    result = invoke("--db", db, "import", tmp_path / "fleet", "--on-conflict", "skip")
    out = ok(result)
    assert file_lines(out) == [
        f"{first}: imported xml: 2 robots, 5 tables, 0 warnings",
        f"{second}: imported xml: 1 robot, 1 skipped (already in the store), 2 tables, 0 warnings",
        f"{only_r}: skipped xml: 0 robots, 1 skipped (already in the store), 0 tables, 0 warnings",
    ]
    rows = summary_rows(out)
    assert rows["imported"] == [2, 3, 7] and rows["skipped"][0] == 1
    with rpdstore.open_store(db) as store:
        assert store.robots() == ["R", "P", "S"]
        assert store.robot_name() == "R"
        assert store.get_param("wheels", "R") == "4"
        assert store.get_param("robot_description", "R") == "old R"
        assert store.settings_for_module("HAD_GPS", "0", "R") == GPS
        with pytest.raises(NotFoundError, match="HAD_CAMERA"):
            store.aliases("HAD_CAMERA", "R")  # the second file's R is not merged in
        assert store.get_param("wheels", "S") == "5"
    # A file whose every robot was skipped wrote nothing, not even its source_file row.
    assert sources_of(db, first) == 1 and sources_of(db, second) == 1
    assert sources_of(db, only_r) == 0
    robots_by_source = sql(
        db,
        "SELECT robot.name, source_file.path FROM robot "
        "JOIN source_file ON source_file.id = robot.source_file_id ORDER BY robot.position",
    )
    assert robots_by_source == [
        ("R", str(first.resolve())),
        ("P", str(first.resolve())),
        ("S", str(second.resolve())),
    ]


def test_replace_takes_the_second_files_robot_whole(
    tmp_path: Path, two_files: tuple[Path, Path, Path], store_url: str, new_store: NewStore
) -> None:
    db = store_url
    first, second, _only_r = two_files
    out = ok(invoke("--db", db, "import", first, second, "--on-conflict", "replace"))
    assert file_lines(out)[1] == (
        f"{second}: imported xml: 2 robots (1 replaced), 4 tables, 0 warnings"
    )
    with rpdstore.open_store(db) as store:
        assert store.robots() == ["R", "P", "S"]  # R keeps its place
        assert store.robot_name() == "R"  # and stays selected
        assert store.get_param("wheels", "R") == "6"
        assert store.settings_for_module("HAD_CAMERA", "0", "R") == "[camera]\nid = 1"
        # Whole: nothing of the first file's R survives.
        with pytest.raises(NotFoundError):
            store.get_param("robot_description", "R")
        with pytest.raises(NotFoundError):
            store.settings_for_module("HAD_GPS", "0", "R")
        assert store.get_param("wheels", "P") == "2"  # the first file's other robot stays
    assert sql(
        db,
        "SELECT source_file.path FROM robot JOIN source_file "
        "ON source_file.id = robot.source_file_id WHERE robot.name = 'R'",
    ) == [(str(second.resolve()),)]
    # --replace is the same as --on-conflict replace.
    db2 = new_store("s2")
    ok(invoke("--db", db2, "import", first, second, "--replace"))
    assert snapshot(db2) == snapshot(db)


def test_replacing_the_newest_robot_alongside_a_new_one(tmp_path: Path, store_url: str) -> None:
    # R is the store's newest robot (highest id and position); the next file
    # replaces it and brings a new robot S.  S must get an id and a place of its own.
    db = store_url
    first = wheels_file(tmp_path / "1.db", ["P", "R"], wheels="4")
    second = wheels_file(tmp_path / "2.db", ["S", "R"], wheels="6")
    third = wheels_file(tmp_path / "3.db", ["T"])
    result = invoke("--db", db, "import", first, second, third, "--on-conflict", "replace")
    no_bug(result)  # not an IntegrityError out of the run, with its traceback
    assert result.exit_code == 0, result.stderr
    with rpdstore.open_store(db) as store:
        assert store.robots() == ["P", "R", "S", "T"]
        assert store.get_param("wheels", "R") == "6"
        assert store.get_param("wheels", "S") == "6"


def test_robots_of_a_bulk_run_each_keep_their_own_place(tmp_path: Path, store_url: str) -> None:
    # Fleets often arrive as one robot per file.  Each robot must get a distinct
    # position, or the store's robot order (robots, exports) rests on how the
    # database happens to break ties (on PostgreSQL: any order).
    db = store_url
    for i, name in enumerate("ZAMB"):
        wheels_file(tmp_path / "in" / f"{i}_{name}.db", [name])
    with rpdstore.open_store(db) as store:
        assert not store.import_paths([tmp_path / "in"]).failed
        assert store.robots() == ["Z", "A", "M", "B"]
    rows = sql(db, "SELECT name, position FROM robot ORDER BY id")
    positions = [pos for _name, pos in rows]
    assert len(set(positions)) == len(rows), rows
    assert [name for name, _pos in sorted(rows, key=lambda r: r[1])] == ["Z", "A", "M", "B"]


# -- re-runs: unchanged, one file changed, --force -------------------------------------


def test_rerunning_an_unchanged_bulk_import_writes_nothing_and_is_fast(
    tmp_path: Path, store_url: str
) -> None:
    db = store_url
    fleet = tmp_path / "fleet"
    files = small_fleet(fleet, 60, robots_per_file=3)
    ok(invoke("--db", db, "import", fleet))
    before, sources = snapshot(db), source_rows(db)
    assert sql(db, "SELECT count(*) FROM source_file") == [(60,)]

    out = ok(invoke("--db", db, "import", fleet))
    assert file_lines(out) == [f"{f}: unchanged since it was last imported" for f in files]
    rows = summary_rows(out)
    assert rows["unchanged"][0] == 60
    assert rows["imported"] == [0, 0, 0] and rows["failed"] == [0, 0, 0]
    assert snapshot(db) == before and source_rows(db) == sources

    with rpdstore.open_store(db) as store:
        t0 = time.perf_counter()
        result = store.import_paths([fleet])
        elapsed = time.perf_counter() - t0
    assert {r.status for r in result.results if isinstance(r, ImportSummary)} == {"unchanged"}
    assert len(result.results) == 60 and not result.failed
    assert elapsed < 1.0, f"an unchanged re-run of 60 files took {elapsed:.2f} s"
    assert snapshot(db) == before and source_rows(db) == sources

    # The same files named another way (relative, through '..') are still unchanged.
    out = ok(invoke("--db", db, "import", "fleet/../fleet/site1", files[0].relative_to(tmp_path)))
    assert summary_rows(out)["unchanged"][0] == 1 + sum(f.parent.name == "site1" for f in files)
    assert snapshot(db) == before and source_rows(db) == sources


def test_changing_one_file_reimports_only_that_file(tmp_path: Path, store_url: str) -> None:
    db = store_url
    fleet = tmp_path / "fleet"
    files = small_fleet(fleet, 12)
    ok(invoke("--db", db, "import", fleet))
    changed = files[5]
    name = changed.stem.upper()  # f05 -> F05
    rpd_file(changed, [f"{name}R0", f"{name}R1"], params={f"{name}R0": [("wheels", "42")]})
    out = ok(invoke("--db", db, "import", fleet, "--on-conflict", "replace"))
    expected = [f"{f}: unchanged since it was last imported" for f in files]
    expected[5] = f"{changed}: imported xml: 2 robots (2 replaced), 2 tables, 0 warnings"
    assert file_lines(out) == expected
    rows = summary_rows(out)
    assert rows["imported"] == [1, 2, 2] and rows["unchanged"][0] == 11
    assert sql(db, "SELECT count(*) FROM source_file") == [(13,)]
    assert sources_of(db, changed) == 2
    with rpdstore.open_store(db) as store:
        assert store.get_param("wheels", f"{name}R0") == "42"
        with pytest.raises(NotFoundError):
            store.get_param("robot_description", f"{name}R0")  # replaced whole
        assert store.get_param("wheels", "F04R0") == "4"
        assert len(store.robots()) == 24
    # And once more: now that file is unchanged too.
    out = ok(invoke("--db", db, "import", fleet, "--on-conflict", "replace"))
    assert summary_rows(out)["unchanged"][0] == 12


def test_force_rereads_unchanged_files(tmp_path: Path, store_url: str) -> None:
    db = store_url
    fleet = tmp_path / "fleet"
    files = small_fleet(fleet, 8)
    ok(invoke("--db", db, "import", fleet))
    before, _counts = snapshot(db)
    out = ok(invoke("--db", db, "import", fleet, "--force", "--on-conflict", "replace"))
    assert file_lines(out) == [
        f"{f}: imported xml: 2 robots (2 replaced), 2 tables, 0 warnings" for f in files
    ]
    assert summary_rows(out)["imported"] == [8, 16, 16]
    assert sql(db, "SELECT count(*) FROM source_file") == [(16,)]
    assert snapshot(db)[0] == before  # the same content, read again
    # Forced with the default policy, each file meets its own robots: a conflict.
    result = invoke("--db", db, "import", fleet, "--force")
    assert result.exit_code == 1
    assert len(result.stderr.splitlines()) == 8
    assert summary_rows(result.stdout)["failed"][0] == 8


# -- how a run reports -----------------------------------------------------------------


def test_quiet_prints_only_error_lines(tmp_path: Path, store_url: str) -> None:
    db = store_url
    a = wheels_file(tmp_path / "in" / "a.db", ["A"])
    warned = tmp_path / "in" / "b_warned.db"
    shutil.copy(EXTRA_TABLES, warned)
    bad = bad_xml(tmp_path / "in" / "c_bad.db")
    conflict = wheels_file(tmp_path / "in" / "d_conflict.db", ["A"])
    e = wheels_file(tmp_path / "in" / "e.db", ["E"])
    result = invoke("--db", db, "import", tmp_path / "in", "--quiet")
    no_bug(result)
    assert result.exit_code == 1
    assert result.stdout == ""
    errors = result.stderr.splitlines()
    assert len(errors) == 2 and all(line.startswith("error: ") for line in errors), errors
    assert str(bad) in errors[0] and str(conflict) in errors[1]
    with rpdstore.open_store(db) as store:
        assert store.robots()[0] == "A" and store.robots()[-1] == "E"
    assert sources_of(db, a) == sources_of(db, warned) == sources_of(db, e) == 1
    # A quiet run that goes well prints nothing at all; -q is the same.
    bad.unlink()
    result = invoke("--db", db, "import", tmp_path / "in", "-q", "--on-conflict", "skip")
    assert ok(result) == "" and result.stderr == ""


def test_without_a_terminal_one_plain_line_per_file_and_no_progress_bar(
    tmp_path: Path, store_url: str
) -> None:
    fleet = tmp_path / "fleet"
    files = small_fleet(fleet, 20)
    bad = bad_xml(fleet / "site9" / "zz_bad.db")
    done = run("--db", store_url, "import", fleet, cwd=tmp_path)
    assert done.returncode == 1, done.stderr
    assert "\x1b" not in done.stderr and "\x1b" not in done.stdout
    assert "\r" not in done.stderr
    assert done.stderr.splitlines() == [
        line for line in done.stderr.splitlines() if line.startswith("error: ")
    ]
    assert len(done.stderr.splitlines()) == 1 and str(bad) in done.stderr
    assert file_lines(done.stdout) == [
        f"{f}: imported xml: 2 robots, 2 tables, 0 warnings" for f in files
    ]
    rows = summary_rows(done.stdout)
    assert rows["imported"] == [20, 40, 40] and rows["failed"] == [1, 0, 0]
    assert done.stdout.rstrip("\n").splitlines()[-1].startswith("└")


@pytest.fixture(scope="module")
def tty_fleet(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, TtyRun]:
    """A folder of 20 small files imported by the real CLI under a pseudo-terminal."""
    root = tmp_path_factory.mktemp("tty")
    small_fleet(root / "fleet", 20)
    return root, run_in_pty("--db", root / "s.sqlite", "import", root / "fleet", cwd=root)


def test_on_a_terminal_a_progress_bar_then_the_summary(tty_fleet: tuple[Path, TtyRun]) -> None:
    root, done = tty_fleet
    assert done.code == 0, done.text
    assert "Traceback" not in done.text
    assert "\x1b[" in done.raw  # drawn live, not printed line by line
    text = done.text
    assert "robots" in text and "files" in text
    assert "40 robots" in text  # the robot count reached the end
    assert "kB" in text  # bytes
    assert "imported xml:" not in text  # the bar replaces the per-file lines
    lines = [line for line in text.splitlines() if line.strip()]
    assert lines[-1].startswith("└") and lines[-1].endswith("┘")
    assert any(line.startswith("┏") for line in lines[-10:])
    rows = summary_rows("\n".join(lines[-10:]))
    assert rows["imported"] == [20, 40, 40]
    assert rows["failed"] == [0, 0, 0]
    with rpdstore.open_store(root / "s.sqlite") as store:
        assert len(store.robots()) == 40


def test_on_a_terminal_the_progress_bar_counts_files(tty_fleet: tuple[Path, TtyRun]) -> None:
    _root, done = tty_fleet
    # The issue asks for files, bytes, robots, rate and ETA.  '20/20 files' is
    # the file count; a byte count before the word 'files' would mislead.
    counts = re.findall(r"(\d+)/(\d+) files", done.text)
    assert counts, done.text
    assert counts[-1] == ("20", "20"), f"the bar's file count reads {counts[-1]}"


def _fleet_with_a_bad_file(tmp_path: Path) -> tuple[Path, str]:
    """fleet/{a,b,c}.db, b failing; and the error line the CLI prints for b."""
    fleet = tmp_path / "fleet"
    wheels_file(fleet / "a.db", ["A"])
    bad = bad_xml(fleet / "b.db")
    wheels_file(fleet / "c.db", ["C"])
    with rpdstore.open_store(tmp_path / "ref.sqlite") as store:
        error = store.import_paths([bad]).failed[0].error
    assert len(error) > 120  # longer than the terminal is wide
    return fleet, f"error: {error}"


def test_on_a_terminal_an_error_is_one_whole_line(tmp_path: Path) -> None:
    fleet, expected = _fleet_with_a_bad_file(tmp_path)
    done = run_in_pty("--db", tmp_path / "s.sqlite", "import", fleet, cwd=tmp_path)
    assert done.code == 1, done.text
    assert summary_rows(done.text)["failed"] == [1, 0, 0]
    errors = [line for line in done.text.splitlines() if "error: " in line]
    assert len(errors) == 1
    # One line, as off a terminal and with --quiet: the terminal may fold it for
    # display, but the program must not break it into two lines.
    assert errors[0] == expected, done.raw


def test_on_a_terminal_quiet_prints_only_the_error_line(tmp_path: Path) -> None:
    fleet, expected = _fleet_with_a_bad_file(tmp_path)
    done = run_in_pty("--db", tmp_path / "s.sqlite", "import", fleet, "--quiet", cwd=tmp_path)
    assert done.code == 1
    # Nothing but the one error line: no bar, no per-file lines, no summary.
    assert "\x1b" not in done.raw
    assert [line for line in done.text.splitlines() if line.strip()] == [expected]
    with rpdstore.open_store(tmp_path / "s.sqlite") as store:
        assert store.robots() == ["A", "C"]
    done = run_in_pty(
        "--db", tmp_path / "s.sqlite", "import", fleet / "a.db", fleet / "c.db", "-q", cwd=tmp_path
    )
    assert done.code == 0 and done.raw == ""


# -- the Python API --------------------------------------------------------------------


def test_import_paths_reports_one_outcome_per_file_in_order(tmp_path: Path, store_url: str) -> None:
    db = store_url
    fleet = tmp_path / "fleet"
    small_fleet(fleet, 6)
    bad_xml(fleet / "site1" / "bad.db")
    named = wheels_file(tmp_path / "named.xml", ["Named"])
    expected = [*expand([fleet], "*.db"), named]
    seen: list[ImportSummary | Failure] = []
    with rpdstore.open_store(db) as store:
        result = store.import_paths([fleet, named], pattern="*.db", progress=seen.append)
        assert isinstance(result, BulkResult)
        assert len(seen) == len(expected) == 8
        assert seen == result.results
        assert all(a is b for a, b in zip(seen, result.results, strict=True))
        assert [o.path for o in seen] == [str(p) for p in expected]
        failures = [o for o in seen if isinstance(o, Failure)]
        assert failures == result.failed and len(failures) == 1
        assert failures[0].path == str(fleet / "site1" / "bad.db")
        assert failures[0].size == (fleet / "site1" / "bad.db").stat().st_size
        summaries = [o for o in seen if isinstance(o, ImportSummary)]
        assert {s.status for s in summaries} == {"imported"}
        assert all(s.size == Path(s.path).stat().st_size for s in summaries)
        assert result.totals() == {
            "imported": (7, 13, 14),
            "unchanged": (0, 0, 0),
            "skipped": (0, 0, 0),
            "failed": (1, 0, 0),
        }

        seen.clear()
        again = store.import_paths([fleet, named], pattern="*.db", progress=seen.append)
        assert [o.path for o in seen] == [str(p) for p in expected]
        assert seen == again.results
        assert [o.status for o in seen if isinstance(o, ImportSummary)] == ["unchanged"] * 7
        assert again.totals()["unchanged"][0] == 7 and again.totals()["failed"][0] == 1


def test_a_second_reader_process_gives_the_same_results_as_one(
    tmp_path: Path, new_store: Callable[[str], str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # From PARALLEL_FROM files on, another process parses ahead of the writer;
    # failures, conflicts between files and order must come out exactly as when
    # one process does everything.
    fleet = tmp_path / "fleet"
    files = small_fleet(fleet, rpdstore.bulk.PARALLEL_FROM + 4)
    files[5].write_text("<CSimpleDatabase-MRPT-Object><table name=")  # broken
    rpd_file(files[9], ["F02R0", "F09R1"])  # F02R0 is also in file 2: a conflict
    stores: dict[str, Any] = {}
    for label, threshold in (("parallel", rpdstore.bulk.PARALLEL_FROM), ("serial", 10**9)):
        monkeypatch.setattr(rpdstore.bulk, "PARALLEL_FROM", threshold)
        url = new_store(label)
        with rpdstore.open_store(url) as store:
            result = store.import_paths([fleet])
        outcomes = [
            (r.path, "failed" if isinstance(r, Failure) else r.status, getattr(r, "error", ""))
            for r in result.results
        ]
        stores[label] = (outcomes, snapshot(url))
    assert stores["parallel"] == stores["serial"]
    outcomes, _snap = stores["parallel"]
    assert [p for p, _s, _e in outcomes] == [str(f) for f in files]
    failed = {p: e for p, s, e in outcomes if s == "failed"}
    assert set(failed) == {str(files[5]), str(files[9])}
    assert "F02R0" in failed[str(files[9])]


def test_a_script_without_a_main_guard_runs_once(tmp_path: Path) -> None:
    # The reader process must not re-run the caller's script (multiprocessing's
    # spawn would, and fail, for a script with no `if __name__ == "__main__"`).
    fleet = tmp_path / "fleet"
    small_fleet(fleet, rpdstore.bulk.PARALLEL_FROM + 1)
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import rpdstore\n"
        "print('script ran')\n"
        f"with rpdstore.open_store({str(tmp_path / 's.sqlite')!r}) as store:\n"
        f"    result = store.import_paths([{str(fleet)!r}])\n"
        "print(len(result.results), len(result.failed))\n"
    )
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["script ran", f"{rpdstore.bulk.PARALLEL_FROM + 1} 0"]
