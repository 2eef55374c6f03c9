"""Read-only SQL on PostgreSQL (see :mod:`rpdstore.db.readonly`).

PostgreSQL: exactly one statement (parsed as a prepared statement, which the
server refuses to hold several of), in a ``READ ONLY`` transaction that is
always rolled back and that must not have needed a transaction id (anything
written, even a large object, needs one).  The statement must return rows; a
statement that does not (``SET``, ``COPY``, ``RESET ROLE``...) is refused before
it runs.  And it runs as the role ``rpdstore_reader`` (NOLOGIN, SELECT on the
store's tables and nothing more), set up here the first time.  ``SET ROLE``
alone is not enough: the SQL can leave it within one statement with
``set_config('role', ...)`` (and ``session_authorization``) and then read
server files, as measured.  So the statement runs inside a ``SECURITY DEFINER``
function owned by the reader, where PostgreSQL refuses any change of role, and
which is ``STABLE``, so PostgreSQL also refuses any data-changing statement in it.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any, cast

from sqlalchemy import Engine

from rpdstore.db.engine import unescape_nul
from rpdstore.db.readonly import (
    Bounded,
    Limits,
    ResultTable,
    not_a_query,
    one_line,
    refused,
    several,
    timed_out,
)
from rpdstore.db.readonly_postgresql_reader import reader_function, reader_ready
from rpdstore.errors import InputError, StoreError

if TYPE_CHECKING:
    import psycopg
    from psycopg.pq.abc import PGresult

_USER_STATEMENT = b"rpdstore_user"
_CALL_STATEMENT = b"rpdstore_call"
#: Temporary files a statement may write (sorts and hashes past work_mem), in
#: kB; setting it needs a superuser (or SET granted on it), else the server's
#: own setting holds.
TEMP_FILE_LIMIT_KB = 1_048_576
#: Memory per sort or hash of a statement, past which it spills to temporary files.
WORK_MEM = "16MB"

_WORD = re.compile(r"[\w$]+")
_E_STRING = re.compile(r"[Ee]'(?:[^'\\]|\\.|'')*'?", re.S)
_QUOTED = {"'": re.compile(r"'(?:[^']|'')*'?"), '"': re.compile(r'"(?:[^"]|"")*"?')}
_LINE_COMMENT = re.compile(r"--[^\n]*")
_COMMENT_MARK = re.compile(r"/\*|\*/")
_DOLLAR_QUOTE = re.compile(r"\$(?:[^\W\d][\w]*)?\$")
_PARAM = re.compile(r":([^\W\d]\w*)")


def _numbered(sql: str) -> tuple[str, list[str]]:
    """``sql`` with ``:name`` placeholders as ``$1``, ``$2``...; and the names in that order.

    Strings, quoted names, comments, ``::`` casts and ``a[lo:hi]`` slices are left alone.
    """
    out: list[str] = []
    names: list[str] = []
    i = 0
    while i < len(sql):
        c = sql[i]
        end = i + 1
        if c in "eE" and sql.startswith("'", i + 1):
            end = cast(re.Match[str], _E_STRING.match(sql, i)).end()
        elif c.isalnum() or c == "_":
            end = cast(re.Match[str], _WORD.match(sql, i)).end()
        elif c in _QUOTED:
            end = cast(re.Match[str], _QUOTED[c].match(sql, i)).end()
        elif sql.startswith("--", i):
            end = cast(re.Match[str], _LINE_COMMENT.match(sql, i)).end()
        elif sql.startswith("/*", i):
            depth, end = 0, len(sql)  # PostgreSQL's block comments nest
            for mark in _COMMENT_MARK.finditer(sql, i):
                depth += 1 if mark.group() == "/*" else -1
                if depth == 0:
                    end = mark.end()
                    break
        elif c == "$" and (tag := _DOLLAR_QUOTE.match(sql, i)):
            close = sql.find(tag.group(), tag.end())
            end = len(sql) if close < 0 else close + len(tag.group())
        elif sql.startswith("::", i):
            end = i + 2
        elif c == ":" and (param := _PARAM.match(sql, i)) and not _WORD.match(sql[i - 1 : i]):
            if param.group(1) not in names:
                names.append(param.group(1))
            out.append(f"${names.index(param.group(1)) + 1}")
            i = param.end()
            continue
        out.append(sql[i:end])
        i = end
    return "".join(out), names


def run_postgresql(
    engine: Engine, shown: str, sql: str, values: dict[str, Any], limits: Limits
) -> ResultTable:
    import psycopg
    from psycopg.types.string import TextLoader

    query, names = _numbered(sql)
    missing = [n for n in names if n not in values]
    if missing:
        raise InputError(shown, f"the SQL uses :{missing[0]} but no value was given for it")
    with engine.connect() as sa_conn:  # connection failures become StoreError (engine.py)
        conn = cast("psycopg.Connection[Any]", sa_conn.connection.driver_connection)
        try:
            if conn.info.transaction_status != psycopg.pq.TransactionStatus.IDLE:
                conn.rollback()  # SQLAlchemy's first-connect checks may leave one open
            conn.autocommit = True
            if conn.info.server_version < 140000:
                raise StoreError(
                    f"store {shown}: rpdstore sql needs PostgreSQL 14 or later (it checks "
                    "the functions of a query parsed in a BEGIN ATOMIC function)"
                )
            # json as text, as SQLite returns it (psycopg would parse it).
            for json_type in ("json", "jsonb"):
                conn.adapters.register_loader(json_type, TextLoader)
            return _query_postgresql(conn, shown, sql, query, [values[n] for n in names], limits)
        except (psycopg.OperationalError, psycopg.errors.InternalError) as e:
            # The connection failed, or a catalog row changed under the reader's
            # setup ("tuple concurrently updated").
            raise StoreError(f"store {shown}: {one_line(str(e))}; retry") from None
        finally:
            # Whatever the session kept (prepared statements, the reader
            # function) ends with it: the connection is closed.
            sa_conn.invalidate()


def _query_postgresql(
    conn: psycopg.Connection[Any],
    shown: str,
    sql: str,
    query: str,
    values: list[Any],
    limits: Limits,
) -> ResultTable:
    from psycopg.adapt import PyFormat, Transformer

    pg = conn.pgconn
    encoding = conn.info.encoding
    dumper = Transformer(conn)
    dumped = dumper.dump_sequence(values, [PyFormat.TEXT] * len(values)) if values else []
    oids = list(dumper.types or ()) if values else None  # psycopg's types, as its execute() sends
    # Parsing and describing run nothing: the server refuses several statements
    # in one prepared statement, and says what the query returns.
    _checked(pg.prepare(_USER_STATEMENT, query.encode(encoding), oids), shown)
    described = _checked(pg.describe_prepared(_USER_STATEMENT), shown)
    if described.nfields == 0:
        raise not_a_query(shown, sql)
    if described.nparams != len(values):
        raise InputError(shown, "the SQL has $N placeholders: give parameters as :name")
    columns = tuple((described.fname(i) or b"").decode(encoding) for i in range(described.nfields))
    reader = reader_ready(conn, shown)
    call = reader_function(conn, shown, reader, query, columns, described, _checked)
    param_types = [described.param_type(i) for i in range(described.nparams)]
    _checked(pg.prepare(_CALL_STATEMENT, call.encode(encoding), param_types), shown)
    _checked(pg.exec_(b"BEGIN READ ONLY"), shown)
    try:
        _limit(pg, shown, limits)
        # None is SQL NULL here, whatever the stub of send_query_prepared says.
        rows = _fetch(conn, shown, cast("list[bytes]", dumped), limits)
        written = _checked(pg.exec_(b"SELECT txid_current_if_assigned()"), shown)
        if written.get_value(0, 0) is not None:  # a belt: the allow-list lets none by
            raise refused(shown, "write to the database")
    finally:
        pg.exec_(b"ROLLBACK")
    return ResultTable(columns, [tuple(_unescaped(v) for v in row) for row in rows])


def _limit(pg: Any, shown: str, limits: Limits) -> None:
    """Bound the transaction's statement: time, locks, memory and temporary files."""
    ms = max(1, round(limits.timeout * 1000))
    for setting in (
        f"statement_timeout = {ms}",
        f"lock_timeout = {ms}",
        # A client that stops mid-transaction (suspended, cut off) frees the
        # server a little after the time limit.
        f"idle_in_transaction_session_timeout = {ms + 10_000}",
        f"work_mem = '{WORK_MEM}'",
    ):
        _checked(pg.exec_(f"SET LOCAL {setting}".encode()), shown)
    # Only a superuser (or a role granted SET on it) may lower it: try.
    _checked(pg.exec_(b"SAVEPOINT rpdstore_limits"), shown)
    tried = pg.exec_(f"SET LOCAL temp_file_limit = {TEMP_FILE_LIMIT_KB}".encode())
    if tried.status != _command_ok():
        _checked(pg.exec_(b"ROLLBACK TO SAVEPOINT rpdstore_limits"), shown)
    _checked(pg.exec_(b"RELEASE SAVEPOINT rpdstore_limits"), shown)


