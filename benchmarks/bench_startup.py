"""Start-up time of the ``rpdstore`` command: ``--help`` and the read commands.

Each command runs as a fresh process, as a user or a robot's script runs it,
against a store made here from the bundled sample; the baseline is the
cheapest Python process that opens SQLite, ``python -c "import sqlite3"``,
timed in the same run.  Target: every command <= 0.25 s on a quiet machine.

    python benchmarks/bench_startup.py [--runs N]

Prints, per command: the median and the best wall time, the ratio of the
median to the baseline's, and the heavy modules the process imported (none
expected: SQLAlchemy, Alembic, lxml, matplotlib and FastAPI load only in the
commands that need them).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from importlib.resources import files
from pathlib import Path

from _timing import python_child

RPDSTORE = Path(sys.executable).parent / "rpdstore"
HEAVY = ("sqlalchemy", "alembic", "lxml", "matplotlib", "fastapi", "uvicorn", "pydantic")
TARGET = 0.25

#: Prints which heavy modules a command imported, after running it in-process.
PROBE = (
    "import sys, runpy\n"
    "sys.argv = ['rpdstore', *sys.argv[1:]]\n"
    "try:\n"
    "    runpy.run_module('rpdstore', run_name='__main__')\n"
    "except SystemExit:\n"
    "    pass\n"
    f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
    "sys.stderr.write('HEAVY ' + ','.join(heavy) + chr(10))\n"
    "peak = [x for x in open('/proc/self/status') if x.startswith('VmHWM:')]\n"
    "sys.stderr.write('PEAK ' + (peak[0].split()[1] if peak else '0') + chr(10))\n"
)


def timed(cmd: list[str], env: dict[str, str], runs: int) -> list[float]:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - start)
    return times


def heavy_modules(args: list[str], env: dict[str, str]) -> tuple[str, float]:
    """The heavy modules the command imports, and the peak RSS (MB) of a process running it.

    The peak is the probe's own ``VmHWM`` (``_timing``: a child's ``ru_maxrss``
    would start at this process's, which has imported rpdstore).
    """
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args], env=env, capture_output=True, text=True
    )
    line = [x for x in done.stderr.splitlines() if x.startswith("HEAVY ")]
    peak = [x for x in done.stderr.splitlines() if x.startswith("PEAK ")]
    return (line[-1][6:] if line else "?") or "none", int(peak[-1][5:]) / 1024 if peak else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15)
    opts = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from rpdstore import open_store

    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "fleet.sqlite"
        with open_store(db) as store:
            store.import_file(Path(str(files("rpdstore.data").joinpath("sample.db"))))
        env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
        env["RPDSTORE_DB"] = str(db)
        commands = [
            ["--help"],
            ["selected"],
            ["param", "shape_2D"],
            ["settings", "HAD_SONAR", "1", "--robot", "Sancho"],
            ["param", "HAD_SONAR:num_alias", "--robot", "Sancho"],
        ]
        base = timed([sys.executable, "-c", "import sqlite3"], env, opts.runs)
        base_median = statistics.median(base)
        base_peak = python_child("import sqlite3").peak
        print(
            f"{opts.runs} runs each; baseline python -c 'import sqlite3': "
            f"median {base_median * 1000:.0f} ms, best {min(base) * 1000:.0f} ms, "
            f"peak RSS {base_peak:.0f} MB"
        )
        print(
            f"{'command':<52} {'median':>8} {'best':>8} {'ratio':>6}  target  peak RSS  "
            "heavy imports"
        )
        for args in commands:
            t = timed([str(RPDSTORE), *args], env, opts.runs)
            median = statistics.median(t)
            ok = "ok" if median <= TARGET else "OVER"
            name = "rpdstore " + " ".join(args)
            heavy, peak = heavy_modules(args, env)
            print(
                f"{name:<52} {median * 1000:>6.0f}ms {min(t) * 1000:>6.0f}ms "
                f"{median / base_median:>5.1f}x  {ok:<6}  {peak:5.0f} MB  {heavy}"
            )


if __name__ == "__main__":
    main()
