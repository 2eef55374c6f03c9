"""The editor's fleet page at 20,000 robots: server time and size of its pages (issue 14).

usage: bench_editor_fleet.py [N] [--repeat K] [--db URL]

Builds an N-robot store (default 20,000) itself: the fleet ``fleet.py``
generates (~10 settings tables a robot, ~230,000 logical devices inferred
from them) written straight through the import's bulk write
(``pipeline.write_import`` of the in-memory fleet, no XML), then a few
edits by three people so the last-change columns differ.  ``--db`` names an
empty store to build in instead (a PostgreSQL URL, say; it is ANALYZEd after
the build, as autovacuum would soon); default a SQLite file in a temporary
folder.

Then renders, in-process through the ASGI app (Starlette's TestClient), the
fleet page's

* first page ``/``;
* sort by last change, newest first ``/?sort=changed&desc=1``;
* filter by device type ``/?type=sonar``;
* deep page ``/?page=150`` (robots 14,901-15,000) and a deep page sorted by
  a count ``/?sort=devices&page=150``;

each cold (the first view after a write to one robot: what the page keeps per
robot brought up to date from the robots it touched) and warm (median of K,
default 9: every later view until the next write).  For each: server ms, KB,
and the ratio to the raw baseline: the same page computed in SQL alone, on
the driver's own connection in the same process (the page's 100 rows sorted
and cut by the database, their columns as correlated subqueries, and the
counts by model and device type over the filter as GROUP BYs; what the page
ran until the summary, with no SQLAlchemy, template or HTTP).  The SQL the
page itself ran is counted too.  Wall and CPU time are both shown: on SQLite
the database works in this process, so its CPU time is the server time
whatever the machine's load (the target is checked on it); on PostgreSQL
the wall time.  Targets: <= 150 ms and <= 100 KB.  Last, the bulk
edit's preview over every robot (POST /fleet/edit, ``set_param`` on all N),
which reads every robot's state.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from _timing import Peak, peak_rss
from fastapi.testclient import TestClient
from fleet import fleet_document, robot_names
from sqlalchemy import Engine, event

from rpdstore import fleet_table
from rpdstore.db.load import Source
from rpdstore.importers.csimpledb.mapping import document_to_fleet
from rpdstore.pipeline import ReadFile, write_import
from rpdstore.server import asgi
from rpdstore.store import Store, open_store

TOKEN = "z" * 43
MS_TARGET = 150.0
KB_TARGET = 100.0
PAGES = (
    ("first page", "/"),
    ("sort by last change", "/?sort=changed&desc=1"),
    ("filter by type", "/?type=sonar"),
    ("deep page", "/?page=150"),
    ("deep page by devices", "/?sort=devices&page=150"),
)
# The same pages in SQL alone (the baseline): (WHERE, ORDER BY, OFFSET).
HAS_SONAR = (
    "EXISTS (SELECT 1 FROM logical_device d WHERE d.robot_id = r.id AND lower(d.type) = 'sonar')"
)
LAST_CHANGE = (
    "(SELECT max(c.changeset_id) FROM change c WHERE c.scope = 'robot' AND c.key = r.name)"
)
DEVICES = "(SELECT count(*) FROM logical_device d WHERE d.robot_id = r.id)"
MODEL = (
    "coalesce((SELECT p.value FROM global_param p WHERE p.robot_id = r.id"
    " AND lower(p.name) = 'model' ORDER BY p.position LIMIT 1), '')"
)
IN_SQL = {
    "/": ("1 = 1", "r.position, r.id", 0),
    "/?sort=changed&desc=1": ("1 = 1", f"coalesce({LAST_CHANGE}, 0) DESC, r.position, r.id", 0),
    "/?type=sonar": (HAS_SONAR, "r.position, r.id", 0),
    "/?page=150": ("1 = 1", "r.position, r.id", 14_900),
    "/?sort=devices&page=150": ("1 = 1", f"{DEVICES}, r.position, r.id", 14_900),
}


def in_sql(url: str) -> list[tuple[str, Any]]:
    """The page ``url`` computed by the database alone: its rows, its counts."""
    where, order, offset = IN_SQL[url]
    cs = f"(SELECT cs.{{}} FROM changeset cs WHERE cs.id = {LAST_CHANGE})"
    rows = (
        f"SELECT r.name, {MODEL}, (SELECT count(*) FROM module_settings s WHERE s.robot_id = r.id),"
        f" {DEVICES}, {LAST_CHANGE}, {cs.format('created_at')}, {cs.format('actor')}"
        f" FROM robot r WHERE {where} ORDER BY {order} LIMIT 100 OFFSET {offset}"
    )
    by_model = f"SELECT {MODEL} AS m, count(*) FROM robot r WHERE {where} GROUP BY m"
    by_type = (
        "SELECT lower(d.type), count(*), count(DISTINCT d.robot_id) FROM logical_device d"
        f" JOIN robot r ON r.id = d.robot_id WHERE {where} GROUP BY lower(d.type)"
    )
    return [(q, ()) for q in (rows, by_model, by_type)]


def build(store: Store, n: int) -> float:
    """The fleet written in one bulk import, then three people's edits; seconds."""
    t = time.perf_counter()
    fleet = document_to_fleet(fleet_document(n))
    source = Source("bench-editor-fleet", "0" * 64, "xml")
    write_import(store.engine(write=True), ReadFile("-", "-", source, 0, fleet), durable=False)
    names = robot_names(n)
    store.set_param("max_speed", "0.7", robots=names[::50], actor="alice")
    store.set_param("max_speed", "0.8", robots=names[7::500], actor="bob")
    store.set_param("max_speed", "0.9", robots=[names[n // 2]], actor="carol")
    engine = store.engine(write=True)
    if engine.dialect.name == "postgresql":
        # What autovacuum does within a minute of a bulk load: without the table
        # statistics the planner guesses costs high enough to JIT-compile the page's
        # queries (~1 s each) and scans robot for 100 ids.
        with engine.begin() as conn:
            conn.exec_driver_sql("ANALYZE")
    return time.perf_counter() - t


@contextmanager
def statements(engine: Engine) -> Iterator[list[tuple[str, Any]]]:
    """The SQL (statement, parameters) the engine runs while the block does."""
    caught: list[tuple[str, Any]] = []

    def seen(conn: Any, cursor: Any, sql: str, params: Any, context: Any, many: bool) -> None:
        caught.append((sql, params))

    event.listen(engine, "before_cursor_execute", seen)
    try:
        yield caught
    finally:
        event.remove(engine, "before_cursor_execute", seen)


def clocks() -> tuple[float, float]:
    """(wall, this process's CPU) in ms: the CPU time holds on a loaded machine too."""
    return time.perf_counter() * 1000, time.process_time() * 1000


def raw_ms(engine: Engine, sql: list[tuple[str, Any]], repeat: int) -> tuple[float, float, Peak]:
    """Median (wall, CPU) ms of running ``sql`` on the driver's own connection, fetching all,
    and its peak RSS (``_timing``)."""
    walls, cpus = [], []
    raw = engine.raw_connection()
    try:
        with peak_rss() as peak:
            for _ in range(repeat):
                cur = raw.cursor()
                wall, cpu = clocks()
                for text, params in sql:
                    cur.execute(text, params)
                    if cur.description is not None:
                        cur.fetchall()
                wall2, cpu2 = clocks()
                walls.append(wall2 - wall)
                cpus.append(cpu2 - cpu)
                cur.close()
                raw.rollback()
    finally:
        raw.close()
    return statistics.median(walls), statistics.median(cpus), peak


def measure(
    client: TestClient, engine: Engine, url: str, repeat: int, write: Callable[[], None]
) -> list[str]:
    out = []
    for cold in (True, False):
        walls, cpus, size = [], [], 0
        sql: list[tuple[str, Any]] = []
        page_peak = Peak()
        for _ in range(1 if cold else repeat):
            if cold:
                write()  # a real write to one robot: the counts are brought up to date
            with statements(engine) as caught, peak_rss() as peak:
                wall, cpu = clocks()
                r = client.get(url)
                wall2, cpu2 = clocks()
            page_peak = max(page_peak, peak, key=lambda p: p.peak)
            walls.append(wall2 - wall)
            cpus.append(cpu2 - cpu)
            assert r.status_code == 200, (url, r.status_code)
            size = len(r.content)
            sql = list(caught)  # the last run's: a warm one's without the counts
        wall, cpu = statistics.median(walls), statistics.median(cpus)
        raw_wall, raw_cpu, raw_peak = raw_ms(engine, in_sql(url), 1 if cold else repeat)
        kb = size / 1024
        # On SQLite the database works in this process, so CPU time is all of it; on
        # PostgreSQL the server's share is only in the wall time.
        server = cpu if engine.dialect.name == "sqlite" else wall
        flag = "" if server <= MS_TARGET and kb <= KB_TARGET else "  << over target"
        out.append(
            f"  {'cold' if cold else 'warm'}: {wall:6.1f} ms wall {cpu:6.1f} ms CPU {kb:5.1f} KB"
            f" ({len(sql)} statements) {page_peak} | in SQL {raw_wall:6.1f} ms wall"
            f" {raw_cpu:6.1f} ms CPU {raw_peak}"
            f" | ratio {wall / raw_wall:5.2f}x wall {cpu / max(raw_cpu, 0.01):5.2f}x CPU{flag}"
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, nargs="?", default=20_000)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--db", help="an empty store to build in (default: a temporary SQLite file)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        where = args.db or str(Path(tmp) / "fleet.sqlite")
        with open_store(where) as store:
            secs = build(store, args.n)
            print(f"built {args.n:,} robots in {secs:.1f} s ({store.engine().dialect.name})")
            engine = store.engine()
            app = asgi(store, "127.0.0.1", 8642, TOKEN)
            with TestClient(app, base_url="http://127.0.0.1:8642") as client:
                fleet_table.clear_cache()
                wall, cpu = clocks()
                client.get("/")  # also: templates compiled, statements cached
                wall2, cpu2 = clocks()
                print(
                    f"first view after start (every robot's counts read): "
                    f"{wall2 - wall:.1f} ms wall {cpu2 - cpu:.1f} ms CPU"
                )
                names = store.robots()
                touches = iter(range(10**6))

                def write() -> None:
                    k = next(touches)
                    store.set_param("bench_touch", str(k), robots=[names[k % len(names)]])

                for label, url in PAGES:
                    print(f"{label} {url}")
                    for line in measure(client, engine, url, args.repeat, write):
                        print(line)
                client.post("/login", data={"token": TOKEN})
                page = client.get("/").text
                csrf = page.split('name="csrf" value="', 1)[1].split('"', 1)[0]
                form = {"csrf": csrf, "op": "set_param", "name": "max_speed", "value": "0.5"}
                t = time.perf_counter()
                r = client.post("/fleet/edit", data={**form, "action": "preview"})
                ms = (time.perf_counter() - t) * 1000
                assert r.status_code == 200 and "changes" in r.text, r.status_code
                print(
                    f"bulk edit preview over all {args.n:,} robots: {ms:.0f} ms, "
                    f"{len(r.content) / 1024:.1f} KB"
                )


if __name__ == "__main__":
    main()