def _command_ok() -> Any:
    from psycopg.pq import ExecStatus

    return ExecStatus.COMMAND_OK


#: Rows per result from the server where libpq has chunked mode (17 and
#: later): one result per row (single-row mode) costs a Python round per row.
_CHUNK_ROWS = 100


def _fetch(
    conn: psycopg.Connection[Any], shown: str, dumped: list[bytes], limits: Limits
) -> list[tuple[Any, ...]]:
    """The call's rows, a few at a time from the server, refused past ``limits``."""
    from psycopg import pq
    from psycopg.adapt import Transformer
    from psycopg.pq import ExecStatus

    pg = conn.pgconn
    pg.send_query_prepared(_CALL_STATEMENT, dumped)
    if pq.version() >= 170000:
        pg.set_chunked_rows_mode(_CHUNK_ROWS)
    else:
        pg.set_single_row_mode()
    loader = Transformer(conn)
    bounded = Bounded(shown, limits)
    rows = (ExecStatus.SINGLE_TUPLE, ExecStatus.TUPLES_CHUNK)
    try:
        while (result := pg.get_result()) is not None:
            if result.status in rows:
                loader.set_pgresult(result)
                bounded.add(loader.load_rows(0, result.ntuples, tuple))
            elif result.status != ExecStatus.TUPLES_OK:  # TUPLES_OK: the end of the rows
                while pg.get_result() is not None:  # the connection is ready again
                    pass
                _checked(result, shown, limits)
    except InputError:
        if pg.is_busy() or pg.transaction_status == pq.TransactionStatus.ACTIVE:
            pg.get_cancel().cancel()  # rows still coming: stop the server sending them
            while pg.get_result() is not None:
                pass
        raise
    return bounded.rows


