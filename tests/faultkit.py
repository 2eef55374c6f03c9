"""SIGKILL campaigns: kill an rpdstore command at a random moment, then check what it left.

Shared by tests/test_faults.py (small counts, every CI run) and
benchmarks/fault_campaign.py (big counts, figures).

A *scenario* is a folder built once (a store, legacy files, earlier exports)
and one command to run in it.  Each kill copies the folder to the same working
path (sync links and exports record absolute paths), starts the command,
SIGKILLs it after a delay drawn from a seeded ``random.Random`` over the run's
window (a reference run's duration x 1.1), and checks:

* the store passes ``PRAGMA integrity_check`` and its canonical dump (every
  table, history included, rows sorted, the three timestamp columns left out)
  equals the dump before the command or the dump after a complete run;
* every output file holds the old bytes or the complete new bytes;
* after the command is run again to its end, the folder holds exactly the
  files a complete run leaves: no temporary file of the killed run survives.

Commands run as a fork of this (warm) interpreter calling the console script's
``main()`` with the command's argv (``launcher="fork"``): the same code as the
``rpdstore`` command minus the ~0.4 s interpreter start, so every kill lands in
the command's work and a test of 20 kills per command costs seconds, not a
minute.  ``launcher="exec"`` runs the installed ``rpdstore`` command itself.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from helpers import RPDSTORE, rpd_file

STORE = "store.sqlite"
#: Columns whose values are the clock's: left out of the canonical dump.
CLOCK_COLUMNS = frozenset({"created_at", "imported_at", "synced_at"})
#: What the commands import lazily: loaded before forking, so children start warm.
WARM_MODULES = (
    "rpdstore.store",
    "rpdstore.sync",
    "rpdstore.deploy",
    "rpdstore.pipeline",
    "sqlalchemy.dialects.sqlite.pysqlite",
    "rich.console",
    "rich.table",
)
WARM_COMMANDS = (("import",), ("export",), ("sync",), ("revert",), ("param", "set"), ("robots",))

Dump = tuple[tuple[str, tuple[tuple[object, ...], ...]], ...]
Files = dict[str, bytes]


def store_dump(db: Path) -> tuple[str, Dump]:
    """``PRAGMA integrity_check``'s answer and every table's rows, sorted.

    Opened read-write, as the next rpdstore command would: a hot journal or WAL
    of a killed writer is recovered first, which is what the store then holds.
    """
    conn = sqlite3.connect(db)
    try:
        check = "\n".join(str(r[0]) for r in conn.execute("PRAGMA integrity_check"))
        tables = [
            r[0]
            for r in conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' "
                "AND name NOT LIKE 'sqlite_%' ORDER BY name"
            )
        ]
        dump = []
        for t in tables:
            cols = [r[1] for r in conn.execute(f'PRAGMA table_info("{t}")')]
            kept = ", ".join(f'"{c}"' for c in cols if c not in CLOCK_COLUMNS)
            rows = conn.execute(f'SELECT {kept} FROM "{t}"').fetchall()
            dump.append((t, tuple(sorted(rows, key=repr))))
        return check, tuple(dump)
    finally:
        conn.close()


def all_files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*") if not p.is_dir()}


def read_outputs(folder: Path, outputs: tuple[str, ...]) -> Files:
    """The bytes of each output: a file, or every file in an output folder."""
    got: Files = {}
    for name in outputs:
        p = folder / name
        if p.is_dir():
            for f in sorted(p.iterdir()):
                got[str(f.relative_to(folder))] = f.read_bytes()
        elif p.exists():
            got[name] = p.read_bytes()
    return got


def warm_up() -> None:
    """Import what the commands will (the CLI builds its commands on first use)."""
    from typer.testing import CliRunner

    from rpdstore.cli import app

    for name in WARM_MODULES:
        importlib.import_module(name)
    for words in WARM_COMMANDS:
        CliRunner().invoke(app, [*words, "--help"])


def start(argv: list[str], cwd: Path, log: Path, launcher: str) -> int:
    """Start ``rpdstore ARGV`` in ``cwd``; its output goes to ``log``.  Returns the pid."""
    if launcher == "exec":
        env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [str(RPDSTORE), *argv], cwd=cwd, stdout=out, stderr=out, env=env
            )
        return proc.pid
    gc.freeze()  # the child's collection below then skips the parent's objects
    pid = os.fork()
    if pid:
        return pid
    code = 70
    try:  # the child: never returns into the caller (pytest)
        os.chdir(cwd)
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115 - lives until _exit
        sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115
        sys.argv = ["rpdstore", *argv]
        os.environ.pop("RPDSTORE_DB", None)
        from rpdstore.cli import main

        try:
            main()
            code = 0
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        gc.collect()  # closes the store's connections, as the end of a process does
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def wait(pid: int) -> int:
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


def run(argv: list[str], cwd: Path, log: Path, launcher: str) -> int:
    code = wait(start(argv, cwd, log, launcher))
    if code != 0:
        raise AssertionError(f"rpdstore {' '.join(argv)} exited {code}: {log.read_text()}")
    return code


@dataclass(frozen=True)
class Scenario:
    """A folder made by ``build`` (given the folder and a runner) and one command."""

    name: str
    argv: tuple[str, ...]
    outputs: tuple[str, ...]
    build: Callable[[Path, Callable[[list[str]], None]], None]


@dataclass
class Kill:
    index: int
    fraction: float  # where in the window (0..1.1 of a reference run)
    delay: float
    outcome: str  # finished, before, after, mixed
    violation: str | None
    rerun: str | None = None  # after a kill: converged, or how the rerun's state differs
    left: tuple[str, ...] = ()  # files the kill left that a complete run does not (temp, -wal)


@dataclass
class Report:
    scenario: str
    seed: int
    window: float
    kills: list[Kill] = field(default_factory=list)

    @property
    def outcomes(self) -> Counter[str]:
        return Counter(k.outcome for k in self.kills)

    @property
    def left_files(self) -> Counter[str]:
        """Kills that left each kind of file behind (before the rerun removed it)."""
        kinds: Counter[str] = Counter()
        for k in self.kills:
            kinds.update({_kind(name) for name in k.left})
        return kinds

    @property
    def diverged(self) -> list[Kill]:
        return [k for k in self.kills if k.rerun not in (None, "converged")]

    @property
    def violations(self) -> list[Kill]:
        return [k for k in self.kills if k.violation]


def _kind(name: str) -> str:
    base = Path(name).name
    if base.endswith(".tmp"):
        return "temp file"
    for suffix in ("-wal", "-shm", "-journal"):
        if base.endswith(suffix):
            return suffix
    return "other"


class Campaign:
    """Kills of one scenario's command, all in ``base``/work."""

    def __init__(self, scenario: Scenario, base: Path, launcher: str = "fork") -> None:
        self.scenario = scenario
        self.launcher = launcher
        if launcher == "fork":
            warm_up()
        self.template = base / "template"
        self.work = base / "work"
        self.log = base / "log.txt"
        self.template.mkdir(parents=True)
        self.work.mkdir()

        def runner(argv: list[str]) -> None:
            run(argv, self.work, self.log, launcher)

        scenario.build(self.work, runner)
        shutil.copytree(self.work, self.template, dirs_exist_ok=True)
        self.before = store_dump(self.work / STORE)[1]
        self.old = read_outputs(self.work, scenario.outputs)
        durations = []
        for _ in range(2):  # the window: the longer of two complete runs
            self._fresh()
            t0 = time.monotonic()
            run(list(scenario.argv), self.work, self.log, launcher)
            durations.append(time.monotonic() - t0)
        self.window = max(durations)
        check, self.after = store_dump(self.work / STORE)
        assert check == "ok", check
        self.new = read_outputs(self.work, scenario.outputs)
        self.files_after = all_files(self.work)

    def _fresh(self) -> None:
        shutil.rmtree(self.work)
        shutil.copytree(self.template, self.work)

    def kill_once(self, index: int, fraction: float) -> Kill:
        self._fresh()
        delay = fraction * self.window
        pid = start(list(self.scenario.argv), self.work, self.log, self.launcher)
        time.sleep(delay)
        with contextlib.suppress(ProcessLookupError):  # it ended first
            os.kill(pid, signal.SIGKILL)
        code = wait(pid)
        finished = code == 0
        problems: list[str] = []
        if code not in (0, -signal.SIGKILL):
            problems.append(f"exited {code}: {self.log.read_text()[-500:]}")
        check, dump = store_dump(self.work / STORE)
        if check != "ok":
            problems.append(f"integrity_check: {check}")
        store_side = "before" if dump == self.before else "after" if dump == self.after else None
        if store_side is None:
            problems.append("the store holds neither the before- nor the after-state")
        # A command that leaves the store as it was (export) says nothing about sides.
        sides = {store_side} if store_side and self.before != self.after else set()
        got = read_outputs(self.work, self.scenario.outputs)
        # Other files (a killed run's temporary files) must go by the rerun, checked below.
        for name in sorted(set(self.old) | set(self.new)):
            data = got.get(name)
            if data is not None and data == self.new.get(name):
                sides.add("after")
            elif data == self.old.get(name):
                sides.add("before")
            else:
                problems.append(f"{name}: neither the old nor the complete new bytes")
        if finished and sides != {"after"}:
            problems.append("exited 0 but the state is not the after-state")
        outcome = "finished" if finished else sides.pop() if len(sides) == 1 else "mixed"
        rerun = None
        left = tuple(sorted(all_files(self.work) - self.files_after))
        if not finished:  # again, to its end: nothing of the killed run may stay
            code = wait(start(list(self.scenario.argv), self.work, self.log, self.launcher))
            said = self.log.read_text()
            if code != 0 and (code != 1 or len(said.splitlines()) != 1):
                problems.append(f"the run after the kill exited {code}: {said[-500:]}")
            extra = sorted(all_files(self.work) - self.files_after)
            if extra:
                problems.append(f"left behind after a rerun: {extra}")
            # Informative: whether running it again completes the job.
            same_store = store_dump(self.work / STORE)[1] == self.after
            same_files = read_outputs(self.work, self.scenario.outputs) == self.new
            if same_store and same_files:
                rerun = "converged"
            else:
                store_is = "same" if same_store else "differs"
                files_are = "same" if same_files else "differ"
                rerun = (
                    f"did not reach the after-state (store {store_is}, files {files_are}; "
                    f"exit {code}: {said.strip()[:200]})"
                )
        return Kill(index, fraction, delay, outcome, "; ".join(problems) or None, rerun, left)

    def campaign(self, kills: int, seed: int, start: float = 0.0) -> Report:
        """``kills`` kills at fractions of the window drawn uniformly from [start, 1.1]."""
        rng = random.Random(f"{seed}:{self.scenario.name}")
        report = Report(self.scenario.name, seed, self.window)
        for i in range(kills):
            report.kills.append(self.kill_once(i, rng.uniform(start, 1.1)))
        return report


