"""Fleet-scale HTTP benchmark (issue 12): ``rpdstore serve`` holding a fleet's idle long-polls.

usage: bench_fleet_http.py [N] [--waiters 0,100,1000,5000] [--busy 1000] [--requests K]
                           [--writes 5] [--idle-seconds 5] [--pg URL]

Builds an N-robot store (default 20,000) and serves it with the real CLI,
``rpdstore --db STORE serve --port P --read-only``, pinned to core 0; the
benchmark and its waiter process (``_longpoll.py``: raw asyncio connections,
each with one ``GET /api/v1/changes?since=REV&wait=60`` waiting, asked again
after each answer) run on core 1.  ``bench_http.py`` runs this too, after its
own figures, on the store it built.

For each number of waiters W (``--waiters``; grown in batches, never dropped):

* idle server CPU: utime + stime of the server over ``--idle-seconds`` while
  the W waiters wait (target at 5,000: <= 5 % of a core);
* server RSS per waiter: (VmRSS at W - VmRSS at 0) / W;
* the settings route's p50 and p99 over K sequential keep-alive requests
  (target at ``--busy`` waiters, default 1,000: <= 1.5x the figures at 0).

At 0 and at ``--busy`` waiters, ``--writes`` single-robot writes, each
``set_param(name, value, robots=[robot])`` from the benchmark process (it
commits; the server notices through the change feed):

* every waiter woken, its answer's arrival (``time.time()``) after the
  changeset's ``created_at`` (set inside the write's transaction, before the
  commit: a conservative commit moment), p99 over every waiter and write
  (target <= 250 ms);
* the write's own latency, median, with the waiters against without
  (target <= 2x);
* the server's CPU per woken waiter (its answer and its next request), and what
  the re-polls of W waiters at ``wait=60`` cost a core from that.

With ``--pg URL`` (``postgresql+psycopg://postgres@127.0.0.1:5432/test``) the
same fleet is imported into a fresh schema (dropped afterwards) and measured
the same way, the writes made by a separate CLI process
(``rpdstore --db URL param set NAME VALUE -r ROBOT``, its wall time).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import httpx
from _longpoll import Waiters, check_nofile
from _serving import (
    CLIENT_CORE,
    Server,
    cpu_seconds,
    free_port,
    latency,
    open_fds,
    rpdstore_cli,
    rss_kb,
    serve_cmd,
    settings_picks,
    settings_url,
)
from _timing import peak_mb
from fleet import make_store

from rpdstore.store import Store, open_store

#: The parameter the writes set.
PARAM = "bench_fleet"
#: Targets of issue 12.
IDLE_TARGET = 0.05  # of a core, at 5,000 waiters
IDLE_AT = 5000
LATENCY_TARGET = 1.5
WAKE_TARGET = 0.250  # s, p99
WRITE_TARGET = 2.0


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The fleet section's options (bench_http.py takes them too)."""

    def levels(text: str) -> list[int]:
        return sorted({int(w) for w in text.split(",") if w.strip()} | {0})

    ap.add_argument(
        "--waiters",
        type=levels,
        default=[0, 100, 1000, 5000],
        help="idle waiters to measure at, comma-separated (0 is always measured)",
    )
    ap.add_argument(
        "--busy",
        type=int,
        default=1000,
        help="waiters during the writes and the latency comparison (default 1,000)",
    )
    ap.add_argument("--writes", type=int, default=5, help="writes at 0 and at --busy waiters")
    ap.add_argument("--idle-seconds", type=float, default=5.0)
    ap.add_argument("--pg", metavar="URL", help="also measure PostgreSQL (a fresh schema)")


# -- writers ------------------------------------------------------------------------------


class Writer(Protocol):
    label: str

    def write(self, robot: str, value: str) -> float:
        """Write ``PARAM = value`` on ``robot``; the write's seconds."""
        ...

    def committed(self, robot: str) -> tuple[int, float]:
        """The newest changeset touching ``robot``: (id, created_at as a Unix time)."""
        ...


class _History:
    store: Store

    def committed(self, robot: str) -> tuple[int, float]:
        newest = self.store.history(robot)[0]
        return newest.id, newest.created_at.timestamp()


class LibraryWriter(_History):
    """``store.set_param`` in the benchmark process."""

    label = "store.set_param in the benchmark process"

    def __init__(self, store: Store) -> None:
        self.store = store

    def write(self, robot: str, value: str) -> float:
        t = time.perf_counter()
        self.store.set_param(PARAM, value, robots=[robot])
        return time.perf_counter() - t


class CliWriter(_History):
    """``rpdstore --db URL param set``, a process of its own (its wall time)."""

    label = "rpdstore param set as a separate process, wall time"

    def __init__(self, store: Store, url: str) -> None:
        self.store = store
        self.url = url

    def write(self, robot: str, value: str) -> float:
        cmd = [rpdstore_cli(), "--db", self.url, "param", "set", PARAM, value, "-r", robot]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t


