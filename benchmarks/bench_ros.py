"""ROS 2 export benchmark: ``export-ros --all`` against ``export --per-robot``, and one
robot's URDF over HTTP.

usage: bench_ros.py [N] [--requests K] [--no-http]

Builds an N-robot store (default 20,000; ``fleet.py``: about ten settings tables
a robot, devices inferred from its HAD_* modules), then, each as the real CLI in
its own process, into a fresh folder:

* B: ``rpdstore export --per-robot DIR`` (one legacy file per robot, all or none);
* ``rpdstore export-ros --all -o DIR`` (a folder per robot: its URDF, its static
  transforms and a parameter file per settings table, all or none; target <= 2x B);
* ``export-ros --all`` again over its own output (every file unchanged).

Prints seconds, files written, the ratio to B and each process's peak RSS.  Then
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
from _serving import Server, free_port, latency, rpdstore_cli, serve_cmd
from _timing import rss_mb
from fleet import make_store, robot_names


def run(cmd: list[str]) -> tuple[float, float, str]:
    """(seconds, peak RSS MB, last output line) of ``cmd`` run to its end."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    assert proc.stdout is not None
    out = proc.stdout.read().decode(errors="replace")
    _pid, status, usage = os.wait4(proc.pid, 0)
    secs = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{out}")
    return secs, usage.ru_maxrss / 1024, out.strip().splitlines()[-1]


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
    ap.add_argument("--requests", type=int, default=2_000)
    ap.add_argument("--no-http", action="store_true")
    args = ap.parse_args()
    cli = rpdstore_cli()
    with tempfile.TemporaryDirectory(prefix="bench_ros-") as tmp:
        work = Path(tmp)
        db = work / "fleet.sqlite"
        secs = make_store(db, args.n, work / "fleet.xml")
        print(f"{args.n:,} robots imported in {secs:.1f} s (machine shared: figures are noisy)")
        b, b_rss, b_said = run([cli, "--db", str(db), "export", "--per-robot", str(work / "B")])
        b_files, b_bytes = files_under(work / "B")
        print(f"B  export --per-robot: {b:.1f} s, {b_files:,} files, {b_bytes / 1e6:.0f} MB,"
              f" peak RSS {b_rss:.0f} MB  [{b_said}]")  # fmt: skip
        r, r_rss, r_said = run([cli, "--db", str(db), "export-ros", "--all", "-o", str(work / "R")])
        r_files, r_bytes = files_under(work / "R")
        print(f"   export-ros --all:   {r:.1f} s, {r_files:,} files, {r_bytes / 1e6:.0f} MB,"
              f" peak RSS {r_rss:.0f} MB, {r / b:.2f}x B (target <= 2x)  [{r_said}]")  # fmt: skip
        u, u_rss, u_said = run([cli, "--db", str(db), "export-ros", "--all", "-o", str(work / "R")])
        print(f"   export-ros again:   {u:.1f} s (every file unchanged), peak RSS {u_rss:.0f} MB,"
              f" {u / b:.2f}x B  [{u_said}]")  # fmt: skip
        if not args.no_http:
            http(db, args.n, args.requests, work)
    print(f"benchmark process peak RSS {rss_mb()[1]:.0f} MB")


if __name__ == "__main__":
    main()
