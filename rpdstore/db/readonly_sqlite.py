"""Read-only SQL on SQLite (see :mod:`rpdstore.db.readonly`).

SQLite: a connection of our own on the file, opened ``mode=ro`` (never created),
``PRAGMA query_only``, no databases may be attached, and an authorizer that lets
the statement do nothing but read (:func:`_authorize`).  Python's ``sqlite3``
runs one statement per call.
"""

from __future__ import annotations

import re
import sqlite3
import time
from functools import partial
from pathlib import Path
from typing import Any

from rpdstore.db.direct import PROGRESS_STEPS, connect_read_only, error_for
from rpdstore.db.readonly import (
    MAX_VALUE_BYTES,
    Bounded,
    Limits,
    ResultTable,
    first_word,
    not_a_query,
    one_line,
    refused,
    several,
    timed_out,
    too_big,
)
from rpdstore.errors import InputError, StoreError

#: load_extension is off in Python's sqlite3, refused here all the same;
#: fts3_tokenizer (this SQLite has ENABLE_FTS3_TOKENIZER) returns a memory address
#: and, given one, installs it as code to call; rtreenode and rtreedepth are
#: debugging aids that parse any blob they are given.
_DENIED_FUNCTIONS = frozenset({"load_extension", "fts3_tokenizer", "rtreenode", "rtreedepth"})
#: Pragmas that only describe the schema (as statements or table-valued
#: functions such as pragma_table_info): none of them can set anything.
_SCHEMA_PRAGMAS = frozenset(
    [
        "table_info",
        "table_xinfo",
        "table_list",
        "index_list",
        "index_info",
        "index_xinfo",
        "foreign_key_list",
    ]
)
#: Table-valued functions declare their virtual table on first use in a
#: connection, which the authorizer sees as an UPDATE of sqlite_master; these
#: are declared before the authorizer is installed, so queries may use them.
_TABLE_FUNCTIONS = ("json_each", "json_tree", *(f"pragma_{p}" for p in sorted(_SCHEMA_PRAGMAS)))
_SCHEMA_TABLES = ("sqlite_master", "sqlite_temp_master")
_READS = frozenset({sqlite3.SQLITE_SELECT, sqlite3.SQLITE_READ, sqlite3.SQLITE_RECURSIVE})
_ACTIONS = {
    code: name[7:].lower().replace("_", " ")
    for name, code in vars(sqlite3).items()
    if name.startswith(("SQLITE_CREATE_", "SQLITE_DROP_"))
    or name in ("SQLITE_DETACH", "SQLITE_REINDEX", "SQLITE_ANALYZE")
}


def _authorize(
    denied: list[str], action: int, arg1: str | None, arg2: str | None, *_: str | None
) -> int:
    """Allow reads, functions and schema pragmas; refuse (and note) anything else.

    A view's reads of its tables come as READ, a recursive CTE as RECURSIVE.
    """
    if action in _READS:
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_FUNCTION and (arg2 or "").lower() not in _DENIED_FUNCTIONS:
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_PRAGMA and (arg1 or "").lower() in _SCHEMA_PRAGMAS:
        return sqlite3.SQLITE_OK
    denied.append(_sqlite_action(action, arg1, arg2))
    return sqlite3.SQLITE_DENY


def _sqlite_action(action: int, arg1: str | None, arg2: str | None) -> str:
    """What a refused authorizer action would have done, for the message."""
    if action == sqlite3.SQLITE_UPDATE and arg1 in _SCHEMA_TABLES:
        return "use a table-valued function other than json_each, json_tree and pragma_table_info"
    if arg1 in _SCHEMA_TABLES:  # CREATE, DROP, ANALYZE... write the schema table
        return (
            "change the temporary schema" if arg1 == "sqlite_temp_master" else "change the schema"
        )
    if action == sqlite3.SQLITE_INSERT:
        return f"insert into {arg1!r}"
    if action == sqlite3.SQLITE_DELETE:
        return f"delete from {arg1!r}"
    if action == sqlite3.SQLITE_UPDATE:
        return f"update {arg1!r}"
    if action == sqlite3.SQLITE_ATTACH:  # VACUUM attaches a temporary database
        return f"attach {arg1!r}" if arg1 else "VACUUM (or attach a temporary database)"
    if action == sqlite3.SQLITE_PRAGMA:
        return f"run PRAGMA {arg1}" + ("" if arg2 is None else f" = {arg2}")
    if action == sqlite3.SQLITE_FUNCTION:
        return f"call {arg2}()"
    if action == sqlite3.SQLITE_ALTER_TABLE:
        return f"alter table {arg2!r}"
    if action in (sqlite3.SQLITE_TRANSACTION, sqlite3.SQLITE_SAVEPOINT):
        return f"{arg1} a transaction" + ("" if arg2 is None else f" (savepoint {arg2!r})")
    verb = _ACTIONS.get(action, f"take action {action}")
    return f"{verb} {arg1!r}" if arg1 else verb


