"""Reporting and device benchmark: views and reports on a big store, device poses.

usage: bench_reports.py [N] [--rounds R] [--samples K]

Builds an N-robot store (default 20,000) by importing a generated fleet (its
inventories are inferred from the HAD_* modules: ~12 devices a robot), plus
one robot ``ARM`` with a ``RPD_logical_devices`` table holding a 3-link chain
of joints (shoulder yaw, shoulder pitch, elbow pitch) carrying a camera.

* ``SELECT * FROM v_device_inventory`` through ``Store.sql`` (a read-only
  connection with the authorizer) against the same SQL on a plain ``sqlite3``
  connection; the ``device-inventory`` report (pivot included), the ``drift``
  and ``settings-key`` reports for HAD_GPS ``baud_rate``.  Best of R rounds
  (default 5).  Target: each under 1 s.
* ``Store.logical_device_pose(camera, joints)`` on the 3-link chain: median
  and p99 of K calls (default 20,000) against a raw baseline: the chain's rows
  by a recursive query on ``sqlite3`` plus the same composition
  (``rpdstore.pose.chain_pose``).  Target: median under 50 µs.
"""

from __future__ import annotations

import argparse
import functools
import gc
import sqlite3
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from _timing import Peak, peak_rss
from fleet import make_store

from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.writer import write_xml
from rpdstore.pose import Pose3D, chain_pose
from rpdstore.store import open_store

TARGET_S = 1.0
POSE_TARGET_US = 50.0

ARM_FIELDS = ("id", "type", "chaining", "base", "x", "y", "z", "yaw", "pitch", "roll", "joint")
ARM_ROWS = (
    ("1", "arm", "1", "", "0.20", "0", "0.50", "0", "0", "0", "yaw"),
    ("2", "arm", "1", "1", "0", "0", "0.10", "0", "0", "0", "pitch"),
    ("3", "arm", "1", "2", "0.40", "0", "0", "0", "0", "0", "pitch"),
    ("4", "camera", "0", "3", "0.30", "0", "0", "0", "-10", "0", ""),
)
JOINTS = {1: 30.0, 2: -20.0, 3: 45.0}

CHAIN_SQL = """
WITH RECURSIVE links(device_id, base_id, joint, x, y, z, yaw, pitch, roll) AS (
    SELECT device_id, base_id, joint, x, y, z, yaw, pitch, roll FROM logical_device
    WHERE robot_id = ? AND device_id = ?
    UNION ALL
    SELECT d.device_id, d.base_id, d.joint, d.x, d.y, d.z, d.yaw, d.pitch, d.roll
    FROM logical_device d JOIN links ON d.device_id = links.base_id WHERE d.robot_id = ?
)
SELECT * FROM links
"""


def arm_file(path: Path) -> None:
    tables = (
        LegacyTable("RPD_list", ("robot_name",), (("ARM",),)),
        LegacyTable("ARM:global_params", ("param", "value"), (("model", "Arm"),)),
        LegacyTable("ARM:RPD_logical_devices", ARM_FIELDS, ARM_ROWS),
    )
    path.write_bytes(write_xml(LegacyDocument(tables)))


def best_of(rounds: int, fn: Callable[[], Any]) -> tuple[float, Any, Peak]:
    """Best seconds of ``rounds`` calls, the last value, and the largest peak RSS of one."""
    times, out, top = [], None, Peak()
    for _ in range(rounds):
        with peak_rss() as peak:
            t = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t)
        top = max(top, peak, key=lambda p: p.peak)
    return min(times), out, top


def per_call_us(fn: Callable[[], Any], k: int) -> tuple[float, float, Peak]:
    for _ in range(200):
        fn()
    samples = []
    gc.disable()
    try:
        with peak_rss() as peak:
            for _ in range(k):
                t = time.perf_counter_ns()
                fn()
                samples.append(time.perf_counter_ns() - t)
    finally:
        gc.enable()
    samples.sort()
    return statistics.median(samples) / 1000, samples[int(0.99 * len(samples)) - 1] / 1000, peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--samples", type=int, default=20000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        db = work / "store.sqlite"
        secs = make_store(db, args.n, work / "fleet.xml")
        arm_file(work / "arm.xml")
        with open_store(db) as store:
            store.import_file(work / "arm.xml")
        print(f"store: {args.n:,} robots + ARM, imported in {secs:.2f} s")
        raw = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        with open_store(db) as store:
            inv_sql = "SELECT * FROM v_device_inventory"
            t_raw, raw_rows, p_raw = best_of(args.rounds, lambda: raw.execute(inv_sql).fetchall())
            t_inv, inv, p_inv = best_of(args.rounds, lambda: store.sql(inv_sql))
            assert len(inv.rows) == len(raw_rows)
            print(
                f"v_device_inventory: {t_inv:.3f} s for {len(inv.rows):,} rows, {p_inv} "
                f"(raw sqlite3 {t_raw:.3f} s, {p_raw}; {t_inv / t_raw:.2f}x) "
                f"[target < {TARGET_S:.0f} s: {'ok' if t_inv < TARGET_S else 'MISSED'}]"
            )
            gps = {"module": "HAD_GPS", "key": "baud_rate"}
            for name, params in (
                ("device-inventory", {}),
                ("drift", gps),
                ("settings-key", gps),
                ("fleet-summary", {}),
            ):
                t, ran, peak = best_of(args.rounds, functools.partial(store.report, name, params))
                verdict = "ok" if t < TARGET_S else "MISSED"
                print(
                    f"report {name}: {t:.3f} s, {len(ran.table.rows):,} rows, {peak} "
                    f"[target < {TARGET_S:.0f} s: {verdict}]"
                )
            rid = raw.execute("SELECT id FROM robot WHERE name = 'ARM'").fetchone()[0]

            def baseline() -> Pose3D:
                rows = raw.execute(CHAIN_SQL, (rid, 4, rid)).fetchall()
                rows.reverse()
                return chain_pose(
                    (Pose3D(*r[3:9]), r[2], JOINTS.get(r[0], 0.0) if r[2] else 0.0) for r in rows
                )

            ours = store.logical_device_pose(4, JOINTS, "ARM")
            assert ours.pose == baseline(), (ours.pose, baseline())
            assert ours.chain == (1, 2, 3, 4) and not ours.static
            med_b, p99_b, peak_b = per_call_us(baseline, args.samples)
            med, p99, peak = per_call_us(
                lambda: store.logical_device_pose(4, JOINTS, "ARM"), args.samples
            )
            print(
                f"logical_device_pose (3 joints, 4 links): median {med:.1f} µs, p99 {p99:.1f} µs, "
                f"{peak} | raw {med_b:.1f} µs (p99 {p99_b:.1f}), {peak_b} | {med / med_b:.2f}x "
                f"[target median < {POSE_TARGET_US:.0f} µs: "
                f"{'ok' if med < POSE_TARGET_US else 'MISSED'}]"
            )
        raw.close()


if __name__ == "__main__":
    main()
