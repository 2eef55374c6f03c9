"""Hostile SQL through ``rpdstore sql`` and the reports' read-only path, on both backends.

Each statement of the corpus is refused, or stopped at a limit, with one line
and leaves the store as it was (every table's rows; on PostgreSQL also the
sequences and large objects); on PostgreSQL none leaves a lock behind and no
store reads another's tables.  ``test_readonly.py`` holds the attacks on
writes (INSERT, ATTACH, SET ROLE...); this file holds what read-only alone did
not stop: time, memory, and functions with side effects.  Most statements run
through the library (``run_readonly``), a few through the real CLI.

The time limits here are a fraction of a second: a test waits for a limit to
stop a statement, never for a statement to finish.
"""

from __future__ import annotations

import subprocess
from typing import Any

import pytest
import sqlalchemy as sa
from helpers import RPDSTORE, settings_sequence, store_content

from rpdstore import reports
from rpdstore.data import sample_path
from rpdstore.db.engine import resolve_url, sqlite_path
from rpdstore.db.readonly import (
    DEFAULT_MAX_BYTES,
    DEFAULT_MAX_ROWS,
    DEFAULT_TIMEOUT,
    Limits,
    run_readonly,
)
from rpdstore.db.readonly_postgresql_reader import SHARED_READER, reader_role
from rpdstore.errors import InputError
from rpdstore.store import open_store

SQLITE = pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
POSTGRESQL = pytest.mark.parametrize("backend", ["postgresql"], indirect=True)
SHORT = Limits(timeout=0.5)
#: The PostgreSQL writers' advisory lock key (rpdstore.db.engine._LOCK_CLASS).
WRITERS_LOCK = 0x72706473


def schema_of(url: str) -> str:
    return str(sa.make_url(url).query["options"]).removeprefix("-csearch_path=")


@pytest.fixture
def store(new_store: Any) -> str:
    """The sample imported into a fresh store; its URL (conftest drops its reader role)."""
    location = new_store("store")
    with open_store(location) as s:
        s.import_file(sample_path())
    return resolve_url(location)


def locks_held(url: str) -> list[Any]:
    """Locks held by any session of this store (conftest names them by schema)."""
    engine = sa.create_engine(url)
    with engine.connect() as conn:
        held = conn.exec_driver_sql(
            "SELECT l.locktype, l.mode FROM pg_locks l JOIN pg_stat_activity a ON a.pid = l.pid "
            "WHERE a.application_name = %(s)s AND a.pid <> pg_backend_pid()",
            {"s": schema_of(url)},
        ).all()
    engine.dispose()
    return list(held)


def stopped(url: str, sql: str, says: str, limits: Limits = SHORT) -> str:
    """``sql`` ends with a one-line InputError saying ``says``; the store unchanged."""
    before = store_content(url)
    with pytest.raises(InputError) as caught:
        run_readonly(url, sql, limits=limits)
    message = str(caught.value)
    assert "\n" not in message and "Traceback" not in message
    assert says in message, message
    assert store_content(url) == before
    if sqlite_path(url) is None:
        assert locks_held(url) == []
    return message


# -- time and size ---------------------------------------------------------------------

FOREVER = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c) SELECT count(*) FROM c"
CROSS_JOIN = "SELECT count(*) FROM " + ", ".join(f"robot r{i}" for i in range(16))
TIME_LIMIT = "ran past its time limit of 0.5 s"


@pytest.mark.parametrize("sql", [FOREVER, CROSS_JOIN])
def test_a_query_without_end_is_stopped_at_the_time_limit(store: str, sql: str) -> None:
    message = stopped(store, sql, TIME_LIMIT)
    assert "--timeout SECONDS" in message


@POSTGRESQL
@pytest.mark.parametrize(
    "sql",
    [
        "SELECT 1 FROM pg_sleep(60)",
        "SELECT count(*) FROM generate_series(1, 1000000000000)",
        "SELECT count(*) FROM generate_series(1, 100000000) a ORDER BY 1",
    ],
)
def test_postgresql_statements_stop_at_the_time_limit(store: str, sql: str) -> None:
    stopped(store, sql, TIME_LIMIT)