def _unescaped(value: Any) -> Any:
    if isinstance(value, list):  # an array
        return [_unescaped(v) for v in value]
    return unescape_nul(value) if isinstance(value, str) else value


def _checked(result: PGresult, shown: str, limits: Limits | None = None) -> PGresult:
    """``result``, or the error it reports as one line (a refusal where it is one)."""
    from psycopg.pq import DiagnosticField, ExecStatus

    if result.status in (ExecStatus.COMMAND_OK, ExecStatus.TUPLES_OK):
        return result
    state = (result.error_field(DiagnosticField.SQLSTATE) or b"").decode()
    primary = one_line((result.error_field(DiagnosticField.MESSAGE_PRIMARY) or b"?").decode())
    non_volatile = re.fullmatch(r"(.+) is not allowed in a non-volatile function", primary)
    if state == "42601" and "multiple commands" in primary:
        raise several(shown)
    if non_volatile:  # the reader function is STABLE: it refuses anything but a query
        what = non_volatile.group(1)
        if what == "SELECT":  # a SELECT that writes: WITH ... (DELETE ... RETURNING)
            what = "SELECT with a data-changing WITH"
        raise refused(shown, f"run {what}", "only a query that reads may run")
    utility = re.fullmatch(r"(\w+) is not yet supported in unquoted SQL function body", primary)
    if utility:  # EXPLAIN (ANALYZE runs the query, unchecked), SHOW...: rows, but no query
        why = "only a query may run: SELECT, VALUES, TABLE or WITH ... SELECT"
        raise refused(shown, f"run {utility.group(1)}", why)
    # query_canceled by statement_timeout, lock_not_available by lock_timeout.
    if limits is not None and state in ("57014", "55P03"):
        raise timed_out(shown, limits)
    if state == "53400" and "temp_file_limit" in primary:  # configuration_limit_exceeded
        raise InputError(
            shown,
            f"the query needed more than {TEMP_FILE_LIMIT_KB // 1024:,} MB of temporary files "
            "(temp_file_limit) and was stopped; narrow it (WHERE, LIMIT)",
        )
    # read_only_sql_transaction, active_sql_transaction, insufficient_privilege.
    if state in ("25006", "25001", "42501"):
        raise InputError(
            shown,
            f"read-only: the SQL was refused: {primary} (only reads of the store are "
            "allowed); nothing was changed",
        )
    raise InputError(shown, primary)