# -- the scenarios --------------------------------------------------------------------


def fleet(path: Path, robots: int, tag: str, value: str = "v") -> Path:
    """A legacy XML file of ``robots`` robots named ``{tag}00``…, 8 parameters and 2 settings."""
    names = [f"{tag}{i:02d}" for i in range(robots)]
    return rpd_file(
        path,
        names,
        selected=names[0],
        params={r: [(f"p{j}", f"{value}{j}") for j in range(8)] for r in names},
        settings={
            r: {("HAD_SONAR", "0"): f"[S]\nport = {i}\n", ("HAD_LASER", "0"): "[L]\nx = 1\n"}
            for i, r in enumerate(names)
        },
    )


def scenarios(robots: int) -> dict[str, Scenario]:
    """The six commands, on fleets of ``robots`` robots (each file/changeset that size)."""
    db = ["--db", STORE]

    def base(work: Path, rpd: Callable[[list[str]], None]) -> None:
        fleet(work / "a.db", robots, "A")
        rpd([*db, "import", "a.db"])

    def for_import(work: Path, rpd: Callable[[list[str]], None]) -> None:
        base(work, rpd)
        fleet(work / "b.db", robots, "B")

    def for_revert(work: Path, rpd: Callable[[list[str]], None]) -> None:
        base(work, rpd)
        rpd([*db, "param", "set", "p1", "changed", "--all"])  # changeset 2

    def for_sync(work: Path, rpd: Callable[[list[str]], None]) -> None:
        base(work, rpd)
        fleet(work / "a.db", robots, "A", value="edited")  # the file changed…
        rpd([*db, "param", "set", "extra", "1", "--all"])  # …and the store too: a merge

    def for_export(work: Path, rpd: Callable[[list[str]], None]) -> None:
        base(work, rpd)
        rpd([*db, "export", "out.db"])
        rpd([*db, "export", "--per-robot", "deploy"])
        rpd([*db, "param", "set", "p2", "new", "--all"])  # every file's new bytes differ

    return {
        s.name: s
        for s in (
            Scenario("import", (*db, "import", "b.db"), (), for_import),
            Scenario(
                "param set --all", (*db, "param", "set", "p0", "fleetwide", "--all"), (), base
            ),
            Scenario("revert", (*db, "revert", "2"), (), for_revert),
            Scenario("sync", (*db, "sync", "a.db"), ("a.db",), for_sync),
            Scenario("export", (*db, "export", "out.db"), ("out.db",), for_export),
            Scenario(
                "export --per-robot",
                (*db, "export", "--per-robot", "deploy"),
                ("deploy",),
                for_export,
            ),
        )
    }