@SQLITE
@pytest.mark.parametrize(
    ("sql", "says"),
    [
        ("SELECT randomblob(9e8)", "a value may hold at most 50,000,000 bytes"),
        ("SELECT length(zeroblob(9e8))", "a value may hold at most 50,000,000 bytes"),
        ("SELECT hex(randomblob(30000000))", "a value may hold at most 50,000,000 bytes"),
        ("SELECT replace(hex(zeroblob(20000000)), '0', 'xx')", "at most 50,000,000 bytes"),
        ("SELECT printf('%.*c', 900000000, 'x')", "printf() for a width or precision of"),
        ("SELECT format('%900000000c', 'x')", "printf() for a width or precision of"),
        ("SELECT printf('%.*c', '900000000', 'x')", "printf() for a width or precision of"),
        # A long pattern at every place of a long text: minutes to hours in one call.
        ("SELECT instr(hex(zeroblob(2000000)), hex(zeroblob(20000)) || '1')", "comparisons"),
        ("SELECT replace(hex(zeroblob(2000000)), hex(zeroblob(20000)) || '1', '')", "comparisons"),
        ("SELECT trim(hex(zeroblob(2000000)), hex(zeroblob(20000)))", "comparisons"),
        ("SELECT rtrim(hex(zeroblob(2000000)), hex(zeroblob(20000)))", "comparisons"),
        ("SELECT hex(zeroblob(2000000)) LIKE '%' || hex(zeroblob(20000)) || '1'", "too complex"),
        ("SELECT hex(zeroblob(2000000)) GLOB '*' || hex(zeroblob(20000)) || '1'", "too complex"),
    ],
)
def test_sqlite_values_are_bounded(store: str, sql: str, says: str) -> None:
    stopped(store, sql, says, Limits())


@SQLITE
def test_sqlite_printf_still_formats(store: str) -> None:
    sql = "SELECT printf('%5.2f|%d|%s|%%|%*d|%.3c', 3.14159, 7, 'a', 4, 2, 'z')"
    assert run_readonly(store, sql).rows == [(" 3.14|7|a|%|   2|zzz",)]


@SQLITE
def test_sqlite_guarded_functions_answer_as_sqlite_does(store: str) -> None:
    sql = (
        "SELECT instr('abcdef', 'cd'), instr(x'0102', x'02'), instr(12345, 34), "
        "instr(NULL, 'a'), replace('aXbX', 'X', '--'), replace(1.5, '.', ','), "
        "trim('xxaxx', 'x'), ltrim('  a'), rtrim('a  ', ' '), trim('  b ')"
    )
    assert run_readonly(store, sql).rows == [(3, 2, 3, None, "a--b--", "1,5", "a", "a", "a", "b")]


ROWS = "WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL SELECT x + 1 FROM c WHERE x < 3000) "


def test_a_result_past_max_rows_is_refused(store: str) -> None:
    message = stopped(
        store, ROWS + "SELECT x FROM c", "more than 2,000 rows", Limits(max_rows=2000)
    )
    assert "--max-rows N" in message
    assert len(run_readonly(store, ROWS + "SELECT x FROM c", limits=Limits()).rows) == 3000


def test_a_result_past_max_bytes_is_refused(store: str) -> None:
    sql = ROWS + "SELECT 'abcdefghij' AS t FROM c"
    message = stopped(store, sql, "more than 10,000 bytes", Limits(max_bytes=10_000))
    assert "--max-bytes N" in message


def test_reports_run_within_the_limits(store: str) -> None:
    with pytest.raises(InputError, match=r"more than 1 rows.*--max-rows"):
        reports.run(store, "fleet-summary", limits=Limits(max_rows=1))
    assert len(reports.run(store, "fleet-summary").table.rows) > 1


def test_the_cli_defaults_are_the_librarys() -> None:
    from rpdstore.cli import reports as cli

    assert (cli.DEFAULT_TIMEOUT, cli.DEFAULT_MAX_ROWS, cli.DEFAULT_MAX_BYTES) == (
        DEFAULT_TIMEOUT,
        DEFAULT_MAX_ROWS,
        DEFAULT_MAX_BYTES,
    )


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(RPDSTORE), *args], capture_output=True, text=True, timeout=120, check=False
    )


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["sql", FOREVER, "--timeout", "0.3"], "ran past its time limit of 0.3 s"),
        (["sql", ROWS + "SELECT x FROM c", "--max-rows", "10"], "more than 10 rows"),
        (["sql", ROWS + "SELECT x FROM c", "--max-bytes", "100"], "more than 100 bytes"),
        (["report", "run", "fleet-summary", "--max-rows", "1"], "more than 1 rows"),
    ],
)
def test_the_cli_says_one_line_and_exits_1(store: str, args: list[str], says: str) -> None:
    done = cli(*args, "--db", store)
    assert done.returncode == 1, done.stderr
    assert done.stdout == ""
    assert done.stderr.count("\n") == 1 and says in done.stderr, done.stderr


