"""Bulk import: N robots as FILES files (e.g. 500 x 40) against one file of the same robots.

usage: bench_bulk.py [N] [FILES] [--pg URL]      (default 20000 robots in 500 files)

Targets (issue 3): the bulk import <= 1.3x the single-file import of the same
robots; re-running it when nothing changed <= 2 s; ``sync --dry-run`` over the
same files with one of them changed <= 3 s (then the real sync, for reference).
Both runs use fresh SQLite stores in a temporary folder; the data is generated
here (benchmarks/fleet.py).
With ``--pg URL`` (e.g. postgresql+psycopg://postgres@127.0.0.1:5432/test) the
same bulk import also runs on PostgreSQL, in a fresh schema dropped afterwards,
and its ratio to SQLite is printed.
"""

from __future__ import annotations

import sys
import tempfile
import time
import uuid
from pathlib import Path

from _timing import Peak, peak_rss
from fleet import fleet_tables, robot_names

from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.writer import write_xml
from rpdstore.store import open_store

#: Rounds of (single-file import, bulk import); the best of each is reported.
ROUNDS = 5


def split(n: int, files: int, folder: Path) -> tuple[Path, list[Path]]:
    """One file of all robots, and ``files`` files of n/files robots each."""
    tables = fleet_tables(n)
    whole = folder / "whole.db"
    whole.write_bytes(write_xml(LegacyDocument.from_tables(tables)))
    names = robot_names(n)
    per = -(-n // files)
    by_robot: dict[str, list[LegacyTable]] = {}
    for t in tables:
        if t.name not in ("RPD_list", "selected_RPD"):
            by_robot.setdefault(t.name.split(":", 1)[0], []).append(t)
    out = folder / "fleet"
    out.mkdir()
    paths = []
    for i in range(0, n, per):
        chunk = names[i : i + per]
        part = [LegacyTable("RPD_list", ("robot_name",), tuple((r,) for r in chunk))]
        if i == 0:
            part.append(LegacyTable("selected_RPD", ("selected_robot",), ((chunk[0],),)))
        for r in chunk:
            part += by_robot.get(r, [])
        path = out / f"part{i // per:04d}.db"
        path.write_bytes(write_xml(LegacyDocument.from_tables(part)))
        paths.append(path)
    return whole, paths


def _pg_bulk(url: str, fleet: Path) -> float:
    """Seconds for the bulk import into a fresh PostgreSQL schema (dropped after)."""
    from sqlalchemy import create_engine, make_url

    schema = f"bench_{uuid.uuid4().hex[:12]}"
    admin = create_engine(url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
        store_url = make_url(url).update_query_dict({"options": f"-csearch_path={schema}"})
        with open_store(store_url.render_as_string(hide_password=False)) as store:
            store.engine(write=True)
            t = time.perf_counter()
            result = store.import_paths([fleet])
            seconds = time.perf_counter() - t
            assert not result.failed, result.failed[:1]
        return seconds
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
        admin.dispose()


def main() -> None:
    args = sys.argv[1:]
    pg_url = None
    if "--pg" in args:
        i = args.index("--pg")
        pg_url = args[i + 1]
        del args[i : i + 2]
    n = int(args[0]) if args else 20000
    files = int(args[1]) if len(args) > 1 else 500
    with tempfile.TemporaryDirectory(prefix="rpdbulk-") as tmp:
        folder = Path(tmp)
        t = time.perf_counter()
        whole, parts = split(n, files, folder)
        print(
            f"bulk benchmark: {n:,} robots; 1 file of {whole.stat().st_size / 1e6:.1f} MB "
            f"and {len(parts)} files (generated in {time.perf_counter() - t:.1f} s)"
        )
        # Alternate the two imports, fresh stores each time, and keep each one's best
        # time: this VM's speed drifts by tens of percent between runs, and the best
        # of several is the figure least disturbed by neighbours.
        singles: list[float] = []
        bulks: list[float] = []
        # Peak RSS of this process during each (_timing); the bulk run's read-ahead
        # process (rpdstore._reader) is not in it.
        single_peak, bulk_peak = Peak(), Peak()
        for rep in range(ROUNDS):
            with open_store(folder / f"single{rep}.sqlite") as store:
                store.engine(write=True)
                with peak_rss() as peak:
                    t = time.perf_counter()
                    store.import_file(whole)
                    singles.append(time.perf_counter() - t)
                single_peak = max(single_peak, peak, key=lambda p: p.peak)
            with open_store(folder / f"bulk{rep}.sqlite") as store:
                store.engine(write=True)
                with peak_rss() as peak:
                    t = time.perf_counter()
                    result = store.import_paths([folder / "fleet"])
                    bulks.append(time.perf_counter() - t)
                bulk_peak = max(bulk_peak, peak, key=lambda p: p.peak)
                assert not result.failed, result.failed[:1]
        single, bulk = min(singles), min(bulks)
        print(
            "rounds (single / bulk s): "
            + ", ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(singles, bulks, strict=True))
        )
        with open_store(folder / "bulk0.sqlite") as store:
            robots = len(store.robots())
            t = time.perf_counter()
            again = store.import_paths([folder / "fleet"])
            rerun = time.perf_counter() - t
            unchanged = sum(1 for r in again.results if getattr(r, "status", "") == "unchanged")
            changed = parts[len(parts) // 2]
            text = changed.read_text(encoding="utf-8")
            at = text.index("<value>", text.index("<param>"))
            changed.write_text(text[:at] + "<value>edited " + text[at + 7 :], encoding="utf-8")
            t = time.perf_counter()
            plan = store.sync([folder / "fleet"], dry_run=True)
            dry = time.perf_counter() - t
            statuses = plan.counts()
            assert statuses.get("to-store") == 1, statuses
            t = time.perf_counter()
            done = store.sync([folder / "fleet"])
            real = time.perf_counter() - t
            assert done.counts().get("to-store") == 1, done.counts()
        ratio = bulk / single
        print(f"single file import  {single:6.2f} s  (best of {ROUNDS})  {single_peak}")
        print(
            f"bulk import         {bulk:6.2f} s  ({len(parts)} files, {robots:,} robots)  "
            f"{bulk_peak}  "
            f"ratio {ratio:.2f}x (target <= 1.3x) {'OK' if ratio <= 1.3 else 'OVER'}"
        )
        print(
            f"re-run, unchanged   {rerun:6.2f} s  ({unchanged} unchanged) "
            f"(target <= 2 s) {'OK' if rerun <= 2 else 'OVER'}"
        )
        print(
            f"sync --dry-run      {dry:6.2f} s  ({len(parts)} files, 1 changed) "
            f"(target <= 3 s) {'OK' if dry <= 3 else 'OVER'}"
        )
        print(f"sync (real)         {real:6.2f} s")
        extra = ""
        if pg_url:
            pg = _pg_bulk(pg_url, folder / "fleet")
            print(f"bulk import on PostgreSQL {pg:6.2f} s  ({pg / bulk:.2f}x SQLite)")
            extra = f" pg_bulk_s={pg:.3f} pg_ratio={pg / bulk:.3f}"
        print(
            f"RESULT n={n} files={len(parts)} single_s={single:.3f} bulk_s={bulk:.3f} "
            f"ratio={ratio:.3f} rerun_s={rerun:.3f} sync_dry_s={dry:.3f} sync_s={real:.3f}{extra}"
        )


if __name__ == "__main__":
    main()
