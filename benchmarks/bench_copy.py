"""``db copy`` SQLite -> PostgreSQL of an N-robot store with its history, and export from both.

usage: bench_copy.py [N] --pg URL      (default 20000 robots)

Target (issue 17): the copy <= 2x the SQLite import of the same fleet.  The
fleet is generated (benchmarks/fleet.py) and imported into a fresh SQLite
store (timed: the import), then imported again with every robot edited and
``on_conflict="replace"``, so the history holds a changeset whose changes
snapshot every robot; that store is copied into a fresh PostgreSQL schema
(dropped afterwards).  Wall and CPU seconds of this process are printed; the
server's CPU is not visible from here, so the wall time is the figure that
counts, on a machine as quiet as can be had.  Then the XML export from each
store (best of 3, alternated; target: PostgreSQL <= 1.3x SQLite), whose
outputs must be the same bytes.
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time
import uuid
from pathlib import Path

from fleet import fleet_tables

from rpdstore.db.copy import copy_store
from rpdstore.importers.csimpledb.document import LegacyDocument
from rpdstore.importers.csimpledb.writer import write_xml
from rpdstore.store import open_store

TARGET = 2.0
#: Exports from each store, alternated; the best of each is compared (target 1.3x).
EXPORTS = 3
EXPORT_TARGET = 1.3


def main() -> None:
    args = sys.argv[1:]
    if "--pg" not in args:
        sys.exit("usage: bench_copy.py [N] --pg URL")
    i = args.index("--pg")
    url = args[i + 1]
    del args[i : i + 2]
    n = int(args[0]) if args else 20000
    from sqlalchemy import create_engine, make_url

    with tempfile.TemporaryDirectory(prefix="rpdcopy-") as tmp:
        folder = Path(tmp)
        xml = folder / "fleet.db"
        xml.write_bytes(write_xml(LegacyDocument.from_tables(fleet_tables(n))))
        edited = folder / "edited.db"
        text = xml.read_text(encoding="utf-8")
        edited.write_text(text.replace("= 1", "= 2"), encoding="utf-8")
        db = folder / "store.sqlite"
        with open_store(db) as store:
            store.engine(write=True)
            t, c = time.perf_counter(), time.process_time()
            store.import_file(xml)
            imported, imported_cpu = time.perf_counter() - t, time.process_time() - c
            store.import_file(edited, on_conflict="replace")
        schema = f"bench_{uuid.uuid4().hex[:12]}"
        admin = create_engine(url, isolation_level="AUTOCOMMIT")
        try:
            with admin.connect() as conn:
                conn.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
            target = make_url(url).update_query_dict({"options": f"-csearch_path={schema}"})
            pg = target.render_as_string(hide_password=False)
            t, c = time.perf_counter(), time.process_time()
            result = copy_store(db, pg)
            copied, copied_cpu = time.perf_counter() - t, time.process_time() - c
            exports: dict[str, list[tuple[float, float]]] = {"sqlite": [], "pg": []}
            for _ in range(EXPORTS):  # alternated, best of each: the machine's speed drifts
                for kind, where in (("sqlite", str(db)), ("pg", pg)):
                    out = folder / f"{kind}.xml"
                    with open_store(where) as store:
                        t, c = time.perf_counter(), time.process_time()
                        store.export_file(out)
                        exports[kind].append((time.perf_counter() - t, time.process_time() - c))
            same = (folder / "sqlite.xml").read_bytes() == (folder / "pg.xml").read_bytes()
        finally:
            with admin.connect() as conn:
                conn.exec_driver_sql(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
            admin.dispose()
    ratio = copied / imported
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{result}")
    print(f"SQLite import       {imported:6.2f} s  (cpu {imported_cpu:.2f} s)")
    print(
        f"db copy to PG       {copied:6.2f} s  (cpu {copied_cpu:.2f} s)  ratio {ratio:.2f}x "
        f"(target <= {TARGET}x) {'OK' if ratio <= TARGET else 'OVER'}"
    )
    (sq, sq_cpu), (pe, pe_cpu) = min(exports["sqlite"]), min(exports["pg"])
    print(f"export from SQLite  {sq:6.2f} s  (cpu {sq_cpu:.2f} s, best of {EXPORTS})")
    print(
        f"export from PG      {pe:6.2f} s  (cpu {pe_cpu:.2f} s)  ratio {pe / sq:.2f}x "
        f"(target <= {EXPORT_TARGET}x) {'OK' if pe / sq <= EXPORT_TARGET else 'OVER'}"
        f"{'' if same else '  OUTPUTS DIFFER'}"
    )
    print(f"peak RSS {rss:.0f} MB (this process, the whole run)")
    print(
        f"RESULT n={n} import_s={imported:.3f} copy_s={copied:.3f} ratio={ratio:.3f} "
        f"import_cpu_s={imported_cpu:.3f} copy_cpu_s={copied_cpu:.3f} "
        f"export_sqlite_s={sq:.3f} export_pg_s={pe:.3f} export_ratio={pe / sq:.3f} "
        f"rss_mb={rss:.0f}"
    )


if __name__ == "__main__":
    main()