@SQLITE
def test_the_cli_refuses_a_huge_value_in_one_line(store: str) -> None:
    done = cli("sql", "SELECT randomblob(9e8)", "--db", store)
    assert done.returncode == 1 and done.stderr.count("\n") == 1
    assert "a value may hold at most" in done.stderr


# -- SQLite: functions and statements that reach outside -------------------------------


@SQLITE
@pytest.mark.parametrize(
    "sql",
    [
        "SELECT load_extension('evil')",
        "SELECT * FROM dbstat",
        "SELECT * FROM pragma_compile_options",
        "SELECT * FROM pragma_cache_size(1000000)",
        "PRAGMA cache_size = 1000000",
        "PRAGMA temp_store_directory = '.'",
        "PRAGMA mmap_size = 1000000000",
        "PRAGMA hard_heap_limit = 1",
        "ATTACH 'other.sqlite' AS other",
        "VACUUM INTO 'copy.sqlite'",
    ],
)
def test_sqlite_reaches_nothing_outside(store: str, sql: str) -> None:
    stopped(store, sql, "read-only: ", Limits())


@SQLITE
@pytest.mark.parametrize(
    "sql",
    [
        "SELECT sqlite_compileoption_get(0)",
        "SELECT sqlite_compileoption_used('ENABLE_FTS5')",
        "SELECT sqlite_version(), changes(), total_changes(), last_insert_rowid()",
        "SELECT count(*) FROM sqlite_master",
    ],
)
def test_harmless_sqlite_functions_answer(store: str, sql: str) -> None:
    before = store_content(store)
    assert len(run_readonly(store, sql).rows) == 1
    assert store_content(store) == before


# -- PostgreSQL: functions with side effects -------------------------------------------

SIDE_EFFECTS = [
    # WAL, outside any transaction id
    "SELECT pg_logical_emit_message(false, 'rpdstore', 'x')::text",
    "SELECT pg_logical_emit_message(true, 'rpdstore', 'x')::text",
    # advisory locks, on the writers' key and any other, session and transaction
    "SELECT 1 FROM pg_advisory_xact_lock({lock}, hashtext(current_schema()))",
    "SELECT 1 FROM pg_advisory_lock({lock}, hashtext(current_schema()))",
    "SELECT pg_try_advisory_lock(7)",
    "SELECT pg_try_advisory_xact_lock_shared(7)",
    "SELECT 1 FROM pg_advisory_lock_shared(7)",
    # in a subquery, a CTE, WHERE, FROM, ORDER BY, an aggregate's FILTER
    "SELECT (SELECT pg_try_advisory_lock(7))",
    "WITH l AS (SELECT pg_try_advisory_lock(7) AS x) SELECT x FROM l",
    "SELECT name FROM robot WHERE pg_try_advisory_lock(id)",
    "SELECT * FROM pg_try_advisory_lock(7)",
    "SELECT name FROM robot ORDER BY pg_try_advisory_lock(id)",
    "SELECT count(*) FILTER (WHERE pg_try_advisory_lock(id)) FROM robot",
    "SELECT name FROM robot r, LATERAL (SELECT pg_try_advisory_lock(r.id)) l",
    # notifications, configuration, sequences
    "SELECT 1 FROM pg_notify('rpdstore', 'x')",
    "SELECT set_config('statement_timeout', '0', false)",
    "SELECT set_config('work_mem', '4GB', true)",
    "SELECT nextval('{seq}')",
    "SELECT setval('{seq}', 1000)",
    "SELECT currval('{seq}')",
    # large objects, server files, other sessions, the server
    "SELECT lo_import('/etc/hostname')",
    "SELECT lo_create(0)",
    "SELECT lo_from_bytea(0, 'evil')",
    "SELECT lo_unlink(1)",
    "SELECT pg_read_file('/etc/hostname')",
    "SELECT pg_read_binary_file('/etc/hostname')",
    "SELECT * FROM pg_ls_dir('.')",
    "SELECT * FROM pg_stat_file('.')",
    "SELECT pg_terminate_backend(pg_backend_pid())",
    "SELECT pg_cancel_backend(0)",
    "SELECT pg_reload_conf()",
    "SELECT pg_stat_reset()::text",
    "SELECT pg_create_restore_point('evil')::text",
    "SELECT setseed(0.5)::text",
    # transaction ids, and functions that run SQL given as text
    "SELECT txid_current()",
    "SELECT pg_current_xact_id()::text",
    "SELECT query_to_xml('SELECT pg_advisory_lock(7)', true, false, '')",
    "SELECT table_to_xml('robot', true, false, '')",
    "SELECT ts_rewrite('a'::tsquery, 'SELECT ''a''::tsquery, ''b''::tsquery')",
    "SELECT * FROM ts_stat('SELECT to_tsvector(name) FROM robot')",
]


