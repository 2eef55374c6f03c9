"""HTTP benchmark: ``rpdstore serve`` against a minimal Starlette + uvicorn baseline B.

usage: bench_http.py [N] [--requests K]

Builds an N-robot store (default 20,000), then serves it twice on 127.0.0.1,
each server pinned to core 0 (``taskset``) and the client on core 1:

* B: a Starlette app with one route reading one ``config`` row from the SQLite
  file with ``sqlite3`` (robot id known), no middleware;
* rpdstore: ``GET /api/v1/settings/{module}/{alias}?robot=NAME``, the same row.

K sequential keep-alive requests (default 5,000) over random existing
(robot, module, alias), after a warm-up; per request: latency (p50, p99), and
the server's CPU time (utime + stime of its process, from /proc).  Also a 304
(``If-None-Match``), the long-poll wake-up after a commit, the editor's robot
page (``GET /robots/NAME``, target p50 <= 20x B's), and, with ``wrk``
installed, throughput at 1 and 16 connections over the same mix of URLs
(target at 16: >= 0.35x B's).
"""

from __future__ import annotations

import argparse
import os
import random
import re
import shutil
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
from fleet import make_store

from rpdstore.store import open_store

BASELINE_APP = textwrap.dedent(
    """
    import sqlite3, sys
    from starlette.applications import Starlette
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    conn = sqlite3.connect(sys.argv[1], check_same_thread=False)

    async def settings(request):
        row = conn.execute(
            "SELECT config FROM module_settings WHERE robot_id = ? AND module = ? AND alias = ?",
            (int(request.query_params["rid"]), request.path_params["module"],
             request.path_params["alias"]),
        ).fetchone()
        return JSONResponse({"config": row[0]})

    app = Starlette(routes=[Route("/s/{module}/{alias}", settings)])
    if __name__ == "__main__":
        import uvicorn
        uvicorn.run(app, host="127.0.0.1", port=int(sys.argv[2]), log_level="warning")
    """
)

OURS_APP = textwrap.dedent(
    """
    import sys
    import uvicorn
    from rpdstore.server import asgi
    from rpdstore.store import open_store

    store = open_store(sys.argv[1])
    store.robots()
    port = int(sys.argv[2])
    uvicorn.run(asgi(store, "127.0.0.1", port), host="127.0.0.1", port=port, log_level="warning")
    """
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start(script: Path, db: Path, port: int) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, str(script), str(db), str(port)]
    if Path("/usr/bin/taskset").exists():
        cmd = ["taskset", "-c", "0", *cmd]
    proc = subprocess.Popen(cmd)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return proc
        except OSError:
            time.sleep(0.1)
    proc.kill()
    raise SystemExit(f"server {script.name} did not start")


def run(client: httpx.Client, urls: list[str], pid: int) -> tuple[float, float, float]:
    for u in urls[:300]:
        client.get(u)
    times = []
    cpu0 = cpu_seconds(pid)
    for u in urls:
        t = time.perf_counter_ns()
        r = client.get(u)
        times.append(time.perf_counter_ns() - t)
        assert r.status_code == 200, (u, r.status_code, r.text)
    cpu = (cpu_seconds(pid) - cpu0) / len(urls)
    times.sort()
    return statistics.median(times) / 1e6, times[int(0.99 * len(times)) - 1] / 1e6, cpu * 1e3


def extras(
    client: httpx.Client, url: str, db: Path, robot: str, args: argparse.Namespace
) -> dict[str, tuple[float, float, float]]:
    """A 304's latency, and how soon a long-poll wakes after a commit (ms)."""
    etag = client.get(url).headers["etag"]
    times = []
    for _ in range(args.requests):
        t = time.perf_counter_ns()
        r = client.get(url, headers={"If-None-Match": etag})
        times.append(time.perf_counter_ns() - t)
        assert r.status_code == 304
    since = int(client.get("/api/v1/changes").json()["revision"])
    woke: list[float] = []

    def poll() -> None:
        client.get("/api/v1/changes", params={"since": since, "wait": 10}, timeout=20)
        woke.append(time.perf_counter())

    waiter = threading.Thread(target=poll)
    waiter.start()
    time.sleep(0.5)
    with open_store(db) as store:
        store.set_param("bench", "1", robots=[robot])
        committed = time.perf_counter()
    waiter.join()
    return {
        "304": (statistics.median(times) / 1e6, 0.0, 0.0),
        "wake": ((woke[0] - committed) * 1e3, 0.0, 0.0),
    }


WRK_SCRIPT = """
local paths = {%s}
local i = 0
request = function()
  i = i %% #paths + 1
  return wrk.format("GET", paths[i])
end
"""


