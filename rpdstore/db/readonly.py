"""Run a user's SQL strictly read-only (``rpdstore sql``, the built-in reports).

No single switch makes SQL read-only (DESIGN.md §6): SQLite's ``mode=ro`` still
lets ``ATTACH`` and ``VACUUM INTO`` write other files, ``PRAGMA query_only`` can
be switched off by the SQL itself, and PostgreSQL's ``BEGIN READ ONLY`` can be
undone by ``SET TRANSACTION READ WRITE`` or by a second statement after
``COMMIT``.  So each backend gets several locks, any one of which refuses a write.

Each backend has its module: :mod:`rpdstore.db.readonly_sqlite` (an authorizer on
a connection of our own) and :mod:`rpdstore.db.readonly_postgresql` (a reader
role behind a function).  This one holds the entry point and what both share.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, cast

from rpdstore.db.engine import display_name, make_engine, sqlite_path
from rpdstore.errors import InputError, StoreError


@dataclass(frozen=True, slots=True)
class ResultTable:
    """What a query returned: its column names, in order, and its rows."""

    columns: tuple[str, ...]
    rows: list[tuple[Any, ...]]


def run_readonly(url: str, sql: str, params: Mapping[str, Any] | None = None) -> ResultTable:
    """Run one query, ``sql``, on the store at ``url`` without any way to change anything.

    ``params`` fill ``:name`` placeholders (as in SQLAlchemy's ``text()``) on
    both backends.  Anything refused, and any SQL error, raises
    :class:`InputError` naming the store, with the database's own one-line
    message where it has one; nothing is ever written.

    On PostgreSQL the first call creates the role ``rpdstore_reader`` and
    grants it SELECT on the store's schema (the first schema of the URL's
    ``search_path``, else ``public``).  When the connecting user may not do
    that (or may not become the reader), the SQL still runs as one statement
    in a read-only transaction that is rolled back, but with the user's own
    rights: it can then read whatever the user can.
    """
    values = dict(params or {})
    shown = display_name(url)
    if first_word(sql) is None:
        raise InputError(shown, "nothing to run: the SQL is empty")
    engine = make_engine(url)  # also turns a URL SQLAlchemy cannot use into a StoreError
    try:
        backend = engine.dialect.name
        if backend == "sqlite":
            path = sqlite_path(url)
            if path is None:
                raise StoreError(f"store {shown} is in memory: there is nothing to read")
            from rpdstore.db.readonly_sqlite import run_sqlite

            return run_sqlite(path, sql, values)
        if backend == "postgresql":
            from rpdstore.db.readonly_postgresql import run_postgresql

            return run_postgresql(engine, shown, sql, values)
        raise StoreError(f"store {shown}: SQL can only be run on SQLite and PostgreSQL stores")
    finally:
        engine.dispose()


# -- messages --------------------------------------------------------------------------

_LEADING = re.compile(r"(?:\s+|--[^\n]*|/\*.*?\*/|;|\()*", re.S)
_KEYWORD = re.compile(r"[A-Za-z]+")


def first_word(sql: str) -> str | None:
    """The statement's first keyword (for messages); None when there is no statement."""
    start = cast(re.Match[str], _LEADING.match(sql)).end()  # matches, if only ""
    if start == len(sql):
        return None
    keyword = _KEYWORD.match(sql, start)
    return keyword.group(0).upper() if keyword else "that statement"


def refused(shown: str, what: str, why: str = "only reads are allowed") -> InputError:
    return InputError(shown, f"read-only: the SQL tried to {what} ({why}); nothing was changed")


def not_a_query(shown: str, sql: str) -> InputError:
    why = "only a query may run: SELECT, VALUES, TABLE or WITH ... SELECT"
    return refused(shown, f"run {first_word(sql)}", why)


def several(shown: str) -> InputError:
    return InputError(
        shown,
        "read-only: the SQL holds more than one statement (only one query may run); "
        "nothing was run",
    )


def one_line(message: str) -> str:
    return " ".join(message.strip().splitlines())
