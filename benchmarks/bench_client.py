"""RemoteStore over real HTTP: a cached settings read (the 304 path) and a cold one.

usage: bench_client.py [N] [--requests K]

Builds an N-robot store (default 20,000), serves it with ``rpdstore serve``
pinned to core 0, and reads settings from this process on core 1:

* raw: ``httpx.Client.get`` of the settings route and ``json.loads`` of it (the
  baseline, in the same process);
* cold: ``RemoteStore.settings_for_module`` of K different (robot, module,
  alias), each read once (a 200, parsed);
* cached: the same K read again: each a revalidation answered 304, whose
  parsed answer the client keeps.

Printed: p50 and p99 of each, and the ratios to raw.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx
from _serving import CLIENT_CORE, Server, free_port, serve_cmd, settings_picks, settings_url
from _timing import peak_mb, peak_rss
from fleet import make_store

from rpdstore.client import RemoteStore

Pick = tuple[int, str, str, str]


def timed(read: Callable[[Pick], object], picks: list[Pick]) -> tuple[float, float]:
    """(p50, p99) in ms of ``read`` of each pick once."""
    times = []
    for pick in picks:
        t = time.perf_counter_ns()
        read(pick)
        times.append(time.perf_counter_ns() - t)
    times.sort()
    return statistics.median(times) / 1e6, times[int(0.99 * len(times)) - 1] / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=20000)
    ap.add_argument("--requests", type=int, default=3000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        db = work / "store.sqlite"
        secs = make_store(db, args.n, work / "fleet.xml")
        print(f"store: {args.n:,} robots, imported in {secs:.1f} s")
        # Distinct (robot, module, alias): a cold read is one the client never made.
        picks = list(dict.fromkeys(settings_picks(db, args.requests * 2)))[: args.requests]
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {CLIENT_CORE})
        port = free_port()
        with Server(serve_cmd(str(db), port), port, work / "serve.log", "/api/v1/robots") as s:
            with httpx.Client(base_url=s.base) as http:
                for p in picks[:200]:  # warm the server and the connection
                    http.get(settings_url(p))
                with peak_rss() as raw_peak:
                    raw = timed(lambda p: json.loads(http.get(settings_url(p)).content), picks)
            with RemoteStore(s.base, cache=len(picks) + 1) as remote:
                remote.robots()  # the connection

                def read(p: Pick) -> str:
                    return remote.settings_for_module(p[2], p[3], p[1])

                with peak_rss() as cold_peak:
                    cold = timed(read, picks)
                with peak_rss() as cached_peak:
                    cached = timed(read, picks)
            server_mb = peak_mb(s.pid)
        print(
            "client peak RSS: this process's, reset before each (_timing); "
            f"the server's: {server_mb:.0f} MB"
        )
        for name, (p50, p99), peak in (
            ("raw httpx + json", raw, raw_peak),
            ("cold", cold, cold_peak),
            ("cached", cached, cached_peak),
        ):
            print(f"{name:<17} p50 {p50:.3f} ms  p99 {p99:.3f} ms  {peak}")
        print(
            f"ratios to raw: cold p50 {cold[0] / raw[0]:.2f}x p99 {cold[1] / raw[1]:.2f}x; "
            f"cached p50 {cached[0] / raw[0]:.2f}x p99 {cached[1] / raw[1]:.2f}x "
            f"(a 304 is {cached[0] / cold[0]:.2f}x a cold read's p50)"
        )


if __name__ == "__main__":
    main()
