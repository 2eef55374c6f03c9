"""Deployment benchmark: ``export --per-robot`` (all or nothing) against a raw baseline.

usage: bench_deploy.py [N] [--repeat K]

Builds an N-robot store (default 2,000; ``fleet.py``), then times, best of K
runs (default 3):

* the baseline: the same N files' bytes (encoded once, beforehand) written one
  by one as a temporary file + fsync + ``os.replace`` + fsync of the folder,
  which is what the per-file export did before runs became all or nothing;
* ``export_per_robot`` into an empty folder (every file new), over the same
  files unchanged (read and compared, none written), and after every robot
  changed (every file rewritten: all temporary files first, then the renames);
* ``deployment_names`` for N and 20,000 names (the fold keys of every name)
  against the earlier case-only comparison (``str.lower``).

Prints seconds, the ratio to the baseline and peak RSS beside each (``_timing``), and
the command in a fresh process (its own peak).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _timing import Peak, measured, python_child
from fleet import make_store, robot_names

from rpdstore import deploy
from rpdstore.db.engine import read_connection
from rpdstore.db.load import load_fleet
from rpdstore.filenames import deployment_names, safe_stem
from rpdstore.importers.csimpledb.files import encode
from rpdstore.importers.csimpledb.mapping import fleet_to_document
from rpdstore.model import Fleet
from rpdstore.store import open_store


def best(
    fn: Callable[[], object], repeat: int, before: Callable[[], object] = lambda: None
) -> float:
    return best_peak(fn, repeat, before)[0]


def best_peak(
    fn: Callable[[], object], repeat: int, before: Callable[[], object] = lambda: None
) -> tuple[float, Peak]:
    """Best seconds of ``repeat`` runs, and the largest peak RSS of one (``_timing``)."""
    times: list[float] = []
    top = Peak()
    for _ in range(repeat):
        before()
        secs, peak = measured(fn)
        times.append(secs)
        if peak.peak >= top.peak:
            top = peak
    return min(times), top


def files_of(db: Path) -> dict[str, bytes]:
    """Each robot's deployment file bytes, as ``export_per_robot`` encodes them."""
    with open_store(db) as store, read_connection(store.engine()) as conn:
        fleet = load_fleet(conn, None)
    names = deployment_names([r.name for r in fleet.robots], ".db")
    bound = fleet.bound()
    return {
        names[r.name]: encode(fleet_to_document(Fleet((r,), r.name, bound.get(r.name, ()))), "xml")
        for r in fleet.robots
    }


def raw_write_all(folder: Path, files: dict[str, bytes]) -> None:
    for name, data in files.items():
        tmp = folder / f".{name}.raw.tmp"
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, folder / name)
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def old_names(names: list[str], suffix: str) -> dict[str, str]:
    """The earlier ``deployment_names``: stems compared by ``str.lower`` only."""
    wanted = sorted(set(names))
    stems = {n: safe_stem(n) for n in wanted}
    count: dict[str, int] = {}
    for n in wanted:
        count[stems[n].lower()] = count.get(stems[n].lower(), 0) + 1
    out = {}
    for n in wanted:
        stem = stems[n]
        if count[stem.lower()] > 1 or stem != n:
            stem += "~" + hashlib.sha256(n.encode("utf-8", "surrogatepass")).hexdigest()[:10]
        out[n] = stem + suffix
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("n", nargs="?", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    n, repeat = args.n, args.repeat
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        db = work / "s.sqlite"
        make_store(db, n, work / "fleet.db")
        files = files_of(db)
        raw_dir = work / "raw"
        raw_dir.mkdir()
        base, base_peak = best_peak(lambda: raw_write_all(raw_dir, files), repeat)
        print(f"N={n}: {sum(map(len, files.values())) / 1e6:.1f} MB in {len(files)} files")
        print("(peak: this process's, which holds the baseline's files; +: what the run added)")
        print(f"  baseline, file by file (tmp+fsync+rename+fsync dir): {base:.3f} s  {base_peak}")
        out = work / "deploy"
        with open_store(db) as store:
            engine = store.engine()

            def fresh() -> None:
                for p in out.glob("*") if out.exists() else ():
                    p.unlink()

            def run() -> None:
                deploy.export_per_robot(engine, out)

            new, new_peak = best_peak(run, repeat, fresh)
            same, same_peak = best_peak(run, repeat)
            print(
                f"  export_per_robot, all new:       {new:.3f} s  ({new / base:.2f}x baseline)  "
                f"{new_peak}"
            )
            print(
                f"  export_per_robot, all unchanged: {same:.3f} s  ({same / base:.2f}x baseline)  "
                f"{same_peak}"
            )
            flip = [0]

            def change() -> None:
                flip[0] += 1
                store.set_param("bench_rev", str(flip[0]), all_robots=True)

            changed, changed_peak = best_peak(run, repeat, change)
            print(
                f"  export_per_robot, all rewritten: {changed:.3f} s  "
                f"({changed / base:.2f}x baseline)  {changed_peak}"
            )
        # The command's own cost: a fresh process, every file rewritten.
        with open_store(db) as store:
            store.set_param("bench_rev", "fresh", all_robots=True)
        child = python_child(
            "from rpdstore.deploy import export_per_robot\n"
            "from rpdstore.store import open_store\n"
            f"with open_store({str(db)!r}) as s: export_per_robot(s.engine(), {str(out)!r})"
        )
        print(f"  export_per_robot in a fresh process, all rewritten: {child}")
    for count in (n, 20_000):
        names = robot_names(count)
        t_old = best(functools.partial(old_names, names, ".db"), repeat)
        t_new = best(functools.partial(deployment_names, names, ".db"), repeat)
        print(
            f"  deployment_names, {count} names: {t_new * 1e3:.1f} ms "
            f"(case-only before: {t_old * 1e3:.1f} ms, {t_new / t_old:.2f}x)"
        )


if __name__ == "__main__":
    main()
