"""HTTP benchmark: ``rpdstore serve`` against a minimal Starlette + uvicorn baseline B.

usage: bench_http.py [N] [--requests K] [--no-fleet] [fleet options: see bench_fleet_http.py]

Builds an N-robot store (default 20,000), then serves it twice on 127.0.0.1,
each server pinned to core 0 (``taskset``) and the client on core 1:

* B: a Starlette app with one route reading one ``config`` row from the SQLite
  file with ``sqlite3`` (robot id known), no middleware;
* rpdstore: the real CLI, ``rpdstore --db STORE serve --port P --read-only``,
  ``GET /api/v1/settings/{module}/{alias}?robot=NAME``, the same row.

K sequential keep-alive requests (default 5,000) over random existing
(robot, module, alias), after a warm-up; per request: latency (p50, p99), and
the server's CPU time (utime + stime of its process, from /proc).  Also a 304
(``If-None-Match``), the long-poll wake-up after a commit, the editor's robot
page (``GET /robots/NAME``, target p50 <= 20x B's), and, with ``wrk``
installed, throughput at 1 and 16 connections over the same mix of URLs
(target at 16: >= 0.35x B's).

Then, unless ``--no-fleet``, the fleet-scale figures of ``bench_fleet_http.py``
on the same store (idle /changes waiters: server CPU, RSS, the settings route
beside them, one write waking them all; ``--waiters``, ``--busy``, ``--pg`` ...).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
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

import bench_fleet_http
import httpx
from _longpoll import raise_nofile
from _serving import CLIENT_CORE, Server, free_port, latency, pinned, serve_cmd, settings_picks
from _timing import peak_mb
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
    cmd = pinned([exe, "-t1", f"-c{connections}", "-d5s", "-s", str(script), base], CLIENT_CORE)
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
    ap.add_argument("--no-fleet", action="store_true", help="skip bench_fleet_http's figures")
    bench_fleet_http.add_arguments(ap)
    args = ap.parse_args()
    raise_nofile()  # before any server or client starts: children inherit it
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        db, xml = work / "store.sqlite", work / "fleet.xml"
        secs = make_store(db, args.n, xml)
        print(f"store: {args.n:,} robots, imported in {secs:.1f} s")
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {CLIENT_CORE})  # the client on core 1, the servers on core 0
        picks = settings_picks(db, args.requests)
        (work / "baseline.py").write_text(BASELINE_APP)
        results: dict[str, tuple[float, float, float]] = {}
        routes: list[tuple[str, Callable[[int], list[str]], Callable[[tuple[Any, ...]], str]]] = [
            (
                "B",
                lambda port: [sys.executable, str(work / "baseline.py"), str(db), str(port)],
                lambda p: f"/s/{p[2]}/{p[3]}?rid={p[0]}",
            ),
            (
                "rpdstore",
                lambda port: serve_cmd(str(db), port),
                lambda p: f"/api/v1/settings/{p[2]}/{p[3]}?robot={p[1]}",
            ),
        ]
        rates: dict[tuple[str, int], float | None] = {}
        peaks: dict[str, float] = {}
        for name, cmd, make in routes:
            port = free_port()
            with Server(cmd(port), port, work / f"{name}.log") as server:
                with httpx.Client(base_url=server.base) as client:
                    results[name] = latency(client, [make(p) for p in picks], server.pid)
                    if name == "rpdstore":
                        results.update(extras(client, make(picks[0]), db, picks[0][1], args))
                        names = [p[1] for p in picks[:500]]
                        results["page"] = (robot_page(client, names), 0.0, 0.0)
                for conns in (1, 16):
                    rates[(name, conns)] = wrk(server.base, [make(p) for p in picks], conns, work)
                peaks[name] = peak_mb(server.pid)  # its high-water mark, all the above done
            if trouble := server.trouble():
                print(f"server {name}: its log holds errors; its end:\n{trouble}")
        b50, b99, bcpu = results["B"]
        o50, o99, ocpu = results["rpdstore"]
        print(f"B         p50 {b50:.3f} ms  p99 {b99:.3f} ms  server CPU {bcpu:.3f} ms/request")
        print(f"rpdstore  p50 {o50:.3f} ms  p99 {o99:.3f} ms  server CPU {ocpu:.3f} ms/request")
        print(
            f"server peak RSS: B {peaks['B']:.0f} MB, rpdstore {peaks['rpdstore']:.0f} MB "
            f"({peaks['rpdstore'] / peaks['B']:.2f}x)"
        )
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
        if not args.no_fleet:
            bench_fleet_http.fleet_section(db, xml, args, work)


if __name__ == "__main__":
    main()
