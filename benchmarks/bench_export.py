"""Export benchmark: rpdstore's streaming export against raw sqlite3 writers.

usage: bench_export.py [N] [--repeat K] [--edited E] [--profile]

Builds an N-robot store (default 20,000) by importing a generated fleet, then
times, best of K runs (default 3), each with its peak RSS (``_timing``):

* the raw writer (``_raw_export.raw_writer``, the issue's ~25 lines): plain
  ``sqlite3`` rows in table order written with ``xml.sax.saxutils.escape`` as
  they come, temp file + fsync + rename: the same bytes but for the order of
  the tables.  The targets are relative to it;
* the sorted baseline (``_raw_export.raw_export``): the same rows, tables
  rebuilt and sorted by name, the XML joined as one string; byte-identical to
  rpdstore's, with and without the cyclic GC;
* ``open_store(db).export_file(out)`` to XML, binary and gzip;
* ``export_file(at=1)`` after ``--edited`` robots (default 200) were changed
  since the import: the export as of the import, from history;
* each of them again in a fresh process (what the command costs, start-up
  included; the baselines import nothing of rpdstore): time and peak RSS;
* a breakdown of ``pipeline.export_file``: planning (names only), reading the
  rows, and the rest (encoding and writing, which the stream interleaves).

``--profile`` adds a cProfile of one XML export (top 25 functions by own time).

Targets at N=20,000: XML export <= 2.5 s (MRPT's own saveAsXML) and <= 1.5x the
raw writer; peak RSS <= 150 MB in every format; ``--at`` <= 2x a plain export.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import pstats
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from _raw_export import raw_export, raw_export_nogc, raw_writer
from _timing import Peak, instrumented, measured, python_child
from fleet import make_store

from rpdstore import export_stream, pipeline
from rpdstore.store import open_store

PROFILE_TOP = 25
TARGET_S = 2.5
TARGET_RATIO = 1.5
TARGET_MB = 150.0
TARGET_AT = 2.0
MRPT_S = 2.5
T = TypeVar("T")


def timed(fn: Callable[[], T]) -> tuple[float, T]:
    gc.collect()
    t = time.perf_counter()
    value = fn()
    return time.perf_counter() - t, value


# -- rpdstore ------------------------------------------------------------------------


def rpd_export(db: Path, out: Path, at: int | None = None) -> None:
    with open_store(db) as store:
        store.export_file(out, at=at)


#: Library calls the breakdown times inside ``pipeline.export_file`` (those it makes).
PIPELINE_STAGES = ("plan_export", "write_export")
READ_STAGES = ("robot_contents", "table_contents", "robot_table_count")


def breakdown(db: Path, out: Path, repeat: int) -> dict[str, float]:
    """``export_file`` with the library calls it makes timed, best of ``repeat`` per stage.

    "reading rows" is the reads the stream makes inside ``write_export``;
    "encoding, writing" the rest of it; "the rest" is everything else inside
    ``export_file`` (engine checkout, checks, the rename).
    """
    best: dict[str, float] = {}
    with open_store(db) as store:
        engine = store.engine()
        for _ in range(repeat):
            gc.collect()
            with (
                instrumented(pipeline, PIPELINE_STAGES) as stages,
                instrumented(export_stream, READ_STAGES) as reads,
            ):
                t = time.perf_counter()
                pipeline.export_file(engine, out)
                total = time.perf_counter() - t
            read = sum(reads.seconds.values())
            run = {
                "plan_export (names only)": stages.seconds.get("plan_export", 0.0),
                "reading rows": read,
                "encoding, writing": stages.seconds.get("write_export", 0.0) - read,
            }
            run["the rest"] = total - sum(run.values())
            run["total"] = total
            for k, v in run.items():
                best[k] = min(v, best.get(k, v))
    return best


def profile_export(db: Path, out: Path) -> None:
    """One XML export under cProfile: the top functions by own time."""
    profile = cProfile.Profile()
    profile.runcall(rpd_export, db, out)
    pstats.Stats(profile, stream=sys.stdout).sort_stats("tottime").print_stats(PROFILE_TOP)


def edit(db: Path, robots: int) -> None:
    """Change ``robots`` robots after the import (one changeset each 50)."""
    with open_store(db) as store:
        names = store.robots()[:: max(1, len(store.robots()) // max(1, robots))][:robots]
        for i in range(0, len(names), 50):
            store.set_param("max_speed", "0.42", robots=names[i : i + 50])


def fresh(what: str, db: Path, out: Path) -> str:
    """The code a fresh process runs for ``what`` (see ``python_child``)."""
    baselines = {"raw writer": "raw_writer", "sorted baseline": "raw_export"}
    if what in baselines:
        fn = baselines[what]
        return (
            f"from _raw_export import {fn}\nfrom pathlib import Path\n"
            f"{fn}(Path({str(db)!r}), Path({str(out)!r}))"
        )
    at = "1" if "--at" in what else "None"
    return (
        "from rpdstore.store import open_store\n"
        f"with open_store({str(db)!r}) as s: s.export_file({str(out)!r}, at={at})"
    )


def show(what: str, xs: list[float], cpus: list[float], peak: Peak) -> None:
    print(
        f"  {what:<36} best {min(xs):6.3f} s  median {statistics.median(xs):6.3f} s  "
        f"cpu best {min(cpus):6.3f} s  {peak}  runs " + " ".join(f"{x:.3f}" for x in xs)
    )


def bench(n: int, repeat: int, work: Path, *, edited: int, profile: bool = False) -> None:
    db, xml = work / "store.sqlite", work / "fleet.xml"
    import_s = make_store(db, n, xml)
    size_mb = xml.stat().st_size / 1e6
    print(f"export benchmark: {n:,} robots ({size_mb:.1f} MB XML, imported in {import_s:.1f} s)")

    outs = {
        "raw writer": work / "rw.xml",
        "sorted baseline": work / "raw.xml",
        "sorted baseline, gc paused": work / "raw.xml",
        "rpdstore xml": work / "rpd.xml",
        "rpdstore binary": work / "rpd.bin",
        "rpdstore gzip": work / "rpd.bin.gz",
    }
    runs: dict[str, Callable[[], None]] = {
        "raw writer": lambda: raw_writer(db, outs["raw writer"]),
        "sorted baseline": lambda: raw_export(db, outs["sorted baseline"]),
        "sorted baseline, gc paused": lambda: raw_export_nogc(db, outs["sorted baseline"]),
        "rpdstore xml": lambda: rpd_export(db, outs["rpdstore xml"]),
        "rpdstore binary": lambda: rpd_export(db, outs["rpdstore binary"]),
        "rpdstore gzip": lambda: rpd_export(db, outs["rpdstore gzip"]),
    }
    times: dict[str, list[float]] = {k: [] for k in runs}
    cpus: dict[str, list[float]] = {k: [] for k in runs}
    peaks: dict[str, Peak] = {}

    def run(what: str, fn: Callable[[], None]) -> None:
        gc.collect()
        cpu = time.process_time()
        secs, peaks[what] = measured(fn)
        cpus.setdefault(what, []).append(time.process_time() - cpu)
        times.setdefault(what, []).append(secs)

    for _ in range(repeat):  # interleaved, so that machine noise hits all alike
        for what, fn in runs.items():
            run(what, fn)
    rpd_out, raw_out, rw_out = outs["rpdstore xml"], outs["sorted baseline"], outs["raw writer"]
    same = raw_out.read_bytes() == rpd_out.read_bytes() == xml.read_bytes()
    print(
        f"output: {rpd_out.stat().st_size:,} bytes XML ({rw_out.stat().st_size:,} from the raw "
        f"writer), {outs['rpdstore binary'].stat().st_size:,} binary, "
        f"{outs['rpdstore gzip'].stat().st_size:,} gzip; XML identical to the sorted baseline "
        f"and to the imported file: {'yes' if same else 'NO'}"
    )

    # History: robots changed after the import, then the export as of the import,
    # interleaved with the plain export of the same (edited) store, for the ratio.
    edit(db, edited)
    at_out = work / "at.xml"
    at_what, now_what = f"rpdstore xml --at 1 ({edited} edited)", "rpdstore xml, edited store"
    for _ in range(repeat):
        run(now_what, lambda: rpd_export(db, rpd_out))
        run(at_what, lambda: rpd_export(db, at_out, at=1))
    at_same = at_out.read_bytes() == xml.read_bytes()

    print(f"in this process, over {repeat} runs (peak: this process's, reset before each run):")
    for what, xs in times.items():
        show(what, xs, cpus[what], peaks[what])
    print(f"export --at 1 identical to the imported file: {'yes' if at_same else 'NO'}")

    print("in a fresh process each (start-up included; the baselines import no rpdstore):")
    child: dict[str, float] = {}
    child_cpu: dict[str, float] = {}
    for what in (
        "raw writer",
        "sorted baseline",
        "rpdstore xml",
        "rpdstore binary",
        "rpdstore gzip",
        "rpdstore xml --at 1",
    ):
        out = outs.get(what, at_out)
        ran = python_child(fresh(what, db, out))
        child[what], child_cpu[what] = ran.peak, ran.cpu
        ok = "" if ran.returncode == 0 else f"  exit {ran.returncode}"
        print(f"  {what:<28} {ran}{ok}")

    raw_s, sorted_s = min(times["raw writer"]), min(times["sorted baseline"])
    rpd_s, bin_s = min(times["rpdstore xml"]), min(times["rpdstore binary"])
    gz_s, at_s = min(times["rpdstore gzip"]), min(times[at_what])
    ratio, sorted_ratio = rpd_s / raw_s, rpd_s / sorted_s
    at_ratio = at_s / min(times[now_what])
    cpu_ratio = min(cpus["rpdstore xml"]) / min(cpus["raw writer"])
    at_cpu_ratio = min(cpus[at_what]) / min(cpus[now_what])
    worst_mb = max(v for k, v in child.items() if k.startswith("rpdstore"))

    def verdict(ok: bool) -> str:
        return "OK" if ok else "MISSED"

    print(
        f"XML export {rpd_s:.2f} s (target {TARGET_S} s: {verdict(rpd_s <= TARGET_S)}); "
        f"{ratio:.2f}x the raw writer (target {TARGET_RATIO}x: "
        f"{verdict(ratio <= TARGET_RATIO)}), {sorted_ratio:.2f}x the sorted baseline; "
        f"MRPT saveAsXML ~{MRPT_S} s: {rpd_s / MRPT_S:.2f}x; in CPU seconds "
        f"{cpu_ratio:.2f}x the raw writer, --at 1 {at_cpu_ratio:.2f}x a plain export"
    )
    print(
        f"peak RSS, fresh process: rpdstore at most {worst_mb:.0f} MB (target {TARGET_MB:.0f}: "
        f"{verdict(worst_mb <= TARGET_MB)}), raw writer {child['raw writer']:.0f} MB, sorted "
        f"baseline {child['sorted baseline']:.0f} MB; --at 1 {at_ratio:.2f}x a plain export "
        f"(target {TARGET_AT}x: {verdict(at_ratio <= TARGET_AT)})"
    )

    stages = breakdown(db, work / "stages.xml", repeat)
    print(f"rpdstore export_file breakdown, XML (best of {repeat} per stage):")
    for stage, secs in stages.items():
        print(f"  {stage:<28} {secs:6.3f} s")
    if profile:
        print(f"cProfile of one XML export, top {PROFILE_TOP} by own time:")
        profile_export(db, work / "profile.xml")
    print(
        f"RESULT n={n} raw_writer_s={raw_s:.3f} sorted_baseline_s={sorted_s:.3f} "
        f"export_xml_s={rpd_s:.3f} export_bin_s={bin_s:.3f} export_gzip_s={gz_s:.3f} "
        f"export_at_s={at_s:.3f} ratio={ratio:.3f} at_ratio={at_ratio:.3f} "
        f"cpu_ratio={cpu_ratio:.3f} at_cpu_ratio={at_cpu_ratio:.3f} "
        f"identical={int(same and at_same)} "
        + " ".join(f"peak_{k.replace(' ', '_')}_mb={v:.0f}" for k, v in child.items())
    )


def main() -> None:
    ap = argparse.ArgumentParser(description="Time rpdstore's export against raw baselines.")
    ap.add_argument("n", nargs="?", type=int, default=20000, help="robots (default 20000)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each export (default 3)")
    ap.add_argument("--edited", type=int, default=200, help="robots changed for --at (200)")
    ap.add_argument("--profile", action="store_true", help="also profile one export (cProfile)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rpdbench-") as tmp:
        bench(args.n, args.repeat, Path(tmp), edited=args.edited, profile=args.profile)


if __name__ == "__main__":
    main()
