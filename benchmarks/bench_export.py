"""Export benchmark: rpdstore's ``export_file`` against a raw sqlite3 + string-join baseline.

usage: bench_export.py [N] [--repeat K] [--profile]

Builds an N-robot store (default 20,000) by importing a generated fleet, then
times, best of K runs (default 3):

* the baseline: plain ``sqlite3`` SELECTs of robots, parameters, settings and
  the selection, the tables rebuilt and sorted by name, the XML joined as one
  string in MRPT's layout (values escaped with ``str.replace``) and encoded,
  then temp file + fsync + ``os.replace`` + fsync of the folder (the same
  durability as rpdstore's ``atomic_write``); its output must be
  byte-identical to rpdstore's.  It runs as plain Python does, and again with
  the cyclic garbage collector paused, as rpdstore's export pauses it;
* ``open_store(db).export_file(out.xml)`` (what ``rpdstore export`` runs, engine
  opening included), and the same to ``out.bin`` (MRPT binary);
* a breakdown: ``pipeline.export_file`` with the library calls it makes timed
  (``load_fleet``, ``fleet_to_document``, ``encode`` = ``write_xml`` or
  ``write_binary``, ``atomic_write``).

``--profile`` adds a cProfile of one XML export (top 25 functions by own time).

Target at N=20,000: XML export <= 3 s (MRPT's own saveAsXML takes ~2.5 s).
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import os
import pstats
import sqlite3
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from itertools import groupby
from operator import itemgetter
from pathlib import Path
from typing import TypeVar
from xml.sax.saxutils import escape

from _timing import instrumented
from fleet import make_store

from rpdstore import pipeline
from rpdstore.store import open_store

PROFILE_TOP = 25
TARGET_S = 3.0
MRPT_S = 2.5
T = TypeVar("T")

Table = tuple[str, tuple[str, ...], list[tuple[str, ...]]]


def timed(fn: Callable[[], T]) -> tuple[float, T]:
    gc.collect()
    t = time.perf_counter()
    value = fn()
    return time.perf_counter() - t, value


# -- the baseline --------------------------------------------------------------------

_HEAD = '\ufeff<?xml version="1.0" encoding="utf-8"?>\n'


def _esc(s: str) -> str:
    """The five entities MRPT's XMLParser writes (like ``xml.sax.saxutils.escape``)."""
    return (
        s.replace("&", "&amp;")
        .replace("<", "&lt;")
        .replace(">", "&gt;")
        .replace('"', "&quot;")
        .replace("'", "&apos;")
    )


def raw_tables(db: Path) -> list[Table]:
    """The store's legacy tables, read with plain sqlite3 (utf-8 robots only)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        robots = conn.execute("SELECT id, name FROM robot ORDER BY position").fetchall()
        name_of = dict(robots)
        params: dict[int, list[tuple[str, str]]] = {}
        for rid, k, v in conn.execute(
            "SELECT robot_id, name, value FROM global_param ORDER BY robot_id, position"
        ):
            params.setdefault(rid, []).append((k, v))
        tables: list[Table] = [("RPD_list", ("robot_name",), [(n,) for _id, n in robots])]
        selected = conn.execute(
            "SELECT robot.name FROM selection JOIN robot ON robot.id = selection.robot_id"
        ).fetchone()
        if selected is not None:
            tables.append(("selected_RPD", ("selected_robot",), [(selected[0],)]))
        for rid, recs in params.items():
            tables.append((f"{name_of[rid]}:global_params", ("param", "value"), list(recs)))
        for rid, module, alias, config in conn.execute(
            "SELECT robot_id, module, alias, config FROM module_settings"
        ):
            tables.append((f"{name_of[rid]}:{module}:{alias}", ("config",), [(config,)]))
    finally:
        conn.close()
    tables.sort(key=lambda t: t[0])
    return tables


def raw_xml(tables: list[Table]) -> bytes:
    """MRPT's saveAsXML layout, written the obvious way."""
    out = [_HEAD, "<CSimpleDatabase-MRPT-Object>\n"]
    for name, fields, records in tables:
        out.append(f'\t<table name="{_esc(name)}">\n\t\t<fields>\n')
        out += [f"\t\t\t<{f}/>\n" for f in fields]
        out.append("\t\t</fields>\n")
        for rec in records:
            out.append("\t\t<record>\n")
            out += [f"\t\t\t<{f}>{_esc(v)}</{f}>\n" for f, v in zip(fields, rec, strict=True)]
            out.append("\t\t</record>\n")
        out.append("\t</table>\n")
    out.append("</CSimpleDatabase-MRPT-Object>\n")
    return "".join(out).encode()


