"""Query benchmark: the RPD_Server services against raw indexed sqlite3 queries.

usage: bench_query.py [N] [--samples K] [--seed S]

Builds an N-robot store (default 20,000) by importing a generated fleet, then
times single calls (median and p99, in microseconds) over K random lookups
that exist (default 20,000):

* ``Store.settings_for_module(module, alias, robot=name)`` against raw
  ``sqlite3``: ``SELECT config FROM module_settings WHERE robot_id=? AND
  module=? AND alias=?`` with the robot's id looked up beforehand, and the
  same query joining ``robot`` by name;
* the same with ``robot=None`` (the selected robot) against the raw query
  joining ``selection``;
* ``Store.get_param`` and ``Store.alias_count`` against their raw queries.

The methods take turns in blocks of 500 lookups, in rotating order, after
one untimed warm-up pass, with the garbage collector off while timing; every
answer is checked against the raw query's.  Target: median ratio <= 2x.
"""

from __future__ import annotations

import argparse
import functools
import gc
import random
import sqlite3
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from _timing import Peak, measured
from fleet import make_store

from rpdstore.store import Store, open_store

RATIO_TARGET = 2.0

Call = Callable[[Any], object]


@dataclass(frozen=True)
class Stats:
    median_us: float
    p99_us: float

    @classmethod
    def of(cls, ns: Sequence[int]) -> Stats:
        s = sorted(ns)
        p99 = s[min(len(s) - 1, round(0.99 * len(s)) - 1)]
        return cls(statistics.median(s) / 1000, p99 / 1000)


def measure(items: Sequence[Any], methods: dict[str, Call], block: int = 500) -> dict[str, Stats]:
    """Per-call times of each method over ``items``.

    The items go in blocks; each method runs a whole block at a time (as a
    server answering many lookups would), and the order of the methods rotates
    from block to block, so machine noise hits them all alike.
    """
    names = list(methods)
    for item in items:  # warm-up: OS page cache, SQLite page caches, statement caches
        for name in names:
            methods[name](item)
    samples: dict[str, list[int]] = {name: [] for name in names}
    clock = time.perf_counter_ns
    gc.collect()
    gc.disable()
    try:
        for b, start in enumerate(range(0, len(items), block)):
            chunk = items[start : start + block]
            k = b % len(names)
            for name in names[k:] + names[:k]:
                fn, out = methods[name], samples[name]
                for item in chunk:
                    t = clock()
                    fn(item)
                    out.append(clock() - t)
    finally:
        gc.enable()
    return {name: Stats.of(ns) for name, ns in samples.items()}


def check(items: Sequence[Any], methods: dict[str, Call]) -> None:
    """Every method gives the same answer for every item."""
    for item in items:
        answers = {name: str(fn(item)) for name, fn in methods.items()}
        if len(set(answers.values())) != 1:
            raise SystemExit(f"answers differ for {item!r}: {answers}")


def report(
    title: str, stats: dict[str, Stats], subject: str, peaks: dict[str, Peak]
) -> dict[str, float]:
    """Print one group; the ratio of ``subject``'s median to each raw median."""
    print(title)
    ratios: dict[str, float] = {}
    for name, s in stats.items():
        extra = ""
        if name != subject:
            ratios[name] = stats[subject].median_us / s.median_us
            extra = f"   rpdstore/this {ratios[name]:.2f}x"
        print(
            f"  {name:<34} median {s.median_us:7.2f} us   p99 {s.p99_us:7.2f} us  "
            f"{peaks[name]}{extra}"
        )
    return ratios


def peaks_of(items: Sequence[Any], methods: dict[str, Call], k: int = 2000) -> dict[str, Peak]:
    """Each method's peak RSS over ``k`` lookups (``_timing``: this process, reset first)."""
    return {
        name: measured(functools.partial(_each, fn, items[:k]))[1] for name, fn in methods.items()
    }


def _each(fn: Call, items: Sequence[Any]) -> None:
    for x in items:
        fn(x)


def raw_connection(db: Path) -> sqlite3.Connection:
    """A plain sqlite3 connection set up like rpdstore's (autocommit, same pragmas)."""
    conn = sqlite3.connect(db, isolation_level=None)
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA journal_mode = WAL").fetchall()
    conn.execute("PRAGMA synchronous = FULL")
    return conn


def scalar(conn: sqlite3.Connection, sql: str, args: tuple[Any, ...]) -> object:
    return conn.execute(sql, args).fetchone()[0]


SETTINGS_ID = "SELECT config FROM module_settings WHERE robot_id = ? AND module = ? AND alias = ?"
SETTINGS_NAME = (
    "SELECT m.config FROM module_settings AS m JOIN robot AS r ON r.id = m.robot_id"
    " WHERE r.name = ? AND m.module = ? AND m.alias = ?"
)
SETTINGS_SELECTED = (
    "SELECT m.config FROM module_settings AS m JOIN selection AS s ON s.robot_id = m.robot_id"
    " WHERE m.module = ? AND m.alias = ?"
)
PARAM_ID = (
    "SELECT value FROM global_param WHERE robot_id = ? AND name = ? ORDER BY position LIMIT 1"
)
COUNT_ID = "SELECT count(*) FROM module_settings WHERE robot_id = ? AND module = ?"


