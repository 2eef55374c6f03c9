"""Read-only SQL on SQLite (see :mod:`rpdstore.db.readonly`).

SQLite: a connection of our own on the file, opened ``mode=ro`` (never created),
``PRAGMA query_only``, no databases may be attached, and an authorizer that lets
the statement do nothing but read (:func:`_authorize`).  Python's ``sqlite3``
runs one statement per call.
"""

from __future__ import annotations

import sqlite3
from functools import partial
from pathlib import Path
from typing import Any

from rpdstore.db.direct import connect_read_only, error_for
from rpdstore.db.readonly import (
    ResultTable,
    first_word,
    not_a_query,
    one_line,
    refused,
    several,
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


def run_sqlite(path: Path, sql: str, values: dict[str, Any]) -> ResultTable:
    shown = str(path)
    denied: list[str] = []
    # Never creates or writes the file (query_only; mode=ro where you may not
    # write it), each statement its own read transaction, Ctrl-C stops a long one.
    conn = connect_read_only(path)
    try:
        conn.setlimit(sqlite3.SQLITE_LIMIT_ATTACHED, 0)
        for function in _TABLE_FUNCTIONS:
            conn.execute(f"SELECT * FROM {function}('[]')").fetchall()
        conn.set_authorizer(partial(_authorize, denied))
        cursor = conn.execute(sql, values)
        if cursor.description is None:
            raise not_a_query(shown, sql)
        columns = tuple(d[0] for d in cursor.description)
        return ResultTable(columns, cursor.fetchall())
    except sqlite3.Error as e:
        raise _sqlite_error(e, denied, path, sql) from None
    finally:
        conn.close()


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
    return InputError(shown, one_line(str(e)))
