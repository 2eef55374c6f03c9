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
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

from sqlalchemy import Engine

from rpdstore.db.engine import unescape_nul
from rpdstore.db.readonly import ResultTable, not_a_query, one_line, refused, several
from rpdstore.errors import InputError, StoreError

if TYPE_CHECKING:
    import psycopg
    from psycopg.pq.abc import PGresult

_READER = "rpdstore_reader"
#: Advisory lock serialising the reader's setup ("rpdr"); not the writers' lock.
_SETUP_LOCK = 0x72706472
_USER_STATEMENT = b"rpdstore_user"
_CALL_STATEMENT = b"rpdstore_call"

_READY = f"""
SELECT r.oid IS NOT NULL,
       r.rolsuper OR r.rolcreaterole OR r.rolcreatedb OR r.rolreplication OR r.rolbypassrls
         OR EXISTS (SELECT FROM pg_auth_members m WHERE m.member = r.oid),
       has_schema_privilege(r.oid, s.oid, 'USAGE') AND NOT EXISTS (
         SELECT FROM pg_class c WHERE c.relnamespace = s.oid
         AND c.relkind IN ('r', 'p', 'v', 'm', 'f')
         AND NOT has_table_privilege(r.oid, c.oid, 'SELECT')),
       has_database_privilege(r.oid, current_database(), 'TEMPORARY'),
       pg_has_role(current_user, r.oid, 'MEMBER'),
       s.nspname, current_database()
FROM pg_namespace s LEFT JOIN pg_roles r ON r.rolname = '{_READER}'
WHERE s.nspname = current_schema()
"""

#: Type names for the reader function's signature; True for a pseudo-type
#: (void...) that a function cannot return.
_TYPES = """
SELECT format_type(x.o, x.m), t.typtype = 'p' AND x.o <> 'record'::regtype
FROM unnest(%s::oid[], %s::int4[]) WITH ORDINALITY AS x(o, m, n)
JOIN pg_type t ON t.oid = x.o ORDER BY x.n
"""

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


def run_postgresql(engine: Engine, shown: str, sql: str, values: dict[str, Any]) -> ResultTable:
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
            # json as text, as SQLite returns it (psycopg would parse it).
            for json_type in ("json", "jsonb"):
                conn.adapters.register_loader(json_type, TextLoader)
            return _query_postgresql(conn, shown, sql, query, [values[n] for n in names])
        except (psycopg.OperationalError, psycopg.errors.InternalError) as e:
            # The connection failed, or a catalog row changed under the reader's
            # setup ("tuple concurrently updated").
            raise StoreError(f"store {shown}: {one_line(str(e))}; retry") from None
        finally:
            # Whatever the session kept (advisory locks, prepared statements,
            # the reader function) ends with it: the connection is closed.
            sa_conn.invalidate()


