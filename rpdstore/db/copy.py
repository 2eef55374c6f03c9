"""``rpdstore db copy``: a whole store from one database to another (e.g. SQLite -> PostgreSQL).

Every table of the schema is copied row for row, ids included, so provenance
(``source_file``) and everything that refers to rows by id stays intact.  The
rows go through the schema's types on both sides, so each backend stores them
its own way (the NUL escape on PostgreSQL) and they read back the same.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, Result, Table, insert, select

from rpdstore.db import migrate
from rpdstore.db.bulk_rows import _copy_rows
from rpdstore.db.engine import (
    DEFAULT_WAIT,
    display_name,
    migration_transaction,
    read_connection,
    remove_sqlite_store,
    reset_id_sequences,
    resolve_url,
    sqlite_path,
)
from rpdstore.db.schema import metadata
from rpdstore.errors import StoreError

#: Rows per read and per executemany: bounds memory on large stores.
BATCH = 10_000


@dataclass(frozen=True, slots=True)
class CopyResult:
    """What was copied: the two stores (as messages name them) and rows per table."""

    source: str
    target: str
    rows: dict[str, int]

    def __str__(self) -> str:
        total = sum(self.rows.values())
        robots = self.rows.get("robot", 0)
        return (
            f"copied {self.source} to {self.target}: {robots} robot{'s' if robots != 1 else ''}, "
            f"{total} rows in {len(self.rows)} tables"
        )


def copy_store(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    *,
    wait: float = DEFAULT_WAIT,
) -> CopyResult:
    """Copy the store ``source`` (at head) into ``target``, created and migrated to head.

    All of it happens in one transaction on ``target``: a copy that fails
    leaves it as it was (a SQLite file this call created is removed).  A
    ``target`` with rows, at another revision, or with foreign tables is refused.
    """
    src_url, dst_url = resolve_url(source), resolve_url(target)
    src_name, dst_name = display_name(src_url), display_name(dst_url)
    if src_url == dst_url:
        raise StoreError(f"cannot copy store {src_name} onto itself")
    dst_path = sqlite_path(dst_url)
    created = dst_path is not None and not dst_path.exists()
    src_engine = migrate.open_for_read(src_url, wait=wait)
    try:
        dst_engine = migrate.open_engine(dst_url, create=True, wait=wait)
        try:
            rows: dict[str, int] = {}
            with read_connection(src_engine) as src, migration_transaction(dst_engine) as dst:
                migrate.upgrade_empty(dst, dst_name)
                for table in metadata.sorted_tables:  # parents before children
                    order = list(table.primary_key.columns)
                    result = src.execute(
                        select(table).order_by(*order).execution_options(yield_per=BATCH)
                    )
                    if dst.dialect.name == "postgresql":
                        rows[table.name] = _copy_table(dst, table, result)
                        continue
                    n = 0
                    for batch in result.mappings().partitions():
                        dst.execute(insert(table), [dict(r) for r in batch])
                        n += len(batch)
                    rows[table.name] = n
                reset_id_sequences(dst, metadata.sorted_tables)
        except BaseException:
            dst_engine.dispose()
            if created and dst_path is not None:
                remove_sqlite_store(dst_path)
            raise
        dst_engine.dispose()
    finally:
        src_engine.dispose()
    return CopyResult(src_name, dst_name, rows)


def _copy_table(dst: Connection, table: Table, result: Result[Any]) -> int:
    """PostgreSQL: the source's rows into ``table`` with one ``COPY``; how many there were.

    Each value goes through the target column type's bind processing (the NUL
    escape, JSON, UTC datetimes), as an INSERT would send it; then COPY takes
    it, not one INSERT per row (measured at 20,000 robots with their history:
    see benchmarks/bench_copy.py).
    """
    columns = tuple(c.name for c in table.columns)
    process = [c.type.dialect_impl(dst.dialect).bind_processor(dst.dialect) for c in table.columns]
    count = 0

    def rows() -> Iterator[tuple[Any, ...]]:
        nonlocal count
        for row in result:
            count += 1
            yield tuple(v if f is None else f(v) for f, v in zip(process, row, strict=True))

    _copy_rows(dst, table, columns, rows())
    return count