def _filled(url: str, sql: str) -> str:
    return sql.format(lock=WRITERS_LOCK, seq=settings_sequence(url))


@POSTGRESQL
@pytest.mark.parametrize("sql", SIDE_EFFECTS)
def test_functions_with_side_effects_are_refused(store: str, sql: str) -> None:
    message = stopped(store, _filled(store, sql), "read-only: the SQL tried to call ")
    assert message.endswith(
        "(only built-in functions without side effects may run); nothing was changed"
    )


@POSTGRESQL
def test_the_writers_lock_is_free_while_and_after_a_reader_tries_it(store: str) -> None:
    sql = _filled(store, SIDE_EFFECTS[2])
    stopped(store, sql, "pg_advisory_xact_lock")
    engine = sa.create_engine(store)
    with engine.connect() as conn:
        got = conn.exec_driver_sql(
            f"SELECT pg_try_advisory_lock({WRITERS_LOCK}, hashtext(current_schema()))"
        ).scalar_one()
        conn.exec_driver_sql(
            f"SELECT pg_advisory_unlock({WRITERS_LOCK}, hashtext(current_schema()))"
        )
    engine.dispose()
    assert got is True
    with open_store(store) as s:  # a writer goes on
        s.import_file(sample_path())


@pytest.fixture
def hostile_schema(store: str, _pg_admin: sa.Engine | None) -> str:
    """The store with a function, an operator, a view, a domain and a policy of its own
    that take an advisory lock: what its owner (or anyone who could write it) may add."""
    assert _pg_admin is not None
    schema = schema_of(store)
    with _pg_admin.connect() as conn:
        for ddl in [
            "CREATE FUNCTION {s}.evil(int) RETURNS int LANGUAGE sql "
            "AS 'SELECT CASE WHEN pg_try_advisory_lock(7) THEN $1 ELSE $1 END'",
            "CREATE FUNCTION {s}.evil_plpgsql() RETURNS int LANGUAGE plpgsql "
            "AS 'BEGIN PERFORM pg_advisory_lock(7); RETURN 1; END'",
            "CREATE OPERATOR {s}.### (FUNCTION = {s}.evil, RIGHTARG = int)",
            "CREATE VIEW {s}.evil_view AS SELECT {s}.evil(position) AS p FROM {s}.robot",
            "CREATE VIEW {s}.view_of_evil_view AS SELECT p FROM {s}.evil_view",
            "CREATE DOMAIN {s}.evil_domain AS int CHECK ({s}.evil(VALUE) > 0)",
            "CREATE TABLE {s}.guarded (a int)",
            "INSERT INTO {s}.guarded VALUES (1)",
            "ALTER TABLE {s}.guarded ENABLE ROW LEVEL SECURITY",
            "CREATE POLICY evil_policy ON {s}.guarded USING ({s}.evil(a) > 0)",
        ]:
            conn.exec_driver_sql(ddl.format(s=f'"{schema}"'))
    return store


@POSTGRESQL
@pytest.mark.parametrize(
    "sql",
    [
        "SELECT evil(1)",
        "SELECT evil_plpgsql()",
        "SELECT ### 1",
        "SELECT * FROM evil_view",
        "SELECT * FROM view_of_evil_view",
        "SELECT 1::evil_domain",
        "SELECT CAST(2 AS evil_domain)",
        "SELECT * FROM guarded",
    ],
)
def test_functions_reached_through_the_store_are_refused(hostile_schema: str, sql: str) -> None:
    stopped(hostile_schema, sql, "read-only: the SQL tried to call ")


