"""Import benchmark: rpdstore's XML import against a raw lxml + sqlite3 baseline.

usage: bench_import.py [N] [--repeat K] [--keep DIR] [--profile]

Generates an N-robot fleet (default 20,000: about 72 MB of XML), then times

* the baseline: read the file, ``lxml.etree.fromstring``, walk the tree into
  ``(name, fields, records)`` tuples, and ``sqlite3`` ``executemany`` of the
  same rows into plain tables shaped like rpdstore's (same keys, unique
  constraints, index and foreign keys; WAL, synchronous=FULL, foreign_keys=ON),
  all in one transaction in a fresh file.  It runs as plain Python does, and
  again with the cyclic garbage collector paused, as rpdstore's import pauses
  it (the stricter comparison; both ratios are printed);
* rpdstore: ``open_store(fresh file).import_file(xml)``, migration included.

Each runs in its own child process so their memory does not mix: the peak RSS
is the child's own high-water mark (``VmHWM``, which it reports), not its
``ru_maxrss``, which Linux starts at the parent's high-water mark (carried
across the fork and exec).  The parent imports nothing heavy all the same.
Two more children break the import down: one runs ``pipeline.import_file``
with the library calls it makes timed (``read_fleet`` or ``read_legacy`` +
``document_to_fleet``, then ``save_fleet``; the rest is the commit), one calls
``read_legacy`` and ``document_to_fleet`` directly (the whole-document read).
With ``--profile`` a last one runs the import under cProfile (top 25
functions by own time, on stderr).

Targets at N=20,000: ratio <= 1.5x, rpdstore peak RSS <= 250 MB.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from _timing import peak_mb

HERE = Path(__file__).resolve().parent
RATIO_TARGET = 1.5
RSS_TARGET_MB = 250.0
ROW_TABLES = ("robot", "global_param", "module_settings", "settings_entry", "logical_device")


# -- child side: the measured work -------------------------------------------------


BASELINE_DDL = (
    """CREATE TABLE robot (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        position INTEGER NOT NULL,
        encoding TEXT NOT NULL DEFAULT 'utf-8')""",
    """CREATE TABLE global_param (
        robot_id INTEGER NOT NULL REFERENCES robot (id) ON DELETE CASCADE,
        position INTEGER NOT NULL,
        name TEXT NOT NULL,
        value TEXT NOT NULL,
        PRIMARY KEY (robot_id, position))""",
    "CREATE INDEX ix_global_param_robot_id_name ON global_param (robot_id, name)",
    """CREATE TABLE module_settings (
        id INTEGER PRIMARY KEY,
        robot_id INTEGER NOT NULL REFERENCES robot (id) ON DELETE CASCADE,
        module TEXT NOT NULL,
        alias TEXT NOT NULL,
        config TEXT NOT NULL,
        UNIQUE (robot_id, module, alias))""",
    """CREATE TABLE settings_entry (
        settings_id INTEGER NOT NULL REFERENCES module_settings (id) ON DELETE CASCADE,
        line INTEGER NOT NULL,
        section TEXT NOT NULL,
        key TEXT NOT NULL,
        value TEXT NOT NULL,
        value_num FLOAT,
        PRIMARY KEY (settings_id, line)) WITHOUT ROWID""",
    """CREATE TABLE logical_device (
        robot_id INTEGER NOT NULL REFERENCES robot (id) ON DELETE CASCADE,
        device_id INTEGER NOT NULL,
        position INTEGER NOT NULL,
        type TEXT NOT NULL,
        x FLOAT NOT NULL, y FLOAT NOT NULL, z FLOAT NOT NULL,
        yaw FLOAT NOT NULL, pitch FLOAT NOT NULL, roll FLOAT NOT NULL,
        module TEXT, alias TEXT,
        inferred BOOLEAN NOT NULL,
        PRIMARY KEY (robot_id, device_id)) WITHOUT ROWID""",
)

_POSE = {"pose_x": 0, "pose_y": 1, "pose_z": 2, "pose_yaw": 3, "pose_pitch": 4, "pose_roll": 5}


def _naive_entries(config: str) -> list[tuple[int, str, str, str, float | None]]:
    """The plainest reading of an .ini block: what a raw script would write."""
    out = []
    section = ""
    for n, line in enumerate(config.split("\n"), 1):
        s = line.strip()
        if s.startswith("["):
            section = s[1 : s.find("]")]
            continue
        key, eq, value = s.partition("=")
        if eq and key and s[0] not in ";#":
            value = value.strip()
            try:
                num: float | None = float(value)
            except ValueError:
                num = None
            out.append((n, section, key.strip(), value, num))
    return out


def baseline_import(xml: Path, db: Path) -> dict[str, Any]:
    """Parse with lxml, walk into tuples, executemany into plain tables: one transaction."""
    # Children import what they need; the parent stays lean (see module doc).
    import sqlite3

    from lxml import etree

    t0 = time.perf_counter()
    root = etree.fromstring(xml.read_bytes())
    tables: list[tuple[str, tuple[str, ...], list[tuple[str, ...]]]] = []
    for t in root.iterchildren("table"):
        fields_el, *records = t
        fields = tuple(str(c.tag) for c in fields_el)
        rows = [tuple((c.text or "").strip() for c in r) for r in records]
        tables.append((t.get("name") or "", fields, rows))
    del root
    t_parse = time.perf_counter()

    by_name = {name: rows for name, _fields, rows in tables}
    robot_ids = {r[0]: i + 1 for i, r in enumerate(by_name["RPD_list"])}
    robot_rows = [(rid, name, rid - 1) for name, rid in robot_ids.items()]
    param_rows: list[tuple[int, int, str, str]] = []
    settings_rows: list[tuple[int, int, str, str, str]] = []
    entry_rows: list[tuple[Any, ...]] = []
    device_rows: list[tuple[Any, ...]] = []
    devices_of: dict[int, int] = {}
    for name, _fields, rows in tables:
        parts = name.split(":")
        if len(parts) == 2 and parts[1] == "global_params":
            rid = robot_ids[parts[0]]
            param_rows += [(rid, i, k, v) for i, (k, v) in enumerate(rows)]
        elif len(parts) == 3:
            rid = robot_ids[parts[0]]
            sid = len(settings_rows) + 1
            settings_rows.append((sid, rid, parts[1], parts[2], rows[0][0]))
            entries = _naive_entries(rows[0][0])
            entry_rows += [(sid, *e) for e in entries]
            if parts[1].startswith("HAD_"):
                pose = [0.0] * 6
                for _n, _sect, key, _value, num in entries:
                    if key in _POSE and num is not None:
                        pose[_POSE[key]] = num
                n = devices_of[rid] = devices_of.get(rid, 0) + 1
                device_rows.append(
                    (rid, n, n - 1, parts[1][4:].lower(), *pose, parts[1], parts[2], True)
                )
    del tables, by_name
    t_rows = time.perf_counter()

    conn = sqlite3.connect(db, isolation_level=None)
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA journal_mode = WAL").fetchall()
    conn.execute("PRAGMA synchronous = FULL")
    conn.execute("BEGIN IMMEDIATE")
    for ddl in BASELINE_DDL:
        conn.execute(ddl)
    conn.executemany("INSERT INTO robot (id, name, position) VALUES (?, ?, ?)", robot_rows)
    conn.executemany(
        "INSERT INTO global_param (robot_id, position, name, value) VALUES (?, ?, ?, ?)",
        param_rows,
    )
    conn.executemany(
        "INSERT INTO module_settings (id, robot_id, module, alias, config) VALUES (?, ?, ?, ?, ?)",
        settings_rows,
    )
    conn.executemany(
        "INSERT INTO settings_entry (settings_id, line, section, key, value, value_num) "
        "VALUES (?, ?, ?, ?, ?, ?)",
        entry_rows,
    )
    conn.executemany(
        "INSERT INTO logical_device (robot_id, device_id, position, type, x, y, z, yaw, pitch,"
        " roll, module, alias, inferred) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        device_rows,
    )
    conn.execute("COMMIT")
    conn.close()
    t_end = time.perf_counter()
    return {
        "seconds": t_end - t0,
        "stages": {
            "parse + walk": t_parse - t0,
            "rows": t_rows - t_parse,
            "sqlite": t_end - t_rows,
        },
    }


def rpdstore_import(xml: Path, db: Path) -> dict[str, Any]:
    """``open_store(db).import_file(xml)``: what a user runs."""
    from rpdstore.store import open_store

    t0 = time.perf_counter()
    with open_store(db) as store:
        summary = store.import_file(xml)
    return {"seconds": time.perf_counter() - t0, "summary": str(summary)}


#: Library calls the breakdown times inside ``pipeline.import_file`` (those it makes).
PIPELINE_STAGES = ("read_legacy", "document_to_fleet", "read_fleet", "save_fleet")


def rpdstore_breakdown(xml: Path, db: Path) -> dict[str, Any]:
    """``pipeline.import_file`` with the library calls it makes timed, and RSS after each."""
    from _timing import instrumented, rss_mb

    from rpdstore import pipeline
    from rpdstore.store import open_store

    stages: dict[str, float] = {}
    rss: dict[str, tuple[float, float]] = {"start": rss_mb()}
    with open_store(db) as store:
        t = time.perf_counter()
        engine = store.engine(write=True)
        stages["create store (migrate)"] = time.perf_counter() - t
        with instrumented(pipeline, PIPELINE_STAGES) as timed:
            t = time.perf_counter()
            pipeline.import_file(engine, xml)
            total = time.perf_counter() - t
    stages.update(timed.seconds)
    stages["commit and the rest"] = total - sum(timed.seconds.values())
    rss.update(timed.rss)
    return {"seconds": sum(stages.values()), "stages": stages, "rss": rss}


def rpdstore_document_path(xml: Path, db: Path) -> dict[str, Any]:
    """``read_legacy`` then ``document_to_fleet``: the whole-document read, timed directly.

    (The import streams plain XML through ``read_fleet`` instead; this is the
    path of files that cannot be streamed, and of every reader of documents.)
    """
    from _timing import rss_mb

    from rpdstore.importers.csimpledb.files import read_legacy
    from rpdstore.importers.csimpledb.mapping import document_to_fleet
    from rpdstore.pipeline import gc_paused

    stages: dict[str, float] = {}
    rss: dict[str, tuple[float, float]] = {"start": rss_mb()}
    with gc_paused():  # as import_file runs
        t = time.perf_counter()
        legacy = read_legacy(xml)
        stages["read_legacy"] = time.perf_counter() - t
        rss["read_legacy"] = rss_mb()
        t = time.perf_counter()
        document_to_fleet(legacy.document)
        stages["document_to_fleet"] = time.perf_counter() - t
        rss["document_to_fleet"] = rss_mb()
    return {"seconds": sum(stages.values()), "stages": stages, "rss": rss}


def rpdstore_profile(xml: Path, db: Path) -> dict[str, Any]:
    """The import under cProfile; the top functions by own time go to stderr."""
    import cProfile
    import pstats

    import rpdstore.store  # noqa: F401 - module imports are not the import's cost

    profile = cProfile.Profile()
    result = profile.runcall(rpdstore_import, xml, db)
    pstats.Stats(profile, stream=sys.stderr).sort_stats("tottime").print_stats(PROFILE_TOP)
    return result


PROFILE_TOP = 25


def baseline_import_nogc(xml: Path, db: Path) -> dict[str, Any]:
    """The baseline with the cyclic GC paused, as rpdstore's import pauses it."""
    gc.disable()
    try:
        return baseline_import(xml, db)
    finally:
        gc.enable()