def raw_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def raw_export(db: Path, out: Path) -> None:
    raw_write(out, raw_xml(raw_tables(db)))


def raw_export_nogc(db: Path, out: Path) -> None:
    """The baseline with the cyclic GC paused, as rpdstore's export pauses it."""
    gc.disable()
    try:
        raw_export(db, out)
    finally:
        gc.enable()


def raw_writer(db: Path, out: Path) -> None:
    """The issue's raw writer: the same rows in table order, written as they come.

    Plain ``sqlite3`` and ``xml.sax.saxutils.escape``, no sorting, nothing held:
    the same bytes as rpdstore's export but for the order of the tables (same
    size within 5 %), the same durability (temp file, fsync, rename).
    """
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    tmp = out.with_name(f".{out.name}.tmp")
    ents = {'"': "&quot;", "'": "&apos;"}
    with open(tmp, "w", encoding="utf-8", newline="\n") as f:

        def table(name: str, fields: tuple[str, ...], records: Iterable[Sequence[str]]) -> None:
            f.write(f'\t<table name="{escape(name, ents)}">\n\t\t<fields>\n')
            f.write("".join(f"\t\t\t<{k}/>\n" for k in fields) + "\t\t</fields>\n")
            for rec in records:
                vals = "".join(f"\t\t\t<{k}>{escape(v, ents)}</{k}>\n" for k, v in zip(fields, rec))
                f.write(f"\t\t<record>\n{vals}\t\t</record>\n")
            f.write("\t</table>\n")

        f.write(_HEAD + "<CSimpleDatabase-MRPT-Object>\n")
        name_of = dict(conn.execute("SELECT id, name FROM robot ORDER BY position"))
        table("RPD_list", ("robot_name",), [(n,) for n in name_of.values()])
        sel = "SELECT name FROM robot JOIN selection ON robot.id = selection.robot_id"
        table("selected_RPD", ("selected_robot",), conn.execute(sel))
        params = "SELECT robot_id, name, value FROM global_param ORDER BY robot_id, position"
        for rid, recs in groupby(conn.execute(params), key=itemgetter(0)):
            table(f"{name_of[rid]}:global_params", ("param", "value"), [r[1:] for r in recs])
        for rid, m, a, c in conn.execute("SELECT robot_id, module, alias, config FROM module_settings"):
            table(f"{name_of[rid]}:{m}:{a}", ("config",), [(c,)])
        f.write("</CSimpleDatabase-MRPT-Object>\n")
        f.flush()
        os.fsync(f.fileno())
    conn.close()
    os.replace(tmp, out)


# -- rpdstore ------------------------------------------------------------------------


def rpd_export(db: Path, out: Path) -> None:
    with open_store(db) as store:
        store.export_file(out)


#: Library calls the breakdown times inside ``pipeline.export_file`` (those it makes).
PIPELINE_STAGES = ("load_fleet", "fleet_to_document", "encode", "atomic_write")


def breakdown(db: Path, out: Path, repeat: int) -> dict[str, float]:
    """``export_file`` with the library calls it makes timed, best of ``repeat`` per stage.

    "the rest" is everything else inside ``export_file`` (engine checkout, checks).
    """
    best: dict[str, float] = {}
    with open_store(db) as store:
        engine = store.engine()
        for _ in range(repeat):
            gc.collect()
            with instrumented(pipeline, PIPELINE_STAGES) as stages:
                t = time.perf_counter()
                pipeline.export_file(engine, out)
                total = time.perf_counter() - t
            run = {**stages.seconds, "the rest": total - sum(stages.seconds.values())}
            run["total"] = total
            for k, v in run.items():
                best[k] = min(v, best.get(k, v))
    return best