def _query_postgresql(
    conn: psycopg.Connection[Any], shown: str, sql: str, query: str, values: list[Any]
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
    statement = _USER_STATEMENT
    if _reader_ready(conn, shown):
        call = _reader_call(conn, shown, query, columns, described)
        if call is not None:
            param_types = [described.param_type(i) for i in range(described.nparams)]
            _checked(pg.prepare(_CALL_STATEMENT, call.encode(encoding), param_types), shown)
            statement = _CALL_STATEMENT
    _checked(pg.exec_(b"BEGIN READ ONLY"), shown)
    try:
        # None is SQL NULL here, whatever the stub of exec_prepared says.
        result = _checked(pg.exec_prepared(statement, cast("list[bytes]", dumped)), shown)
        written = _checked(pg.exec_(b"SELECT txid_current_if_assigned()"), shown)
        if written.get_value(0, 0) is not None:  # e.g. lo_create(), which READ ONLY lets by
            raise refused(shown, "write to the database")
        loader = Transformer(conn)
        loader.set_pgresult(result)
        rows = loader.load_rows(0, result.ntuples, tuple)
    finally:
        pg.exec_(b"ROLLBACK")
    return ResultTable(columns, [tuple(_unescaped(v) for v in row) for row in rows])


def _unescaped(value: Any) -> Any:
    if isinstance(value, list):  # an array
        return [_unescaped(v) for v in value]
    return unescape_nul(value) if isinstance(value, str) else value


def _checked(result: PGresult, shown: str) -> PGresult:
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
    # read_only_sql_transaction, active_sql_transaction, insufficient_privilege.
    if state in ("25006", "25001", "42501"):
        raise InputError(
            shown,
            f"read-only: the SQL was refused: {primary} (only reads of the store are "
            "allowed); nothing was changed",
        )
    raise InputError(shown, primary)


def _reader_ready(conn: psycopg.Connection[Any], shown: str) -> bool:
    """Whether the reader role may read the store, setting it up first if needed and allowed."""
    import psycopg
    from psycopg import sql

    def check() -> tuple[bool, list[str], dict[str, sql.Composable]]:
        row = conn.execute(_READY).fetchone()
        if row is None:
            raise StoreError(
                f"store {shown}: no schema of its search_path exists; create it first "
                "(CREATE SCHEMA ...)"
            )
        exists, too_strong, can_read, can_temp, is_member, schema, database = row
        if too_strong:
            raise StoreError(
                f"role {_READER} may do more than read (superuser, CREATE..., or member of a "
                "role): revoke that, or drop the role and rpdstore creates it again"
            )
        steps = (
            [] if exists else ["CREATE ROLE {r} NOLOGIN NOINHERIT", "COMMENT ON ROLE {r} IS {c}"]
        )
        steps += [
            "GRANT USAGE ON SCHEMA {s} TO {r}",
            "GRANT SELECT ON ALL TABLES IN SCHEMA {s} TO {r}",
        ]
        steps += [] if can_temp else ["GRANT TEMPORARY ON DATABASE {d} TO {r}"]
        steps += [] if is_member else ["GRANT {r} TO CURRENT_USER"]
        names = {
            "r": sql.Identifier(_READER),
            "s": sql.Identifier(schema),
            "d": sql.Identifier(database),
            "c": sql.Literal("rpdstore: runs 'rpdstore sql' queries (SELECT on stores only)"),
        }
        return bool(exists and can_read and can_temp and is_member), steps, names

    ready, steps, names = check()
    if ready:
        return True
    for _ in range(2):  # twice when another process created the role meanwhile
        try:
            with conn.transaction():
                conn.execute("SELECT pg_advisory_xact_lock(%s, 0)", [_SETUP_LOCK])
                for step in steps:
                    conn.execute(sql.SQL(step).format(**names))
            break
        except psycopg.errors.InsufficientPrivilege:  # no CREATEROLE, not the owner...
            return False
        except (psycopg.errors.DuplicateObject, psycopg.errors.UniqueViolation):
            ready, steps, names = check()
    return check()[0]  # a GRANT on what one may not grant only warns


def _reader_call(
    conn: psycopg.Connection[Any],
    shown: str,
    query: str,
    columns: Sequence[str],
    described: PGresult,
) -> str | None:
    """Create the reader's function running ``query``; the SQL that calls it.

    None when the connecting user cannot become the reader after all.
    """
    import psycopg
    from psycopg import sql

    n_cols, n_params = described.nfields, described.nparams
    oids = [described.ftype(i) for i in range(n_cols)] + [
        described.param_type(i) for i in range(n_params)
    ]
    mods = [described.fmod(i) for i in range(n_cols)] + [-1] * n_params
    types = conn.execute(_TYPES, [oids, mods]).fetchall()
    for i, (name, pseudo) in enumerate(types[:n_cols]):
        if pseudo:
            raise InputError(
                shown,
                f"column {i + 1} ({columns[i]}) is of type {name}, which cannot be "
                "returned; cast it, e.g. ::text",
            )
    args = ", ".join(name for name, _ in types[n_cols:])
    using = " USING " + ", ".join(f"${i + 1}" for i in range(n_params)) if n_params else ""
    body = sql.SQL("BEGIN RETURN QUERY EXECUTE {}{}; END").format(query, sql.SQL(using))
    try:
        with conn.transaction():
            # Created by the reader, so SECURITY DEFINER runs the query as the
            # reader; in pg_temp, so it ends with the session.
            conn.execute(sql.SQL("SET LOCAL ROLE {}").format(sql.Identifier(_READER)))
            conn.execute(
                sql.SQL(
                    "CREATE FUNCTION pg_temp.rpdstore_read({}) RETURNS SETOF record "
                    "LANGUAGE plpgsql STABLE SECURITY DEFINER AS {}"
                ).format(sql.SQL(args), body.as_string(conn))
            )
    except psycopg.errors.InsufficientPrivilege:
        return None
    result_types = ", ".join(f"c{i + 1} {name}" for i, (name, _) in enumerate(types[:n_cols]))
    placeholders = ", ".join(f"${i + 1}" for i in range(n_params))
    return f"SELECT * FROM pg_temp.rpdstore_read({placeholders}) AS r({result_types})"