CHILDREN = {
    "baseline": baseline_import,
    "baseline-nogc": baseline_import_nogc,
    "rpdstore": rpdstore_import,
    "breakdown": rpdstore_breakdown,
    "document": rpdstore_document_path,
    "profile": rpdstore_profile,
}


def child_main(kind: str, xml: Path, db: Path) -> None:
    result = CHILDREN[kind](xml, db)
    result["self_maxrss_kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    result["self_peak_mb"] = peak_mb()  # this image's own high-water mark (_timing)
    print(json.dumps(result))


# -- parent side: orchestration ----------------------------------------------------


@dataclass(frozen=True)
class ChildRun:
    result: dict[str, Any]
    maxrss_mb: float  # the child's own peak RSS (VmHWM), else ru_maxrss from os.wait4


def run_child(kind: str, xml: Path, db: Path) -> ChildRun:
    """Run ``kind`` in a fresh interpreter; its JSON result and its own peak RSS."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", kind, str(xml), str(db)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    out = proc.stdout.read()
    proc.stdout.close()
    _pid, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"child {kind!r} failed with exit code {proc.returncode}")
    result = json.loads(out.strip().splitlines()[-1])
    # ru_maxrss starts at the parent's high-water mark (Linux carries it across
    # exec); the child's own VmHWM does not, so it is the figure where we have it.
    return ChildRun(result, result.get("self_peak_mb") or usage.ru_maxrss / 1024)


def count_rows(db: Path) -> dict[str, int]:
    import sqlite3

    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return {t: conn.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in ROW_TABLES}
    finally:
        conn.close()


def remove_db(db: Path) -> None:
    for suffix in ("", "-wal", "-shm", "-journal"):
        Path(f"{db}{suffix}").unlink(missing_ok=True)


def spread(values: list[float], digits: int = 2) -> str:
    """``min-max`` of ``values`` (one value if there is one)."""
    lo, hi = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return lo if lo == hi else f"{lo}-{hi}"


def bench(n: int, repeat: int, workdir: Path, *, profile: bool = False) -> None:
    xml = workdir / f"fleet-{n}.xml"
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, str(HERE / "fleet.py"), str(n), str(xml)],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    gen = time.perf_counter() - t
    size_mb = xml.stat().st_size / 1e6
    print(f"import benchmark: {n:,} robots, {size_mb:.1f} MB of XML (generated in {gen:.1f} s)")

    kinds = ("baseline", "baseline-nogc", "rpdstore")
    times: dict[str, list[float]] = {k: [] for k in kinds}
    rss: dict[str, list[float]] = {k: [] for k in kinds}
    ratios: list[float] = []
    rows_of: dict[str, dict[str, int]] = {}
    last: dict[str, ChildRun] = {}
    for i in range(repeat):
        # Rotate which goes first, so none always gets the colder (or busier) machine.
        for kind in kinds[i % 3 :] + kinds[: i % 3]:
            db = workdir / f"{kind}.sqlite"
            remove_db(db)
            run = last[kind] = run_child(kind, xml, db)
            rows_of[kind] = count_rows(db)
            remove_db(db)
            times[kind].append(run.result["seconds"])
            rss[kind].append(run.maxrss_mb)
        ratios.append(times["rpdstore"][-1] / times["baseline"][-1])
        b, g = last["baseline"], last["baseline-nogc"]
        stages = ", ".join(f"{k} {v:.2f}" for k, v in b.result["stages"].items())
        print(
            f"run {i + 1}: baseline {b.result['seconds']:.2f} s ({stages}; peak RSS "
            f"{b.maxrss_mb:.0f} MB), gc paused {g.result['seconds']:.2f} s | rpdstore "
            f"{times['rpdstore'][-1]:.2f} s (peak RSS {rss['rpdstore'][-1]:.0f} MB) | "
            f"ratio {ratios[-1]:.2f}x ({times['rpdstore'][-1] / g.result['seconds']:.2f}x)"
        )
    print(f"rpdstore: {last['rpdstore'].result['summary']}")
    rpd_rows = rows_of["rpdstore"]
    for kind in kinds:
        if rows_of[kind] != rpd_rows:
            print(f"WARNING: row counts differ: {kind} {rows_of[kind]}, rpdstore {rpd_rows}")
    rows = sum(rpd_rows.values())
    print(
        "rows written: "
        + ", ".join(f"{t} {c:,}" for t, c in rpd_rows.items())
        + f" (total {rows:,}; baseline {sum(rows_of['baseline'].values()):,})"
    )

    breakdowns: dict[str, ChildRun] = {}
    for kind, title in (
        ("breakdown", "rpdstore import_file breakdown"),
        ("document", "whole-document read, called directly"),
    ):
        db = workdir / f"{kind}.sqlite"
        remove_db(db)
        bd = breakdowns[kind] = run_child(kind, xml, db)
        remove_db(db)
        print(
            f"{title} (separate run, {bd.result['seconds']:.2f} s, peak RSS {bd.maxrss_mb:.0f} MB):"
        )
        for stage, secs in bd.result["stages"].items():
            cur, hwm = bd.result["rss"].get(stage, (None, None))
            mem = f"   RSS after {cur:.0f} MB (high-water {hwm:.0f} MB)" if cur is not None else ""
            print(f"  {stage:<24} {secs:7.2f} s{mem}")

    if profile:
        db = workdir / "profile.sqlite"
        remove_db(db)
        print(f"cProfile of the rpdstore import, top {PROFILE_TOP} by own time (on stderr):")
        sys.stdout.flush()
        prof = run_child("profile", xml, db)
        remove_db(db)
        print(f"  (profiled import took {prof.result['seconds']:.2f} s)")

    base_s, nogc_s, rpd_s = times["baseline"], times["baseline-nogc"], times["rpdstore"]
    best_ratio = min(rpd_s) / min(base_s)
    nogc_ratio = min(rpd_s) / min(nogc_s)
    peak = max(rss["rpdstore"])
    parent = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"baseline {spread(base_s)} s (gc paused {spread(nogc_s)} s), rpdstore {spread(rpd_s)} s")
    print(
        f"ratio {spread(ratios)}x per run, best/best {best_ratio:.2f}x "
        f"(target <= {RATIO_TARGET}x) {'OK' if best_ratio <= RATIO_TARGET else 'MISSED'}; "
        f"against the gc-paused baseline {nogc_ratio:.2f}x"
    )
    print(
        f"rpdstore peak RSS {spread(rss['rpdstore'], 0)} MB (target <= {RSS_TARGET_MB:.0f} MB) "
        f"{'OK' if peak <= RSS_TARGET_MB else 'MISSED'}; baseline {spread(rss['baseline'], 0)} MB;"
        f" parent {parent:.0f} MB"
    )
    print(
        f"RESULT n={n} xml_mb={size_mb:.1f} baseline_s={min(base_s):.3f} "
        f"baseline_nogc_s={min(nogc_s):.3f} rpdstore_s={min(rpd_s):.3f} "
        f"ratio={best_ratio:.3f} ratio_nogc={nogc_ratio:.3f} rows={rows} "
        f"rpdstore_peak_rss_mb={peak:.0f} baseline_peak_rss_mb={max(rss['baseline']):.0f} "
        + " ".join(
            f"{stage}_s={secs:.3f}"
            for stage, secs in breakdowns["breakdown"].result["stages"].items()
            if stage in PIPELINE_STAGES
        )
        + " "
        + " ".join(
            f"direct_{stage}_s={secs:.3f}"
            for stage, secs in breakdowns["document"].result["stages"].items()
        )
    )


def main() -> None:
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        child_main(sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4]))
        return
    ap = argparse.ArgumentParser(description="Time rpdstore's XML import against raw lxml+sqlite3.")
    ap.add_argument("n", nargs="?", type=int, default=20000, help="robots (default 20000)")
    ap.add_argument("--repeat", type=int, default=1, help="measured pairs of runs (default 1)")
    ap.add_argument("--keep", type=Path, help="work in this folder and keep the XML file")
    ap.add_argument("--profile", action="store_true", help="also profile the import (cProfile)")
    args = ap.parse_args()
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
        bench(args.n, args.repeat, args.keep, profile=args.profile)
    else:
        with tempfile.TemporaryDirectory(prefix="rpdbench-") as tmp:
            bench(args.n, args.repeat, Path(tmp), profile=args.profile)


if __name__ == "__main__":
    main()
