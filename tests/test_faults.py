"""Faults the store must survive whole: SIGKILL at any moment, a full disk, an unwritable target.

The kills (tests/faultkit.py) are a small campaign of the one
benchmarks/fault_campaign.py runs at big counts: 20 kills per command, at delays
drawn from a fixed seed over the command's window, each reported with its seed,
index and delay so a failure can be replayed.

A full disk is a file-size limit (``RLIMIT_FSIZE``, SIGXFSZ ignored so the write
fails with EFBIG instead of killing): it works on any Linux, without mounting
anything.  The process running the tests is often root, whom permissions do not
stop, so an unwritable target is one no permission makes writable: a path whose
folder is a file, or a folder where the file should go.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest
from faultkit import STORE, Campaign, Report, all_files, fleet, scenarios, store_dump
from helpers import RPDSTORE, rpd_file

from rpdstore import open_store

SEED = 20261217
KILLS = 20
ROBOTS = 10

SCENARIOS = scenarios(ROBOTS)


def describe(report: Report) -> str:
    lines = [
        f"{report.scenario}: seed {report.seed}, window {report.window:.3f} s, "
        f"outcomes {dict(report.outcomes)}"
    ]
    for k in report.violations:
        lines.append(
            f"  kill {k.index} at {k.fraction:.4f} of the window ({k.delay:.3f} s): {k.violation}"
        )
    return "\n".join(lines)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_a_kill_at_any_moment_leaves_the_old_or_the_new_state(tmp_path: Path, name: str) -> None:
    campaign = Campaign(SCENARIOS[name], tmp_path)
    report = campaign.campaign(KILLS, SEED)
    assert len(report.kills) == KILLS
    assert not report.violations, describe(report)


# -- a full disk ----------------------------------------------------------------------


def limited(limit: int) -> Callable[[], None]:
    """A preexec_fn: files may grow to ``limit`` bytes; past it write() fails with EFBIG."""

    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def rpdstore(cwd: Path, *argv: str, limit: int | None = None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    return subprocess.run(
        [str(RPDSTORE), "--db", STORE, *argv],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        preexec_fn=None if limit is None else limited(limit),
        timeout=120,
    )


def one_line_error(done: subprocess.CompletedProcess[str]) -> str:
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 1, (done.returncode, done.stdout, done.stderr)
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


def bulky(path: Path, robots: int, tag: str) -> Path:
    """Values of '<' each written as '&lt;': the XML is ~4x what the store holds."""
    names = [f"{tag}{i:02d}" for i in range(robots)]
    return rpd_file(path, names, params={r: [("big", "<" * 4000), ("small", "old")] for r in names})


def test_a_full_disk_during_an_import_is_one_line_and_changes_nothing(tmp_path: Path) -> None:
    with open_store(tmp_path / STORE) as store:  # setup in-process: one process less
        store.import_file(fleet(tmp_path / "a.db", 5, "A"))
    bulky(tmp_path / "b.db", 40, "B")  # ~160 KB more in the store
    before = store_dump(tmp_path / STORE)
    size = (tmp_path / STORE).stat().st_size
    # Room for less than the import's own write (its ~160 KB go to the WAL first): with
    # 64 KB and the 5 tables of schema 0004 (the store 40 KB larger), the WAL fitted,
    # the commit went through, and only the checkpoint after it hit the limit.
    done = rpdstore(tmp_path, "import", "b.db", limit=size + 16 * 1024)
    line = one_line_error(done)
    assert "b.db" in line or STORE in line, line
    assert store_dump(tmp_path / STORE) == before
    with open_store(tmp_path / STORE) as store:  # room again: it goes in
        store.import_file(tmp_path / "b.db")


def test_a_full_disk_after_an_import_committed_says_it_was_committed(tmp_path: Path) -> None:
    """Room for the import's write to the WAL but not for folding the WAL into the
    database file afterwards: the import is committed, and the error must say so (it
    said "nothing was written")."""
    with open_store(tmp_path / STORE) as store:
        store.import_file(fleet(tmp_path / "a.db", 5, "A"))
    bulky(tmp_path / "b.db", 40, "B")
    size = (tmp_path / STORE).stat().st_size
    done = rpdstore(tmp_path, "import", "b.db", limit=size + 64 * 1024)
    if done.returncode == 0:
        pytest.skip("the database file had room for the checkpoint on this machine")
    line = one_line_error(done)
    assert "the writes were committed" in line and "nothing was written" not in line, line
    with open_store(tmp_path / STORE) as store:  # committed: the robots are there
        assert {f"B{i:02d}" for i in range(40)} <= set(store.robots())


@pytest.mark.parametrize("per_robot", [False, True], ids=["file", "per-robot"])
def test_a_full_disk_during_an_export_is_one_line_and_keeps_the_old_files(
    tmp_path: Path, per_robot: bool
) -> None:
    target = ["--per-robot", "deploy"] if per_robot else ["out.db"]
    with open_store(tmp_path / STORE) as store:
        store.import_file(bulky(tmp_path / "a.db", 20, "A"))
        if per_robot:
            store.export_per_robot(tmp_path / "deploy")
        else:
            store.export_file(tmp_path / "out.db")
        # Every file changes; the last robot's grows past what the limit lets through.
        store.set_param("small", "new", all_robots=True)
        store.set_param("big", "<" * 400_000, robots=["A19"])
    before = store_dump(tmp_path / STORE)
    old = {p: (tmp_path / p).read_bytes() for p in all_files(tmp_path) if p != STORE}
    size = (tmp_path / STORE).stat().st_size
    # Room for the store's own files (reading it extends none), not for A19's 1.6 MB.
    line = one_line_error(rpdstore(tmp_path, "export", *target, limit=size + 256 * 1024))
    assert ("deploy" if per_robot else "out.db") in line, line
    assert store_dump(tmp_path / STORE) == before
    assert {p: (tmp_path / p).read_bytes() for p in all_files(tmp_path) if p != STORE} == old


# -- an unwritable target -------------------------------------------------------------


def exported(tmp_path: Path) -> tuple[object, dict[str, bytes]]:
    with open_store(tmp_path / STORE) as store:
        store.import_file(fleet(tmp_path / "a.db", 3, "A"))
    return store_dump(tmp_path / STORE), {
        p: (tmp_path / p).read_bytes() for p in all_files(tmp_path) if p != STORE
    }


def unchanged(tmp_path: Path, before: tuple[object, dict[str, bytes]]) -> None:
    assert store_dump(tmp_path / STORE) == before[0]
    assert {p: (tmp_path / p).read_bytes() for p in all_files(tmp_path) if p != STORE} == before[1]


@pytest.mark.parametrize("per_robot", [False, True], ids=["file", "per-robot"])
def test_a_target_under_a_file_is_one_line(tmp_path: Path, per_robot: bool) -> None:
    (tmp_path / "plain").write_text("not a folder\n")
    before = exported(tmp_path)
    target = ["--per-robot", "plain/deploy"] if per_robot else ["plain/out.db"]
    line = one_line_error(rpdstore(tmp_path, "export", *target))
    assert "plain" in line and "Errno" not in line, line
    unchanged(tmp_path, before)


def test_a_folder_where_the_file_should_go_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "out.db").mkdir()
    before = exported(tmp_path)
    line = one_line_error(rpdstore(tmp_path, "export", "out.db"))
    assert "out.db" in line and "directory" in line, line
    unchanged(tmp_path, before)


def test_a_file_where_the_deployment_folder_should_go_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "deploy").write_bytes(b"a file\n")
    before = exported(tmp_path)
    line = one_line_error(rpdstore(tmp_path, "export", "--per-robot", "deploy"))
    assert "deploy" in line and "not a folder" in line, line
    unchanged(tmp_path, before)


@pytest.mark.parametrize("per_robot", [False, True], ids=["file", "per-robot"])
def test_a_folder_without_write_permission_is_one_line(tmp_path: Path, per_robot: bool) -> None:
    before = exported(tmp_path)
    closed = tmp_path / "closed"
    closed.mkdir()
    (closed / "deploy").mkdir()
    os.chmod(closed / "deploy", 0o500)
    os.chmod(closed, 0o500)
    try:
        if os.access(closed, os.W_OK):
            pytest.skip("permissions are not enforced for this user (root)")
        target = ["--per-robot", "closed/deploy"] if per_robot else ["closed/out.db"]
        line = one_line_error(rpdstore(tmp_path, "export", *target))
        assert "closed" in line and "ermission denied" in line, line
        before[1].update({})  # closed/ holds nothing to compare
        assert store_dump(tmp_path / STORE) == before[0]
        assert all_files(closed) == set()
    finally:
        os.chmod(closed, 0o700)
        os.chmod(closed / "deploy", 0o700)