def profile_export(db: Path, out: Path) -> None:
    """One XML export under cProfile: the top functions by own time."""
    profile = cProfile.Profile()
    profile.runcall(rpd_export, db, out)
    pstats.Stats(profile, stream=sys.stdout).sort_stats("tottime").print_stats(PROFILE_TOP)


def bench(n: int, repeat: int, work: Path, *, profile: bool = False) -> None:
    db, xml = work / "store.sqlite", work / "fleet.xml"
    import_s = make_store(db, n, xml)
    size_mb = xml.stat().st_size / 1e6
    print(f"export benchmark: {n:,} robots ({size_mb:.1f} MB XML, imported in {import_s:.1f} s)")

    raw_out, rpd_out, bin_out = work / "raw.xml", work / "rpd.xml", work / "rpd.bin"
    runs: dict[str, Callable[[], None]] = {
        "baseline (sqlite3 + join)": lambda: raw_export(db, raw_out),
        "baseline, gc paused": lambda: raw_export_nogc(db, raw_out),
        "rpdstore export_file xml": lambda: rpd_export(db, rpd_out),
        "rpdstore export_file bin": lambda: rpd_export(db, bin_out),
    }
    times: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(repeat):  # interleaved, so that machine noise hits all alike
        for what, fn in runs.items():
            times[what].append(timed(fn)[0])
    same = raw_out.read_bytes() == rpd_out.read_bytes() == xml.read_bytes()
    print(
        f"output: {rpd_out.stat().st_size:,} bytes XML, {bin_out.stat().st_size:,} bytes binary; "
        f"XML identical to baseline and to the imported file: {'yes' if same else 'NO'}"
    )
    print(f"times over {repeat} runs:")
    for what, xs in times.items():
        print(
            f"  {what:<26} best {min(xs):6.3f} s  median {statistics.median(xs):6.3f} s  "
            "runs " + " ".join(f"{x:.3f}" for x in xs)
        )
    raw_s, nogc_s = times["baseline (sqlite3 + join)"], times["baseline, gc paused"]
    rpd_s, bin_s = times["rpdstore export_file xml"], times["rpdstore export_file bin"]
    ratio, nogc_ratio = min(rpd_s) / min(raw_s), min(rpd_s) / min(nogc_s)
    print(
        f"ratio rpdstore/baseline (best) {ratio:.2f}x, against the gc-paused baseline "
        f"{nogc_ratio:.2f}x; XML export {min(rpd_s):.2f} s against target {TARGET_S:.1f} s "
        f"{'OK' if min(rpd_s) <= TARGET_S else 'MISSED'} "
        f"(MRPT saveAsXML ~{MRPT_S} s: {min(rpd_s) / MRPT_S:.2f}x)"
    )

    stages = {fmt: breakdown(db, work / f"stages.{fmt}", repeat) for fmt in ("xml", "bin")}
    print(f"rpdstore export_file breakdown (best of {repeat} per stage):     xml        bin")
    for stage in stages["xml"]:
        print(f"  {stage:<46} {stages['xml'][stage]:6.3f} s   {stages['bin'][stage]:6.3f} s")
    if profile:
        print(f"cProfile of one XML export, top {PROFILE_TOP} by own time:")
        profile_export(db, work / "profile.xml")
    print(
        f"RESULT n={n} baseline_s={min(raw_s):.3f} baseline_nogc_s={min(nogc_s):.3f} "
        f"export_xml_s={min(rpd_s):.3f} ratio={ratio:.3f} ratio_nogc={nogc_ratio:.3f} "
        f"export_bin_s={min(bin_s):.3f} identical={int(same)} "
        + " ".join(f"{k}_s={v:.3f}" for k, v in stages["xml"].items() if k in PIPELINE_STAGES)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description="Time rpdstore's export against a raw baseline.")
    ap.add_argument("n", nargs="?", type=int, default=20000, help="robots (default 20000)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each export (default 3)")
    ap.add_argument("--profile", action="store_true", help="also profile one export (cProfile)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rpdbench-") as tmp:
        bench(args.n, args.repeat, Path(tmp), profile=args.profile)


if __name__ == "__main__":
    main()