def bench(n: int, samples: int, seed: int, work: Path) -> None:
    db = work / "store.sqlite"
    import_s = make_store(db, n, work / "fleet.xml")
    raw = raw_connection(db)
    rnd = random.Random(seed)
    settings = raw.execute(
        "SELECT r.name, r.id, m.module, m.alias FROM module_settings AS m"
        " JOIN robot AS r ON r.id = m.robot_id"
    ).fetchall()
    params = raw.execute(
        "SELECT r.name, r.id, p.name FROM global_param AS p JOIN robot AS r ON r.id = p.robot_id"
    ).fetchall()
    modules = raw.execute(
        "SELECT DISTINCT r.name, r.id, m.module FROM module_settings AS m"
        " JOIN robot AS r ON r.id = m.robot_id"
    ).fetchall()
    selected_id = raw.execute("SELECT robot_id FROM selection").fetchone()[0]
    own = [(m, a) for _n, rid, m, a in settings if rid == selected_id]
    print(
        f"query benchmark: {n:,} robots, {len(settings):,} settings tables, "
        f"{len(params):,} parameters (store built in {import_s:.1f} s); "
        f"{samples:,} random lookups per service"
    )

    store: Store = open_store(db)
    sfm, gp, ac = store.settings_for_module, store.get_param, store.alias_count
    triples = rnd.choices(settings, k=samples)
    named: dict[str, Call] = {
        "settings_for_module(robot=name)": lambda t: sfm(t[2], t[3], robot=t[0]),
        "raw: by robot_id (id known)": lambda t: scalar(raw, SETTINGS_ID, t[1:]),
        "raw: join robot by name": lambda t: scalar(raw, SETTINGS_NAME, (t[0], t[2], t[3])),
    }
    pairs = rnd.choices(own, k=samples)
    selected: dict[str, Call] = {
        "settings_for_module(robot=None)": lambda p: sfm(p[0], p[1]),
        "raw: by robot_id (id known)": lambda p: scalar(raw, SETTINGS_ID, (selected_id, *p)),
        "raw: join selection": lambda p: scalar(raw, SETTINGS_SELECTED, p),
    }
    param_items = rnd.choices(params, k=samples)
    param: dict[str, Call] = {
        "get_param(name, robot=name)": lambda p: gp(p[2], robot=p[0]),
        "raw: by robot_id (id known)": lambda p: scalar(raw, PARAM_ID, p[1:]),
    }
    module_items = rnd.choices(modules, k=samples)
    count: dict[str, Call] = {
        "alias_count(module, robot=name)": lambda m: ac(m[2], robot=m[0]),
        "raw: by robot_id (id known)": lambda m: scalar(raw, COUNT_ID, m[1:]),
    }
    groups = (
        ("settings_for_module, named robot", triples, named),
        ("settings_for_module, selected robot", pairs, selected),
        ("get_param, named robot", param_items, param),
        ("alias_count, named robot", module_items, count),
    )
    for _title, items, methods in groups:
        check(items[:2000], methods)

    results: dict[str, tuple[dict[str, Stats], dict[str, float]]] = {}
    for title, items, methods in groups:
        stats = measure(items, methods)
        peaks = peaks_of(items, methods)
        results[title] = stats, report(title, stats, next(iter(methods)), peaks)
    store.close()
    raw.close()

    named_stats, named_ratio = results["settings_for_module, named robot"]
    sel_stats, sel_ratio = results["settings_for_module, selected robot"]
    par_stats, par_ratio = results["get_param, named robot"]
    cnt_stats, cnt_ratio = results["alias_count, named robot"]
    worst = max(named_ratio["raw: by robot_id (id known)"], sel_ratio["raw: join selection"])
    print(
        f"settings_for_module median ratio: {named_ratio['raw: by robot_id (id known)']:.2f}x "
        f"against the id query, {named_ratio['raw: join robot by name']:.2f}x against the "
        f"name join; selected robot {sel_ratio['raw: join selection']:.2f}x "
        f"(target <= {RATIO_TARGET}x) {'OK' if worst <= RATIO_TARGET else 'MISSED'}"
    )
    s, si = (
        named_stats["settings_for_module(robot=name)"],
        named_stats["raw: by robot_id (id known)"],
    )
    print(
        f"RESULT n={n} samples={samples} settings_median_us={s.median_us:.2f} "
        f"settings_p99_us={s.p99_us:.2f} raw_id_median_us={si.median_us:.2f} "
        f"raw_id_p99_us={si.p99_us:.2f} "
        f"raw_join_median_us={named_stats['raw: join robot by name'].median_us:.2f} "
        f"ratio_id={named_ratio['raw: by robot_id (id known)']:.3f} "
        f"ratio_join={named_ratio['raw: join robot by name']:.3f} "
        f"selected_median_us={sel_stats['settings_for_module(robot=None)'].median_us:.2f} "
        f"selected_p99_us={sel_stats['settings_for_module(robot=None)'].p99_us:.2f} "
        f"selected_ratio={sel_ratio['raw: join selection']:.3f} "
        f"get_param_median_us={par_stats['get_param(name, robot=name)'].median_us:.2f} "
        f"get_param_ratio={par_ratio['raw: by robot_id (id known)']:.3f} "
        f"alias_count_median_us={cnt_stats['alias_count(module, robot=name)'].median_us:.2f} "
        f"alias_count_ratio={cnt_ratio['raw: by robot_id (id known)']:.3f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description="Time RPD_Server lookups against raw sqlite3.")
    ap.add_argument("n", nargs="?", type=int, default=20000, help="robots (default 20000)")
    ap.add_argument("--samples", type=int, default=20000, help="lookups per service")
    ap.add_argument("--seed", type=int, default=7, help="seed of the random lookups")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rpdbench-") as tmp:
        bench(args.n, args.samples, args.seed, Path(tmp))


if __name__ == "__main__":
    main()
