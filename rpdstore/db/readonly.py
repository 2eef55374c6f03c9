"""Run a user's SQL strictly read-only (``rpdstore sql``, the built-in reports).

No single switch makes SQL read-only (DESIGN.md §6): SQLite's ``mode=ro`` still
lets ``ATTACH`` and ``VACUUM INTO`` write other files, ``PRAGMA query_only`` can
be switched off by the SQL itself, and PostgreSQL's ``BEGIN READ ONLY`` can be
undone by ``SET TRANSACTION READ WRITE`` or by a second statement after
``COMMIT``.  So each backend gets several locks, any one of which refuses a write.

Nor does read-only mean harmless: a query can run for ever (a recursive CTE
with no end), build a value of gigabytes (``randomblob(9e8)``) or return more
rows than memory holds.  So every statement runs under :class:`Limits`: a time
limit, a largest value, and a bound on the rows and bytes of the result held
in memory; each ends the statement with a one-line :class:`InputError` naming
the limit and the option that raises it.

Each backend has its module: :mod:`rpdstore.db.readonly_sqlite` (an authorizer on
a connection of our own, SQLite's limits and a progress handler) and
:mod:`rpdstore.db.readonly_postgresql` (a reader role per store behind a
function whose every function is checked against an allow-list, and the
server's timeouts).  This one holds the entry point and what both share.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any, cast

from rpdstore.db.engine import display_name, make_engine, sqlite_path
from rpdstore.errors import InputError, StoreError, UsageError


@dataclass(frozen=True, slots=True)
class ResultTable:
    """What a query returned: its column names, in order, and its rows."""

    columns: tuple[str, ...]
    rows: list[tuple[Any, ...]]


#: Seconds a statement may run (``--timeout``).
DEFAULT_TIMEOUT = 30.0
#: Rows of a result held in memory (``--max-rows``).
DEFAULT_MAX_ROWS = 100_000
#: Bytes of a result held in memory (``--max-bytes``): the sum of its values'
#: sizes, text counted in characters, numbers as 8.
DEFAULT_MAX_BYTES = 100_000_000
#: The largest value (text or blob) a statement may make or read, in bytes;
#: SQLite's SQLITE_LIMIT_LENGTH (its default is 1 GB).
MAX_VALUE_BYTES = 50_000_000


@dataclass(frozen=True, slots=True)
class Limits:
    """What one statement may use; each is a one-line error past it."""

    timeout: float = DEFAULT_TIMEOUT  # seconds
    max_rows: int = DEFAULT_MAX_ROWS
    max_bytes: int = DEFAULT_MAX_BYTES

    def __post_init__(self) -> None:
        if not self.timeout > 0:  # also NaN
            raise UsageError(f"--timeout must be more than 0 seconds, not {self.timeout}")
        if self.max_rows < 1 or self.max_bytes < 1:
            raise UsageError("--max-rows and --max-bytes must be at least 1")


def run_readonly(
    url: str,
    sql: str,
    params: Mapping[str, Any] | None = None,
    limits: Limits | None = None,
) -> ResultTable:
    """Run one query, ``sql``, on the store at ``url`` without any way to change anything.

    ``params`` fill ``:name`` placeholders (as in SQLAlchemy's ``text()``) on
    both backends.  Anything refused, and any SQL error, raises
    :class:`InputError` naming the store, with the database's own one-line
    message where it has one; nothing is ever written.  ``limits`` (default
    :class:`Limits`) bound the statement's time, its values and its result.

    On PostgreSQL the first call creates the store's own reader role (see
    :func:`rpdstore.db.readonly_postgresql.reader_role`) and grants it SELECT on
    the store's schema (the first schema of the URL's ``search_path``, else
    ``public``) and nothing else.  When the connecting user may not do that (or
    may not become the reader), the SQL still runs as one checked statement in
    a read-only transaction that is rolled back, but with the user's own
    rights: it can then read whatever the user can.
    """
    limits = limits or Limits()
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

            return run_sqlite(path, sql, values, limits)
        if backend == "postgresql":
            from rpdstore.db.readonly_postgresql import run_postgresql

            return run_postgresql(engine, shown, sql, values, limits)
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


def timed_out(shown: str, limits: Limits) -> InputError:
    return InputError(
        shown,
        f"the query ran past its time limit of {limits.timeout:g} s and was stopped "
        "(pass --timeout SECONDS to allow more); nothing was changed",
    )


def too_big(shown: str, problem: str) -> InputError:
    return InputError(
        shown,
        f"the query {problem}: a value may hold at most {MAX_VALUE_BYTES:,} bytes; "
        "nothing was changed",
    )


_SIZED = frozenset({str, bytes, bytearray, memoryview})


def _size(value: Any) -> int:
    if type(value) in _SIZED:
        return len(value)
    if isinstance(value, list):  # a PostgreSQL array
        return sum(map(_size, value)) + 8
    return 8


class Bounded:
    """Rows of a result, added batch by batch, refused past ``limits``.

    Sizes are summed a batch at a time (per value in Python, it was slower than
    fetching); :meth:`next_batch` keeps a batch small enough that one batch
    cannot overshoot the byte limit much.
    """

    def __init__(self, shown: str, limits: Limits) -> None:
        self.shown, self.limits = shown, limits
        self.rows: list[tuple[Any, ...]] = []
        self.size = 0

    def add(self, batch: Sequence[tuple[Any, ...]]) -> None:
        limits = self.limits
        if len(self.rows) + len(batch) > limits.max_rows:
            raise self._over(f"more than {limits.max_rows:,} rows", "--max-rows N")
        flat = list(chain.from_iterable(batch))
        sized = [v for v in flat if type(v) in _SIZED]
        arrays = [v for v in flat if type(v) is list]
        self.size += sum(map(len, sized)) + 8 * (len(flat) - len(sized)) + sum(map(_size, arrays))
        if self.size > limits.max_bytes:
            raise self._over(f"more than {limits.max_bytes:,} bytes", "--max-bytes N")
        self.rows.extend(batch)

    def next_batch(self, most: int = 1000) -> int:
        """How many rows to fetch next: about half the room left, in rows seen so far."""
        if not self.rows:
            return 1
        average = max(1.0, self.size / len(self.rows))
        room = self.limits.max_bytes - self.size
        return max(1, min(most, int(room / average / 2)))

    def _over(self, what: str, option: str) -> InputError:
        return InputError(
            self.shown,
            f"the result holds {what}, the limit for a result held in memory "
            f"(pass {option} to allow more, or narrow the query: WHERE, LIMIT)",
        )
