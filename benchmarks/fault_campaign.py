"""SIGKILL campaign: kill rpdstore commands at random moments, N times each, and check the state.

usage: fault_campaign.py [--kills N] [--seed S] [--robots R] [--from F] [--launcher fork|exec]
                         [--only OP]

For each of import, param set --all, revert, sync, export and export
--per-robot (tests/faultkit.py builds the folders), N kills at delays drawn
from ``random.Random(f"{S}:{OP}")`` over the window of a complete run (from F
of it, default 0, to 1.1: ``--from 0.6`` aims at the end, where the writes are).  After
each kill: ``PRAGMA integrity_check``, the store's canonical dump equal to the
before- or the after-state, every output file old or complete new, and after a
rerun to the end no file a complete run does not leave (temporary files).

Printed per command: the window, kills, runs that finished before their kill,
the outcomes (before / after / mixed: the store and the files on different
sides, or some files old and some new), every violation with its index and
delay (replay it with the same --seed), and kills after which a rerun did not
reach the after-state.  Exit 1 if any violation.

``--launcher fork`` (default) runs each command as a fork of this warm
interpreter calling rpdstore's console-script ``main()``; ``exec`` starts the
installed ``rpdstore`` (~0.4 s more a run, most of it before the command opens
the store).  tests/test_faults.py runs the same campaign with 20 kills.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import faultkit  # (tests/ on the path first)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=200)
    parser.add_argument("--seed", type=int, default=20261217)
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--from", dest="start", type=float, default=0.0)
    parser.add_argument("--launcher", choices=("fork", "exec"), default="fork")
    parser.add_argument("--only", action="append", help="one command (repeatable)")
    opts = parser.parse_args()
    chosen = faultkit.scenarios(opts.robots)
    names = opts.only or list(chosen)
    print(
        f"seed {opts.seed}, {opts.kills} kills per command, {opts.robots} robots, "
        f"delays from {opts.start} to 1.1 of the window, launcher {opts.launcher}"
    )
    bad = 0
    for name in names:
        t0 = time.monotonic()
        with tempfile.TemporaryDirectory() as tmp:
            campaign = faultkit.Campaign(chosen[name], Path(tmp), opts.launcher)
            report = campaign.campaign(opts.kills, opts.seed, opts.start)
        outcomes = report.outcomes
        killed = opts.kills - outcomes["finished"]
        print(
            f"{name:20} window {report.window:.3f} s  kills {opts.kills}  "
            f"finished first {outcomes['finished']}  killed {killed}  "
            + "  ".join(f"{k} {outcomes[k]}" for k in ("before", "after", "mixed"))
            + f"  left behind {dict(report.left_files) or 0}"
            + f"  violations {len(report.violations)}  "
            f"rerun short of after {len(report.diverged)}  ({time.monotonic() - t0:.0f} s)",
            flush=True,
        )
        for k in report.violations:
            print(
                f"  VIOLATION kill {k.index} at {k.fraction:.4f} ({k.delay:.3f} s): {k.violation}"
            )
        for k in report.diverged[:5]:
            print(f"  rerun: kill {k.index} ({k.outcome}) at {k.delay:.3f} s: {k.rerun}")
        bad += len(report.violations)
    child = resource.getrusage(resource.RUSAGE_CHILDREN)
    own = resource.getrusage(resource.RUSAGE_SELF)
    print(
        f"violations {bad}; CPU {own.ru_utime + own.ru_stime:.0f} s here + "
        f"{child.ru_utime + child.ru_stime:.0f} s in the commands; "
        f"peak RSS {own.ru_maxrss / 1024:.0f} MB"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