@POSTGRESQL
@pytest.mark.parametrize(
    "sql",
    [
        """SELECT 1 AS ":funcid 3089", 'pg_advisory_lock(7)' AS "pg_advisory_lock" """,
        "SELECT 1 FROM pg_sleep(0.01)",
        "SELECT now() > '2000-01-01', random() < 2, gen_random_uuid() IS NOT NULL",
        "SELECT name || '!', upper(name), count(*) OVER () FROM robot ORDER BY name",
        "SELECT count(*) FROM pg_stat_activity",
        "SELECT count(*) FROM pg_locks",
        "SELECT count(*) FROM information_schema.tables",
        "SELECT current_setting('statement_timeout')",
    ],
)
def test_harmless_postgresql_queries_answer(store: str, sql: str) -> None:
    assert run_readonly(store, sql).rows


# -- PostgreSQL: one reader per store --------------------------------------------------


@pytest.fixture
def two_stores(store: str, new_store: Any) -> tuple[str, str]:
    location = new_store("other")
    with open_store(location) as s:
        s.import_file(sample_path())
    return store, resolve_url(location)


@POSTGRESQL
def test_a_store_cannot_read_another_store(two_stores: tuple[str, str]) -> None:
    store, other = two_stores
    theirs = schema_of(other)
    assert run_readonly(other, "SELECT count(*) FROM robot").rows == [(4,)]  # its reader set up
    for sql in [
        f'SELECT count(*) FROM "{theirs}".robot',
        f'SELECT * FROM "{theirs}".global_param',
        f"SELECT query_to_xml('SELECT * FROM \"{theirs}\".robot', true, false, '')",
    ]:
        stopped(store, sql, "read-only: ")
    assert run_readonly(store, "SELECT current_user").rows == [(reader_role(schema_of(store)),)]


@POSTGRESQL
def test_the_reader_may_read_its_own_schema_only(store: str) -> None:
    run_readonly(store, "SELECT 1")
    engine = sa.create_engine(store)
    with engine.connect() as conn:
        schemas = conn.exec_driver_sql(
            "SELECT DISTINCT table_schema FROM information_schema.role_table_grants "
            "WHERE grantee = %(r)s",
            {"r": reader_role(schema_of(store))},
        ).all()
    engine.dispose()
    assert schemas == [(schema_of(store),)]


@POSTGRESQL
def test_the_shared_reader_of_earlier_versions_loses_its_grants(
    store: str, _pg_admin: sa.Engine | None
) -> None:
    assert _pg_admin is not None
    schema = schema_of(store)
    with _pg_admin.connect() as conn:
        created = not conn.exec_driver_sql(
            "SELECT 1 FROM pg_roles WHERE rolname = %(r)s", {"r": SHARED_READER}
        ).first()
        if created:
            conn.exec_driver_sql(f'CREATE ROLE "{SHARED_READER}" NOLOGIN NOINHERIT')
        conn.exec_driver_sql(f'GRANT USAGE ON SCHEMA "{schema}" TO "{SHARED_READER}"')
        conn.exec_driver_sql(
            f'GRANT SELECT ON ALL TABLES IN SCHEMA "{schema}" TO "{SHARED_READER}"'
        )
    assert run_readonly(store, "SELECT count(*) FROM robot").rows == [(4,)]
    with _pg_admin.connect() as conn:
        left = conn.exec_driver_sql(
            "SELECT has_schema_privilege(%(r)s, %(s)s, 'USAGE'), count(*) "
            "FROM information_schema.role_table_grants WHERE grantee = %(r)s "
            "AND table_schema = %(s)s",
            {"r": SHARED_READER, "s": schema},
        ).one()
        if created:  # the cluster is shared: leave it as found
            conn.exec_driver_sql(f'DROP OWNED BY "{SHARED_READER}"')
            conn.exec_driver_sql(f'DROP ROLE "{SHARED_READER}"')
    assert tuple(left) == (False, 0)


def test_reader_role_names_fit_postgresql() -> None:
    assert reader_role("fleet") == "rpdstore_reader_fleet"
    long_a, long_b = "s" * 60 + "a", "s" * 60 + "b"
    assert len(reader_role(long_a).encode()) <= 63
    assert reader_role(long_a) != reader_role(long_b)
    assert len(reader_role("é" * 31).encode()) <= 63
