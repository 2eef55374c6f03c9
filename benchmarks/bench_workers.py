"""Does ``rpdstore serve --workers 2`` raise throughput on a 2-core machine?

usage: bench_workers.py [N] [--seconds S]

Builds an N-robot store (default 20,000) and serves it with ``--workers 1``
(pinned to core 0, the load generator on core 1, as bench_http.py does) and
``--workers 2`` (both cores, shared with the load generator: on two cores
there is no third for it).  wrk (Debian's package; the benchmark says so
when it is missing) sends the settings route over random (robot, module,
alias) at 16 and 64 connections; printed: requests per second and the ratio.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from _serving import Server, free_port, serve_cmd, settings_picks, settings_url
from _timing import tree_peak_mb
from bench_http import wrk
from fleet import make_store


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=20000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        db = work / "store.sqlite"
        secs = make_store(db, args.n, work / "fleet.xml")
        print(f"store: {args.n:,} robots, imported in {secs:.1f} s")
        paths = [settings_url(p) for p in settings_picks(db, 2000)]
        rates: dict[tuple[int, int], float | None] = {}
        peaks: dict[int, float] = {}
        for workers in (1, 2):
            port = free_port()
            cmd = [*serve_cmd(str(db), port), "--workers", str(workers)]
            core = 0 if workers == 1 else None
            with Server(cmd, port, work / f"serve{workers}.log", "/api/v1/robots", core=core) as s:
                for conns in (16, 64):
                    rates[(workers, conns)] = wrk(f"http://127.0.0.1:{port}", paths, conns, work)
                peaks[workers] = tree_peak_mb(s.pid)
        print(
            f"server peak RSS, its processes summed: 1 worker {peaks[1]:.0f} MB, "
            f"2 workers {peaks[2]:.0f} MB"
        )
        if any(r is None for r in rates.values()):
            print("wrk is not installed (apt-get install wrk): no figures")
            return
        for conns in (16, 64):
            one, two = rates[(1, conns)], rates[(2, conns)]
            assert one is not None and two is not None
            print(
                f"wrk {conns:>2} connections: 1 worker {one:,.0f} req/s, "
                f"2 workers {two:,.0f} req/s = {two / one:.2f}x "
                f"(on {os.cpu_count()} cores, the load generator on one of them)"
            )


if __name__ == "__main__":
    main()
