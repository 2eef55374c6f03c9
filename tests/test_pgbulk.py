"""PostgreSQL bulk work as SQLite's (issue 17): few round trips, deferred durability, same rows.

The speed itself is measured by benchmarks/bench_bulk.py --pg and bench_copy.py;
these tests hold what makes it: the statements a file costs, the bulk run's
commits not waiting for the disk until its end, and the rows written by COPY
(NUL escape included) reading back as SQLite's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import event

import rpdstore
from rpdstore.db.engine import flush_to_disk, write_transaction
from rpdstore.importers.csimpledb.binary import write_binary
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.store import Store

#: Statements through SQLAlchemy per file of a bulk import on PostgreSQL (the
#: rows go by COPY, outside this count): the lock, the conflicts, the opaque
#: tables, the top ids, source file, device tables, changeset, sync link.
PER_FILE = 8


def fleet_files(folder: Path, files: int, robots: int) -> Path:
    """``files`` binary files of ``robots`` robots each, with NULs and U+2400 in values."""
    folder.mkdir()
    for f in range(files):
        names = [f"R{f}_{i}\x00" if i == 0 else f"R{f}_{i}" for i in range(robots)]
        tables = [LegacyTable("RPD_list", ("robot_name",), tuple((n,) for n in names))]
        for n in names:
            tables.append(
                LegacyTable(
                    f"{n}:global_params", ("param", "value"), (("k\x00", "v\u2400"), ("m", "1"))
                )
            )
            cfg = "[sonar]\npose_x = 0.1\npose_y = -0.2\nname = s\x00nar\u2400\n"
            tables.append(LegacyTable(f"{n}:HAD_SONAR:0", ("config",), ((cfg,),)))
        path = folder / f"part{f}.bin"
        path.write_bytes(write_binary(LegacyDocument.from_tables(tables)))
    return folder


def test_bulk_import_costs_a_few_statements_a_file_and_reads_back_as_sqlite(
    backend: str, store_url: str, tmp_path: Path
) -> None:
    folder = fleet_files(tmp_path / "fleet", files=4, robots=3)
    statements: list[str] = []
    with rpdstore.open_store(store_url) as store:
        engine = store.engine(write=True)

        def count(*args: Any) -> None:
            statements.append(args[2])

        event.listen(engine, "before_cursor_execute", count)
        try:
            result = store.import_paths([folder])
        finally:
            event.remove(engine, "before_cursor_execute", count)
        assert not result.failed
        assert len(store.robots()) == 12
        ours = export(store, tmp_path / "ours.bin")
        assert store.get_param("k\x00", "R0_0\x00") == "v\u2400"
    if backend == "postgresql":
        # Two for the run's last imports, two for its final flush, the files' own.
        assert len(statements) <= 2 + 4 * PER_FILE + 2, statements
    with rpdstore.open_store(tmp_path / "reference.sqlite") as reference:
        assert not reference.import_paths([folder]).failed
        assert export(reference, tmp_path / "reference.bin") == ours


def export(store: Store, out: Path) -> bytes:
    store.export_file(out, fmt="binary")
    return out.read_bytes()


@pytest.mark.parametrize("durable", [True, False])
def test_deferred_writes_wait_for_the_disk_only_at_flush(
    backend: str, store: Store, durable: bool
) -> None:
    engine = store.engine(write=True)
    with write_transaction(engine, durable=durable) as conn:
        if backend == "postgresql":
            mode = conn.exec_driver_sql("SHOW synchronous_commit").scalar()
        else:
            mode = conn.exec_driver_sql("PRAGMA synchronous").scalar()
            mode = {2: "on", 1: "off"}[int(str(mode))]  # FULL / NORMAL
        assert mode == ("on" if durable else "off")
    flush_to_disk(engine)  # on PostgreSQL a synchronous commit flushing the WAL
    with write_transaction(engine) as conn:
        if backend == "postgresql":
            assert conn.exec_driver_sql("SHOW synchronous_commit").scalar() == "on"