def wrk(base: str, paths: list[str], connections: int, work: Path) -> float | None:
    """Requests per second from wrk (None without wrk), client threads on core 1."""
    exe = shutil.which("wrk")
    if exe is None:
        return None
    script = work / "paths.lua"
    script.write_text(WRK_SCRIPT % ", ".join(f'"{p}"' for p in paths[:2000]))
    cmd = [exe, "-t1", f"-c{connections}", "-d5s", "-s", str(script), base]
    if Path("/usr/bin/taskset").exists():
        cmd = ["taskset", "-c", "1", *cmd]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    match = re.search(r"Requests/sec:\s+([0-9.]+)", out)
    if match is None or "Non-2xx" in out:
        raise SystemExit(f"wrk gave no clean figure:\n{out}")
    return float(match.group(1))


def robot_page(client: httpx.Client, names: list[str]) -> float:
    """p50 of the editor's robot page, ms."""
    for n in names[:50]:
        client.get(f"/robots/{n}")
    times = []
    for n in names:
        t = time.perf_counter_ns()
        r = client.get(f"/robots/{n}")
        times.append(time.perf_counter_ns() - t)
        assert r.status_code == 200 and "topview" in r.text, (n, r.status_code)
    return statistics.median(times) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=20000)
    ap.add_argument("--requests", type=int, default=5000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        db = work / "store.sqlite"
        secs = make_store(db, args.n, work / "fleet.xml")
        print(f"store: {args.n:,} robots, imported in {secs:.1f} s")
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {1})  # the client on core 1, the servers on core 0
        raw = sqlite3.connect(db)
        rows = raw.execute(
            "SELECT r.id, r.name, s.module, s.alias FROM module_settings s "
            "JOIN robot r ON r.id = s.robot_id"
        ).fetchall()
        raw.close()
        rnd = random.Random(1)
        picks = [rnd.choice(rows) for _ in range(args.requests)]
        (work / "baseline.py").write_text(BASELINE_APP)
        (work / "ours.py").write_text(OURS_APP)
        results: dict[str, tuple[float, float, float]] = {}
        routes: list[tuple[str, Path, Callable[[tuple[Any, ...]], str]]] = [
            ("B", work / "baseline.py", lambda p: f"/s/{p[2]}/{p[3]}?rid={p[0]}"),
            (
                "rpdstore",
                work / "ours.py",
                lambda p: f"/api/v1/settings/{p[2]}/{p[3]}?robot={p[1]}",
            ),
        ]
        rates: dict[tuple[str, int], float | None] = {}
        for name, script, make in routes:
            port = free_port()
            proc = start(script, db, port)
            base = f"http://127.0.0.1:{port}"
            try:
                with httpx.Client(base_url=base) as client:
                    results[name] = run(client, [make(p) for p in picks], proc.pid)
                    if name == "rpdstore":
                        results.update(extras(client, make(picks[0]), db, picks[0][1], args))
                        names = [p[1] for p in picks[:500]]
                        results["page"] = (robot_page(client, names), 0.0, 0.0)
                for conns in (1, 16):
                    rates[(name, conns)] = wrk(base, [make(p) for p in picks], conns, work)
            finally:
                proc.terminate()
                proc.wait()
        b50, b99, bcpu = results["B"]
        o50, o99, ocpu = results["rpdstore"]
        print(f"B         p50 {b50:.3f} ms  p99 {b99:.3f} ms  server CPU {bcpu:.3f} ms/request")
        print(f"rpdstore  p50 {o50:.3f} ms  p99 {o99:.3f} ms  server CPU {ocpu:.3f} ms/request")
        print(
            f"ratios: CPU {ocpu / bcpu:.2f}x (target <= 2), p50 {o50 / b50:.2f}x (<= 2.5), "
            f"p99 {o99 / b99:.2f}x (<= 3, and {o99:.2f} ms <= 10 ms)"
        )
        print(f"304 p50 {results['304'][0]:.3f} ms (the 200: {o50:.3f} ms)")
        print(f"long-poll wake-up {results['wake'][0]:.1f} ms after the commit (target <= 50 ms)")
        page = results["page"][0]
        print(f"robot page p50 {page:.3f} ms = {page / b50:.1f}x B's p50 (target <= 20x)")
        for conns in (1, 16):
            b, o = rates[("B", conns)], rates[("rpdstore", conns)]
            if b is None or o is None:
                print(f"wrk not installed: no {conns}-connection throughput")
                continue
            target = " (target >= 0.35)" if conns == 16 else ""
            print(
                f"wrk {conns:>2} connections: B {b:,.0f} req/s, rpdstore {o:,.0f} req/s, "
                f"{o / b:.2f}x{target}"
            )


if __name__ == "__main__":
    main()