# -- measuring ----------------------------------------------------------------------------


@dataclass
class Level:
    waiters: int
    held: int  # requests the waiter process has waiting
    fds: int  # the server's open descriptors
    idle: float  # fraction of a core
    rss: int  # KiB
    p50: float  # ms
    p99: float  # ms


@dataclass
class Writes:
    waiters: int
    seconds: list[float] = field(default_factory=list)
    delays: list[float] = field(default_factory=list)  # s after created_at, every waiter
    woken: list[int] = field(default_factory=list)  # waiters woken, per write
    cpu: float = 0.0  # server CPU seconds over the writes' wake-ups


def revision(client: httpx.Client) -> int:
    return int(client.get("/api/v1/changes").json()["revision"])


def settle(server: Server, fds: int, timeout: float = 60.0) -> None:
    """Until the server holds ``fds`` descriptors and half a second passes nearly idle."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not server.alive():
            raise SystemExit(f"the server died:\n{server.tail()}")
        if open_fds(server.pid) >= fds:
            cpu0 = cpu_seconds(server.pid)
            time.sleep(0.5)
            if cpu_seconds(server.pid) - cpu0 < 0.05:
                return
        else:
            time.sleep(0.1)
    print(
        f"  (not settled after {timeout:.0f} s: {open_fds(server.pid)} descriptors, {fds} wanted)"
    )


def idle_cpu(pid: int, seconds: float) -> float:
    cpu0, t = cpu_seconds(pid), time.perf_counter()
    time.sleep(seconds)
    return (cpu_seconds(pid) - cpu0) / (time.perf_counter() - t)


def write_round(
    writer: Writer, crowd: Waiters, robot: str, count: int, waiters: int, pid: int
) -> Writes:
    out = Writes(waiters)
    for _ in range(count):
        time.sleep(0.5)
        cpu0 = cpu_seconds(pid)
        out.seconds.append(writer.write(robot, str(time.time_ns())))
        cs, created = writer.committed(robot)
        if waiters:
            times = crowd.woken(cs, timeout=10)
            out.delays += [at - created for at in times]
            out.woken.append(len(times))
        out.cpu += cpu_seconds(pid) - cpu0
    return out


def measure(
    db: str, urls: list[str], writer: Writer, args: argparse.Namespace, work: Path, tag: str
) -> tuple[list[Level], dict[int, Writes], dict[str, Any], str | None]:
    """One backend: the levels, the write rounds, the waiter process's stats, server trouble."""
    port = free_port()
    levels: list[Level] = []
    writes: dict[int, Writes] = {}
    robot = urls[0].rpartition("robot=")[2]
    wanted = sorted(set(args.waiters) | {args.busy})
    server = Server(serve_cmd(db, port), port, work / f"serve-{tag}.log", ready="/api/v1/changes")
    with server, Waiters(port, CLIENT_CORE) as crowd, httpx.Client(base_url=server.base) as client:
        revision(client)  # the change feed starts with its first request
        latency(client, urls, server.pid)  # warm-up: caches full before RSS at 0 is read
        writer.write(robot, "warm-up")
        base_fds = open_fds(server.pid)
        for w in wanted:
            stats = crowd.grow(w, revision(client))
            settle(server, base_fds - 2 + stats["waiters"])
            p50, p99, _ = latency(client, urls, server.pid)
            if w in (0, args.busy):
                writes[w] = write_round(writer, crowd, robot, args.writes, w, server.pid)
            settle(server, base_fds - 2 + stats["waiters"])
            idle = idle_cpu(server.pid, args.idle_seconds)
            stats = crowd.stats()
            levels.append(
                Level(w, stats["waiting"], open_fds(server.pid), idle, rss_kb(server.pid), p50, p99)
            )
            if stats["errors"]:
                break  # refused or broken: report what was seen, do not pile on
        stats = crowd.stats()
        stats["server_peak_mb"] = peak_mb(server.pid)  # its high-water mark over every level
    notes = []
    if server.signals > 1:
        notes.append("  it took a second SIGTERM to stop (3 s after the first, waiters closed)")
    if log := server.trouble():
        notes.append(f"  its log holds errors; its end:\n{log}")
    return levels, writes, stats, "\n".join(notes) or None


def pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[max(0, int(q * len(values) + 0.5) - 1)]


