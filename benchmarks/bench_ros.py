"""ROS 2 export benchmark: ``export-ros --all`` against ``export --per-robot``, and one
robot's URDF over HTTP.

usage: bench_ros.py [N] [--repeat R] [--requests K] [--no-http]

Builds an N-robot store (default 20,000; ``fleet.py``: about ten settings tables
a robot, devices inferred from its HAD_* modules), then, each as the real CLI in
its own process, into a fresh folder:

* B: ``rpdstore export --per-robot DIR`` (one legacy file per robot, all or none);
* ``rpdstore export-ros --all -o DIR`` (a folder per robot: its URDF, its static
  transforms and a parameter file per settings table, all or none; target <= 2x B);
* ``export-ros --all`` again over its own output (every file unchanged).

B and export-ros run alternately R times (default 1), each into a fresh folder,
and the best of each counts: on a shared machine an fsync-bound run's time drifts
by 2x.  Prints seconds, files written, the ratio to B and each process's peak RSS.  Then
(unless ``--no-http``) serves the store (``rpdstore serve --read-only``, pinned to
core 0, the client on core 1) and times K sequential keep-alive
``GET /api/v1/robots/{robot}/urdf`` of random robots (target p50 <= 5 ms), and the
304 of a revalidation.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import httpx
from _serving import Server, free_port, latency, serve_cmd
from _timing import rss_mb
from fleet import make_store, robot_names

#: Runs the CLI and prints its own peak RSS (VmHWM: a process's high-water mark is
#: reset by exec, while ru_maxrss carries the forking parent's across it).
_CLI = """
import sys
from rpdstore.cli import main
sys.argv = ["rpdstore", *sys.argv[1:]]
try:
    main()
finally:
    hwm = open("/proc/self/status").read().split("VmHWM:")[1].split()[0]
    print(f"VmHWM {hwm}", file=sys.stderr)
"""


def run(args: list[str]) -> tuple[float, float, str]:
    """(seconds, peak RSS MB, last output line) of ``rpdstore ARGS`` run to its end."""
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _CLI, *args], capture_output=True, text=True)
    secs = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"rpdstore {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    hwm = int(proc.stderr.rsplit("VmHWM ", 1)[1].split()[0])
    return secs, hwm / 1024, proc.stdout.strip().splitlines()[-1]


def files_under(folder: Path) -> tuple[int, int]:
    count = size = 0
    for root, _dirs, names in os.walk(folder):
        for n in names:
            count += 1
            size += os.path.getsize(os.path.join(root, n))
    return count, size


def http(db: Path, n: int, requests: int, work: Path) -> None:
    port = free_port()
    rnd = random.Random(16)
    names = robot_names(n)
    urls = [f"/api/v1/robots/{rnd.choice(names)}/urdf" for _ in range(requests)]
    with (
        Server(serve_cmd(str(db), port), port, work / "serve.log", "/api/v1/robots") as server,
        httpx.Client(base_url=server.base, headers={"Accept-Encoding": "identity"}) as client,
    ):
        p50, p99, cpu = latency(client, urls, server.pid)
        size = len(client.get(urls[0]).content)
        etag = client.get(urls[0]).headers["etag"]
        times = []
        for _ in range(1000):
            t = time.perf_counter_ns()
            r = client.get(urls[0], headers={"If-None-Match": etag})
            times.append(time.perf_counter_ns() - t)
            assert r.status_code == 304
        times.sort()
        print(
            f"GET /api/v1/robots/{{robot}}/urdf, {requests:,} requests ({size:,} bytes each):"
            f" p50 {p50:.2f} ms, p99 {p99:.2f} ms, server CPU {cpu:.2f} ms/request"
            f" (target p50 <= 5 ms)"
        )
        print(f"  304 (If-None-Match): p50 {times[len(times) // 2] / 1e6:.2f} ms")
        if server.trouble():
            print(server.tail())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("n", type=int, nargs="?", default=20_000)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--requests", type=int, default=2_000)
    ap.add_argument("--no-http", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_ros-") as tmp:
        work = Path(tmp)
        db = work / "fleet.sqlite"
        secs = make_store(db, args.n, work / "fleet.xml")
        print(f"{args.n:,} robots imported in {secs:.1f} s (machine shared: figures are noisy)")
        best_b = best_r = (float("inf"), 0.0, "")
        for i in range(args.repeat):
            b_dir, r_dir = work / f"B{i}", work / "R" if i == args.repeat - 1 else work / f"R{i}"
            best_b = min(best_b, run(["--db", str(db), "export", "--per-robot", str(b_dir)]))
            best_r = min(best_r, run(["--db", str(db), "export-ros", "--all", "-o", str(r_dir)]))
        (b, b_rss, b_said), (r, r_rss, r_said) = best_b, best_r
        b_files, b_bytes = files_under(b_dir)
        print(f"B  export --per-robot: {b:.1f} s, {b_files:,} files, {b_bytes / 1e6:.0f} MB,"
              f" peak RSS {b_rss:.0f} MB  [{b_said}]")  # fmt: skip
        r_files, r_bytes = files_under(work / "R")
        print(f"   export-ros --all:   {r:.1f} s, {r_files:,} files, {r_bytes / 1e6:.0f} MB,"
              f" peak RSS {r_rss:.0f} MB, {r / b:.2f}x B (target <= 2x)  [{r_said}]")  # fmt: skip
        u, u_rss, u_said = run(["--db", str(db), "export-ros", "--all", "-o", str(work / "R")])
        print(f"   export-ros again:   {u:.1f} s (every file unchanged), peak RSS {u_rss:.0f} MB,"
              f" {u / b:.2f}x B  [{u_said}]")  # fmt: skip
        if not args.no_http:
            http(db, args.n, args.requests, work)
    print(f"benchmark process peak RSS {rss_mb()[1]:.0f} MB")


if __name__ == "__main__":
    main()
