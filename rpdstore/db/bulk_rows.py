"""Rows in bulk: ``IN (...)`` lists in chunks and INSERTs through the driver's executemany
(``COPY`` on PostgreSQL).  Apart from ``load`` by concern; ``load`` re-exports them,
as every writer of the store uses them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

from sqlalchemy import Connection, Dialect, Table, bindparam, insert

from rpdstore.db.engine import NUL_ESCAPE, display_name, postgresql_error, text_codec

#: Rows per IN (...) list: well under SQLite's and PostgreSQL's parameter limits.
CHUNK = 500


def _chunks(items: Sequence[Any], n: int = CHUNK) -> Iterable[Sequence[Any]]:
    for i in range(0, len(items), n):
        yield items[i : i + n]


#: Rows per executemany batch: bounds the memory of a large import.
BATCH = 20_000


_INSERTS: dict[tuple[str, str, str, tuple[str, ...]], str] = {}


def _insert_sql(dialect: Dialect, table: Table, columns: tuple[str, ...]) -> str:
    """The INSERT for ``columns``, compiled once per dialect (a bulk run has many files)."""
    key = (dialect.name, dialect.paramstyle, table.name, columns)
    sql = _INSERTS.get(key)
    if sql is None:
        compiled = insert(table).values({c: bindparam(c) for c in columns}).compile(dialect=dialect)
        if dialect.positional:
            assert tuple(compiled.positiontup or ()) == columns
        sql = _INSERTS[key] = str(compiled)
    return sql


def _bulk_insert(
    conn: Connection, table: Table, columns: tuple[str, ...], rows: Iterable[tuple[Any, ...]]
) -> None:
    """INSERT plain rows in batches, straight through the driver's executemany.

    Core's ``execute(insert(t), [dict, ...])`` spends more time building each
    row's parameters than SQLite spends writing it (profiled: 0.8 s of 2 s for
    326k rows); the SQL is still compiled by SQLAlchemy for this dialect.  Only
    for ints and text; text gets the dialect's text codec here (the NUL escape on
    PostgreSQL), which type processing would otherwise have applied.
    """
    codec = text_codec(conn.dialect)
    if codec is not None:
        rows = _escaped(rows, _text_at(table, columns), codec[0])
    if conn.dialect.name == "postgresql":
        _copy_rows(conn, table, columns, rows)
        return
    sql = _insert_sql(conn.dialect, table, columns)
    positional = conn.dialect.positional
    batch: list[Any] = []
    for row in rows:
        batch.append(row if positional else dict(zip(columns, row, strict=True)))
        if len(batch) >= BATCH:
            conn.exec_driver_sql(sql, batch)
            batch = []
    if batch:
        conn.exec_driver_sql(sql, batch)


_TEXT_AT: dict[tuple[str, tuple[str, ...]], tuple[int, ...]] = {}


def _text_at(table: Table, columns: tuple[str, ...]) -> tuple[int, ...]:
    """Where the text columns are among ``columns`` (found once per table and columns)."""
    key = (table.name, columns)
    at = _TEXT_AT.get(key)
    if at is None:
        types = [table.c[c].type for c in columns]
        # A TypeDecorator (``FileText``) says ``object``; what it stores is its impl's.
        at = _TEXT_AT[key] = tuple(
            i for i, t in enumerate(types) if getattr(t, "impl", t).python_type is str
        )
    return at


def _escaped(
    rows: Iterable[tuple[Any, ...]], text_at: tuple[int, ...], to_db: Callable[[str], str]
) -> Iterator[tuple[Any, ...]]:
    """The rows with their text through ``to_db`` (the NUL escape), rebuilt only where it changes.

    ``escape_nul`` changes only text holding NUL or ``NUL_ESCAPE``; looking for
    those in the text columns alone, and copying only the rare row that has one,
    costs a fifth of passing every value of every row through it (measured: 0.12
    against 0.63 s for 540,000 settings entries, ~2 s of a 20,000-robot import).
    """
    for row in rows:
        for i in text_at:
            v = row[i]
            if v.__class__ is str and ("\0" in v or NUL_ESCAPE in v):
                row = tuple(to_db(x) if isinstance(x, str) else x for x in row)
                break
        yield row


def _copy_rows(
    conn: Connection, table: Table, columns: tuple[str, ...], rows: Iterable[tuple[Any, ...]]
) -> None:
    """PostgreSQL: the rows through ``COPY ... FROM STDIN`` (psycopg 3's row writer).

    Per-row INSERTs through psycopg dominated a PostgreSQL import (3.65x SQLite
    before settings entries tripled the row count); COPY streams the rows in
    the same transaction.  The names are our own tables' and columns'.
    """
    raw = conn.connection.dbapi_connection
    assert raw is not None
    names = ", ".join(columns)
    cur = raw.cursor()
    try:
        with cur.copy(f"COPY {table.name} ({names}) FROM STDIN") as copy:
            for row in rows:
                copy.write_row(row)
    except Exception as e:  # psycopg's errors; SQLAlchemy's error hook does not see them
        known = postgresql_error(e, display_name(conn.engine.url.render_as_string(False)))
        if known is not None:
            raise known from e
        raise
    finally:
        cur.close()