def report(
    title: str,
    writer: Writer,
    levels: list[Level],
    writes: dict[int, Writes],
    stats: dict[str, Any],
    trouble: str | None,
    busy: int,
) -> None:
    print(f"\n{title}")
    print("  waiters  held  server fds  idle CPU   RSS MB  RSS/waiter  settings p50     p99")
    zero = levels[0]
    for lv in levels:
        per = f"{(lv.rss - zero.rss) / lv.waiters:7.1f} KB" if lv.waiters else "        -"
        print(
            f"  {lv.waiters:7,} {lv.held:5,} {lv.fds:11,} {lv.idle * 100:7.2f} % "
            f"{lv.rss / 1024:8.1f} {per:>11}  {lv.p50:9.3f} ms {lv.p99:7.3f} ms"
        )
    top = levels[-1]
    at = f"at {top.waiters:,} waiters"
    goal = "" if top.waiters == IDLE_AT else f"; the target is at {IDLE_AT:,}"
    print(f"  idle server CPU {at}: {top.idle * 100:.2f} % of a core (target <= 5 %{goal})")
    by_w = {lv.waiters: lv for lv in levels}
    if busy in by_w and busy:
        b = by_w[busy]
        print(
            f"  settings route with {busy:,} waiters: p50 {b.p50 / zero.p50:.2f}x, "
            f"p99 {b.p99 / zero.p99:.2f}x the figures with none (target <= {LATENCY_TARGET}x)"
        )
    none, some = writes.get(0), writes.get(busy)
    if none and some and busy:
        w0, w1 = statistics.median(none.seconds), statistics.median(some.seconds)
        print(
            f"  write ({writer.label}), median of {len(some.seconds)}: "
            f"{w0 * 1e3:.1f} ms with none, {w1 * 1e3:.1f} ms with {busy:,} waiters = "
            f"{w1 / w0:.2f}x (target <= {WRITE_TARGET}x)"
        )
        if some.delays:
            print(
                f"  wake-up, {busy:,} waiters x {len(some.woken)} writes: woken per write "
                f"{min(some.woken):,}..{max(some.woken):,} of {busy:,}; answer after created_at "
                f"p50 {pct(some.delays, 0.5) * 1e3:.1f} ms, p99 {pct(some.delays, 0.99) * 1e3:.1f}"
                f" ms, max {max(some.delays) * 1e3:.1f} ms (target p99 <= 250 ms, every waiter)"
            )
            each = some.cpu / sum(some.woken)
            print(
                f"  server CPU per woken waiter (its answer and next request): {each * 1e3:.3f} ms;"
                f" at wait=60 the re-polls of {top.waiters:,} waiters would cost "
                f"~{top.waiters / 60 * each * 100:.1f} % of a core"
            )
        else:
            print(f"  wake-up: no waiter woken by any of {len(some.seconds)} writes")
    print(
        f"  server peak RSS {stats.get('server_peak_mb', 0.0):.1f} MB over every level "
        f"(the baseline, the same server with no waiter: {zero.rss / 1024:.1f} MB)"
    )
    errors = stats["errors"]
    print(f"  waiter client: {stats['cpu']:.1f} s CPU; errors: {errors or 'none'}")
    if trouble:
        print(f"  the server:\n{trouble}")


def fleet_section(db: Path, xml: Path, args: argparse.Namespace, work: Path) -> None:
    """Everything above, on the SQLite store ``db`` (built from ``xml``) and, with --pg, PG."""
    check_nofile(max([*args.waiters, args.busy]))
    urls = [settings_url(p) for p in settings_picks(db, args.requests)]
    with open_store(db) as store:
        writer: Writer = LibraryWriter(store)
        result = measure(str(db), urls, writer, args, work, "sqlite")
    report("fleet, SQLite", writer, *result, args.busy)
    if args.pg:
        with pg_store(args.pg, xml) as (url, secs):
            print(f"\nPostgreSQL: the same fleet imported in {secs:.1f} s (a fresh schema)")
            with open_store(url) as store:
                writer = CliWriter(store, url)
                result = measure(url, urls, writer, args, work, "pg")
            report("fleet, PostgreSQL", writer, *result, args.busy)


@contextmanager
def pg_store(admin_url: str, xml: Path) -> Iterator[tuple[str, float]]:
    """A fresh schema holding the fleet of ``xml``: (its URL, the import's seconds); dropped."""
    from sqlalchemy import create_engine, make_url, text

    schema = f"bench_{uuid.uuid4().hex[:12]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
        url = (
            make_url(admin_url)
            .update_query_dict({"options": f"-csearch_path={schema}", "application_name": schema})
            .render_as_string(hide_password=False)
        )
        t = time.perf_counter()
        with open_store(url) as store:
            store.import_file(xml)
        yield url, time.perf_counter() - t
    finally:
        with admin.connect() as conn:
            conn.execute(
                text(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                    "WHERE application_name = :name AND pid <> pg_backend_pid()"
                ),
                {"name": schema},
            )
            conn.exec_driver_sql(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
        admin.dispose()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=20000)
    ap.add_argument("--requests", type=int, default=5000)
    add_arguments(ap)
    args = ap.parse_args()
    check_nofile(max([*args.waiters, args.busy]))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        db, xml = work / "store.sqlite", work / "fleet.xml"
        secs = make_store(db, args.n, xml)
        print(f"store: {args.n:,} robots, imported in {secs:.1f} s")
        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, {CLIENT_CORE})  # the server is pinned to the other core
        fleet_section(db, xml, args, work)


if __name__ == "__main__":
    main()