#: SQLite limits for a user's statement (``sqlite3_limit``), beyond the values
#: (MAX_VALUE_BYTES): its text, and the program SQLite compiles it to.
_SQL_LIMITS = {
    sqlite3.SQLITE_LIMIT_SQL_LENGTH: 1_000_000,
    # LIKE and GLOB compare a pattern at every place of the text: a pattern of
    # 20,000 characters against a value of 40 MB is hours in one call, which
    # no progress handler interrupts (SQLite's security advice: keep it small).
    sqlite3.SQLITE_LIMIT_LIKE_PATTERN_LENGTH: 100,
    sqlite3.SQLITE_LIMIT_VDBE_OP: 1_000_000,
    sqlite3.SQLITE_LIMIT_ATTACHED: 0,
}


#: The largest width or precision printf() and format() take: SQLite 3.40
#: writes ``%.*c`` character by character even past SQLITE_LIMIT_LENGTH, and
#: returns NULL after it (9e8: 20 s in one call, no progress handler call).
MAX_PRINTF_WIDTH = 100_000
_PRINTF_SPEC = re.compile(r"%[-+ 0#,!]*(\*|\d+)?(?:\.(\*|\d+))?(.)", re.S)


def _number(value: Any) -> float:
    try:
        return abs(float(value))
    except (TypeError, ValueError):
        return 0.0


def _printf(aux: sqlite3.Connection, problems: list[str], fmt: Any, *args: Any) -> Any:
    """SQLite's own printf(), run on ``aux``, once no width or precision is too large."""
    if isinstance(fmt, str):
        used = 0
        for spec in _PRINTF_SPEC.finditer(fmt):
            for part in spec.group(1), spec.group(2):
                if part == "*":
                    size = _number(args[used]) if used < len(args) else 0.0
                    used += 1
                else:
                    size = float(part or 0)
                if size > MAX_PRINTF_WIDTH:
                    # sqlite3 reports only "user-defined function raised exception".
                    problems.append(
                        f"asked printf() for a width or precision of {size:.0f}: "
                        f"at most {MAX_PRINTF_WIDTH:,}"
                    )
                    raise ValueError(problems[-1])
            used += spec.group(3) != "%"
    return _builtin(aux, problems, "printf", (fmt, *args))


def _builtin(aux: sqlite3.Connection, problems: list[str], name: str, args: tuple[Any, ...]) -> Any:
    """SQLite's own function ``name`` on ``args``, run on the connection ``aux``."""
    marks = ", ".join("?" * len(args))
    try:
        return aux.execute(f"SELECT {name}({marks})", args).fetchone()[0]
    except sqlite3.Error as e:  # sqlite3 reports "user-defined function raised exception"
        if "too big" in str(e):
            problems.append(
                "made a value too big (string or blob too big): a value may hold at most "
                f"{MAX_VALUE_BYTES:,} bytes"
            )
        else:
            problems.append(f"failed in {name}(): {e}")
        raise ValueError(problems[-1]) from None


#: Comparisons instr(), replace() and trim() may make in one call: SQLite
#: compares the pattern at every place of the text (a text of 4 MB and a
#: pattern of 40 kB: 16 s in one call, no progress handler call).
MAX_COMPARISONS = 1_000_000_000
_COMPARING = ("instr", "replace", "trim", "ltrim", "rtrim")


def _length(value: Any) -> int:
    return len(value) if isinstance(value, str | bytes) else 32


