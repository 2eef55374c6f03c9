"""Layered profiles at fleet scale (issue 15): extract, a profile key edit, explain, reads.

usage: bench_profiles.py [N] [--db URL]

Builds an N-robot store (default 20,000) of copied descriptors
(``layered_fleet.py``: 4 models, 10 sites, some drift) through the import's
bulk write, then measures, against the targets of issue 15:

* ``profile extract --by model`` then ``--by site`` (4 + 10 profiles): time
  against the import's (target <= 2x), and the exported legacy file before and
  after compared byte for byte;
* a key edit in a model profile (~N/4 robots inherit it): commit time (target
  <= 2 s);
* ``explain`` of a key (target <= 5 ms), median of 50;
* ``settings_for_module`` on a layered robot against raw sqlite3 running the same
  lookup (target <= 2x, as before profiles), median of 200 (SQLite only).
"""

from __future__ import annotations

import argparse
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

from _timing import measured, peak_rss
from layered_fleet import layered_fleet

from rpdstore.db.load import Source
from rpdstore.pipeline import ReadFile, write_import
from rpdstore.store import open_store


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, nargs="?", default=20_000)
    ap.add_argument("--db", help="an empty store to build in (default: a temporary SQLite file)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        where = args.db or str(Path(tmp) / "fleet.sqlite")
        fleet = layered_fleet(args.n)
        with open_store(where) as store:
            source = Source("bench-profiles", "0" * 64, "xml")
            read = ReadFile("-", "-", source, 0, fleet)
            imported, peak = measured(lambda: write_import(store.engine(write=True), read))
            print(
                f"imported {args.n:,} robots in {imported:.1f} s, {peak} "
                f"({store.engine().dialect.name})"
            )
            before = Path(tmp) / "before.xml"
            store.export_file(before)
            total = 0.0
            for by in ("model", "site"):
                with peak_rss() as peak:
                    t = time.perf_counter()
                    done = store.extract_profiles(by)
                    secs = time.perf_counter() - t
                total += secs
                print(f"profile extract --by {by}: {secs:.1f} s, {peak}")
                for line in done.lines()[1:]:
                    print(f"  {line.strip()}")
            print(
                f"extract, both: {total:.1f} s = {total / imported:.2f}x the import (target <= 2x)"
            )
            after = Path(tmp) / "after.xml"
            store.export_file(after)
            same = before.read_bytes() == after.read_bytes()
            print(f"export before and after: {'byte-identical' if same else 'DIFFERENT'}")
            assert same
            profiles = {name: k for name, _layer, k in store.profiles()}
            model = max((p for p in profiles if p.startswith("model/")), key=profiles.__getitem__)
            with peak_rss() as peak:
                t, cpu = time.perf_counter(), time.process_time()
                edit = store.profile_set_key(
                    model, "HAD_GPS", "0", "baud_rate", "57600", section="gps"
                )
                secs, cpu = time.perf_counter() - t, time.process_time() - cpu
            # CPU beside wall: on a shared machine the wall time says more of the others.
            print(
                f"key edit in {model} ({profiles[model]:,} robots): {secs:.2f} s"
                f" ({cpu:.2f} s of CPU here), {peak}, {edit} (target <= 2 s)"
            )
            robot = store.robots()[len(store.robots()) // 2]
            times = []
            with peak_rss() as peak:
                for _ in range(50):
                    t = time.perf_counter()
                    store.explain(robot, module="HAD_GPS", alias="0", key="baud_rate")
                    times.append((time.perf_counter() - t) * 1000)
            print(
                f"explain {robot} HAD_GPS 0 baud_rate: {statistics.median(times):.2f} ms, {peak}"
                " (target <= 5 ms)"
            )
            if store.engine().dialect.name == "sqlite":
                settings_ratio(store, where, robot)


def settings_ratio(store: object, path: str, robot: str) -> None:
    from rpdstore.store import Store

    assert isinstance(store, Store)
    ours: list[float] = []
    raw: list[float] = []
    con = sqlite3.connect(path)
    q = (
        "SELECT s.config FROM module_settings s JOIN robot r ON r.id = s.robot_id"
        " WHERE r.name = ? AND s.module = ? AND s.alias = ?"
    )

    def ours_once() -> None:
        for _ in range(200):
            t = time.perf_counter()
            store.settings_for_module("HAD_GPS", "0", robot)
            ours.append(time.perf_counter() - t)

    def raw_once() -> None:
        for _ in range(200):
            t = time.perf_counter()
            con.execute(q, (robot, "HAD_GPS", "0")).fetchall()
            raw.append(time.perf_counter() - t)

    ours_peak, raw_peak = measured(ours_once)[1], measured(raw_once)[1]
    a, b = statistics.median(ours) * 1e6, statistics.median(raw) * 1e6
    print(
        f"settings_for_module: {a:.0f} µs, {ours_peak}; raw sqlite3 {b:.0f} µs, {raw_peak}: "
        f"{a / b:.2f}x (target <= 2x)"
    )


if __name__ == "__main__":
    main()
