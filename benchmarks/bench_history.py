"""The editor's fleet-wide history at scale (issue 14 part 4): server time and size of
``/history`` and ``/changesets/N`` pages.

usage: bench_history.py [N] [--changesets C] [--requests K] [--pg URL]

Builds an N-robot store (default 20,000; ``fleet.py``'s synthetic fleet, one
import changeset), then C more changesets (default 5,000) in one transaction,
each touching 1 to 3 robots as an edit records them (their state before), by
one of five actors, spread over 90 days.  Then, in process (FastAPI's test
client: the server's time, no network), the median of K requests (default 20)
and the page size for: the newest page, a robot's history, an actor's, a date
range, a page deep in the history, the import changeset (its first part of
robots), one robot's part of it, and a recent small changeset.
"""

from __future__ import annotations

import argparse
import random
import statistics
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

from _timing import Peak, peak_rss
from fastapi.testclient import TestClient
from fleet import make_store, robot_names
from sqlalchemy import create_engine, update

from rpdstore.db import engine as db_engine
from rpdstore.db import history as db_history
from rpdstore.server import asgi
from rpdstore.store import Store, open_store

ACTORS = ("alice", "bob", "carol", "dave", "erin")


def add_history(store: Store, n_robots: int, changesets: int, seed: int = 7) -> None:
    rnd = random.Random(seed)
    names = robot_names(n_robots)
    start = datetime(2026, 1, 1, tzinfo=UTC)
    with db_engine.write_transaction(store.engine(write=True)) as conn:
        for i in range(changesets):
            rec = db_history.Recorder()
            rec.robots(conn, rnd.sample(names, rnd.randint(1, 3)))
            cs = rec.commit(conn, command="edit", actor=rnd.choice(ACTORS), message=f"tune {i}")
            at = start + timedelta(days=90 * i / changesets)
            conn.execute(
                update(db_history.changeset_t)
                .where(db_history.changeset_t.c.id == cs)
                .values(created_at=at)
            )


def measure(client: TestClient, url: str, k: int) -> tuple[float, int, int, Peak]:
    """Median milliseconds, size in bytes, status and peak RSS of GET ``url`` (the app
    runs in this process: its peak, reset first; ``_timing``)."""
    with peak_rss() as peak:
        r = client.get(url)
        times = []
        for _ in range(k):
            t = time.perf_counter()
            r = client.get(url)
            times.append(time.perf_counter() - t)
    return statistics.median(times) * 1000, len(r.content), r.status_code, peak


def run(url: str, n: int, changesets: int, k: int, xml: Path) -> None:
    t = time.perf_counter()
    make_store(url, n, xml)
    with open_store(url) as store:
        add_history(store, n, changesets)
        print(
            f"store: {n:,} robots, {changesets + 1:,} changesets ({time.perf_counter() - t:.0f} s)"
        )
        top = store.revision()
        pages = {
            "newest page": "/history",
            "one robot": "/history?robot=R00042",
            "one actor": "/history?actor=carol",
            "a week": "/history?from=2026-02-01&to=2026-02-07",
            "deep page": f"/history?before={top // 3}",
            "import changeset, part 1": "/changesets/1",
            "import changeset, one robot": "/changesets/1?robot=R00042",
            "recent changeset": f"/changesets/{top - 1}",
        }
        app = asgi(store, "127.0.0.1", 8642, "x" * 43)
        with TestClient(app, base_url="http://127.0.0.1:8642") as client:
            for label, path in pages.items():
                ms, size, status, peak = measure(client, path, k)
                print(
                    f"  {label:30} {ms:7.1f} ms  {size / 1024:7.1f} KB  {peak}  ({status}) {path}"
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, nargs="?", default=20_000)
    ap.add_argument("--changesets", type=int, default=5_000)
    ap.add_argument("--requests", type=int, default=20)
    ap.add_argument("--pg", help="a PostgreSQL URL: measure there too (a fresh schema)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        xml = Path(tmp) / "fleet.xml"
        print("SQLite")
        run(str(Path(tmp) / "fleet.sqlite"), args.n, args.changesets, args.requests, xml)
        if args.pg:
            schema = f"bench_history_{uuid.uuid4().hex[:8]}"
            admin = create_engine(args.pg, isolation_level="AUTOCOMMIT")
            with admin.connect() as conn:
                conn.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
            sep = "&" if "?" in args.pg else "?"
            try:
                print("PostgreSQL")
                url = f"{args.pg}{sep}options=-csearch_path%3D{schema}"
                run(url, args.n, args.changesets, args.requests, xml)
            finally:
                with admin.connect() as conn:
                    conn.exec_driver_sql(f'DROP SCHEMA "{schema}" CASCADE')
                admin.dispose()


if __name__ == "__main__":
    main()