def _compare(
    aux: sqlite3.Connection, problems: list[str], name: str, text: Any, pattern: Any, *rest: Any
) -> Any:
    """SQLite's own ``name()``, run on ``aux``, when its text and pattern are not too long."""
    work = _length(text) * _length(pattern)
    if work > MAX_COMPARISONS:
        problems.append(
            f"asked {name}() to compare a pattern of {_length(pattern):,} at every place of "
            f"a text of {_length(text):,}: at most {MAX_COMPARISONS:,} comparisons"
        )
        raise ValueError(problems[-1])
    return _builtin(aux, problems, name, (text, pattern, *rest))


class _Deadline:
    """A progress handler that stops the statement once its time is up.

    SQLite calls it every PROGRESS_STEPS virtual-machine steps (about a
    millisecond), while it runs and while rows are fetched; a true answer
    interrupts the statement (SQLITE_INTERRUPT).  Being a Python call, it also
    lets Ctrl-C and SIGTERM run, as ``direct.interruptible`` does.
    """

    def __init__(self, seconds: float) -> None:
        self.end = time.monotonic() + seconds
        self.passed = False

    def __call__(self) -> int:
        if time.monotonic() > self.end:
            self.passed = True
        return self.passed


def run_sqlite(path: Path, sql: str, values: dict[str, Any], limits: Limits) -> ResultTable:
    shown = str(path)
    denied: list[str] = []
    problems: list[str] = []  # of _printf and _compare
    # Never creates or writes the file (query_only; mode=ro where you may not
    # write it), each statement its own read transaction, Ctrl-C stops a long one.
    conn = connect_read_only(path)
    deadline = _Deadline(limits.timeout)
    aux: sqlite3.Connection | None = None
    try:
        conn.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, MAX_VALUE_BYTES)
        for limit, value in _SQL_LIMITS.items():
            conn.setlimit(limit, value)
        for function in _TABLE_FUNCTIONS:
            conn.execute(f"SELECT * FROM {function}('[]')").fetchall()
        aux = sqlite3.connect(":memory:", check_same_thread=False)
        aux.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, MAX_VALUE_BYTES)
        for name in ("printf", "format"):
            conn.create_function(name, -1, partial(_printf, aux, problems), deterministic=True)
        for name in _COMPARING:  # their one-argument forms are linear: SQLite's own
            nargs = 3 if name == "replace" else 2
            guarded = partial(_compare, aux, problems, name)
            conn.create_function(name, nargs, guarded, deterministic=True)
        conn.set_authorizer(partial(_authorize, denied))
        conn.set_progress_handler(deadline, PROGRESS_STEPS)
        cursor = conn.execute(sql, values)
        if cursor.description is None:
            raise not_a_query(shown, sql)
        columns = tuple(d[0] for d in cursor.description)
        result = Bounded(shown, limits)
        while batch := cursor.fetchmany(result.next_batch()):
            result.add(batch)
        return ResultTable(columns, result.rows)
    except sqlite3.Error as e:
        if deadline.passed:
            raise timed_out(shown, limits) from None
        if problems:
            raise InputError(shown, f"the query {problems[0]}; nothing was changed") from None
        raise _sqlite_error(e, denied, path, sql) from None
    finally:
        conn.close()
        if aux is not None:
            aux.close()


def _sqlite_error(
    e: sqlite3.Error, denied: list[str], path: Path, sql: str
) -> InputError | StoreError:
    shown = str(path)
    if denied:
        what = denied[0]
        return refused(shown, f"{what} with {first_word(sql)}" if "schema" in what else what)
    code = getattr(e, "sqlite_errorcode", 0) & 0xFF
    if code == sqlite3.SQLITE_READONLY:  # a write the authorizer let by: query_only held
        return refused(shown, f"write the store with {first_word(sql)}")
    store_level = error_for(e, path, shown)  # Ctrl-C, a damaged store, busy ...: as elsewhere
    if store_level is not None:
        return store_level
    if isinstance(e, sqlite3.ProgrammingError) and "one statement at a time" in str(e):
        return several(shown)
    if code == sqlite3.SQLITE_TOOBIG or (
        isinstance(e, sqlite3.DataError) and "too big" in str(e)  # a parameter
    ):
        return too_big(shown, "made or read a value too big (string or blob too big)")
    return InputError(shown, one_line(str(e)))
