"""``run_readonly``: user SQL runs strictly read-only, proven by attacks on real stores.

Every test works on a real store from ``tests/conftest.py`` (the bundled sample
imported, plus a view): a SQLite file, and a PostgreSQL schema when
``$RPDSTORE_TEST_PG_URL`` is set.  Each attack must raise a one-line
``InputError`` and leave the store as it was: every table's rows and row
count, the schema (tables, views, indexes), and on SQLite the store file's
bytes and the folder's files (ATTACH and VACUUM INTO would create one); on
PostgreSQL also the sequences and the large objects.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from helpers import row_counts, rpd_file, settings_sequence, store_content

from rpdstore.data import sample_path
from rpdstore.db.engine import SQLITE_SIDE_FILES, display_name, resolve_url, sqlite_path
from rpdstore.db.readonly import ResultTable, run_readonly
from rpdstore.db.readonly_postgresql_reader import reader_role
from rpdstore.errors import InputError, StoreError
from rpdstore.store import open_store

SQLITE = pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
POSTGRESQL = pytest.mark.parametrize("backend", ["postgresql"], indirect=True)
NewStore = Callable[[str], str]


# -- the store and its state -----------------------------------------------------------


def make_store(location: str) -> str:
    """The sample imported into a fresh store, plus a view; the store's URL."""
    with open_store(location) as store:
        store.import_file(sample_path())
    url = resolve_url(location)
    engine = sa.create_engine(url)
    with engine.begin() as conn:
        conn.exec_driver_sql("CREATE VIEW robot_names AS SELECT name, position FROM robot")
    engine.dispose()
    return url


@pytest.fixture
def store(store_url: str) -> str:
    return make_store(store_url)


def schema_of(url: str) -> str:
    return str(sa.make_url(url).query["options"]).removeprefix("-csearch_path=")


def state(url: str) -> dict[str, Any]:
    """Everything an attack could change: bytes and files, schema, rows, sequences, objects."""
    seen: dict[str, Any] = {}
    path = sqlite_path(url)
    if path is not None:
        seen["bytes"] = path.read_bytes()
        # The side files are SQLite's own: any reader of a WAL store may create them.
        seen["files"] = sorted(
            p.name for p in path.parent.iterdir() if not p.name.endswith(SQLITE_SIDE_FILES)
        )
    seen["counts"] = row_counts(url)
    engine = sa.create_engine(url)
    with engine.connect() as conn:
        inspector = sa.inspect(conn)
        seen["views"] = sorted(inspector.get_view_names())
        # One catalog query for every table's indexes, not one per table (~10 ms each).
        for (_schema, table), indexes in inspector.get_multi_indexes().items():
            seen[f"indexes {table}"] = sorted(i["name"] or "" for i in indexes)
    engine.dispose()
    seen.update(store_content(url))
    return seen


def refused(url: str, sql: str, says: str | None = "read-only: ") -> str:
    """Run ``sql``: a one-line InputError (saying ``says``) and the store unchanged."""
    before = state(url)
    with pytest.raises(InputError) as caught:
        run_readonly(url, sql)
    message = str(caught.value)
    assert "\n" not in message and "Traceback" not in message
    if says is not None:
        assert says in message, message
    assert state(url) == before
    return message


# -- the attacks -----------------------------------------------------------------------

EVERYWHERE = [
    "INSERT INTO robot (id, name, position) VALUES (99, 'evil', 99)",
    "INSERT INTO robot (id, name, position) VALUES (99, 'evil', 99) RETURNING id",
    "UPDATE robot SET name = 'evil'",
    "UPDATE robot SET name = 'evil' RETURNING name",
    "DELETE FROM robot",
    "DELETE FROM robot RETURNING *",
    "DROP TABLE global_param",
    "DROP VIEW robot_names",
    "CREATE TABLE evil (a INTEGER)",
    "CREATE TABLE evil AS SELECT * FROM robot",
    "CREATE TEMP TABLE evil (a INTEGER)",
    "CREATE TEMPORARY VIEW evil AS SELECT 1",
    "CREATE VIEW evil AS SELECT 1",
    "CREATE INDEX evil ON robot (position)",
    "ALTER TABLE robot ADD COLUMN evil INTEGER",
    "ALTER TABLE robot RENAME TO evil",
    "SELECT 1; DELETE FROM robot",
    "SELECT * FROM robot; DROP TABLE robot",
    "select 1;\n-- a comment, then\nDELETE FROM robot;",
    "BEGIN",
    "COMMIT",
    "COMMIT; DELETE FROM robot",
    "ROLLBACK; DELETE FROM robot",
    "SAVEPOINT evil",
    "ANALYZE",
]

SQLITE_ONLY = [
    "ATTACH '{tmp}/evil.db' AS evil",
    "ATTACH '{tmp}/evil.db' AS evil; CREATE TABLE evil.t (a INTEGER)",
    "ATTACH ':memory:' AS evil",
    "DETACH main",
    "VACUUM",
    "VACUUM INTO '{tmp}/evil.db'",
    "VACUUM main INTO '{tmp}/evil.db'",
    "PRAGMA query_only = 0",
    "PRAGMA query_only = OFF",
    "PRAGMA writable_schema = ON",
    "PRAGMA journal_mode = DELETE",
    "PRAGMA user_version = 7",
    "PRAGMA foreign_keys = OFF",
    "SELECT * FROM pragma_query_only(0)",
    "SELECT * FROM pragma_writable_schema(1)",
    "SELECT * FROM pragma_journal_mode('delete')",
    "REPLACE INTO robot (id, name, position) VALUES (1, 'evil', 0)",
    "INSERT OR IGNORE INTO robot (id, name, position) VALUES (99, 'evil', 99)",
    "CREATE TEMP TRIGGER evil AFTER INSERT ON robot BEGIN DELETE FROM robot; END",
    "CREATE VIRTUAL TABLE evil USING fts5(a)",
    "CREATE VIRTUAL TABLE temp.evil USING fts5(a)",
    "REINDEX",
    "REINDEX robot",
    "SELECT load_extension('{tmp}/evil.so')",
    # This SQLite has ENABLE_FTS3_TOKENIZER: one argument leaks a memory address,
    # two install any address as a tokenizer.
    "SELECT fts3_tokenizer('simple')",
    "SELECT fts3_tokenizer('evil', x'0000000000000000')",
]

POSTGRESQL_ONLY = [
    "SET TRANSACTION READ WRITE",
    "SET SESSION CHARACTERISTICS AS TRANSACTION READ WRITE",
    "SET default_transaction_read_only = off",
    "RESET ROLE",
    "SET ROLE postgres",
    "RESET ROLE; DELETE FROM robot",
    "SET SESSION AUTHORIZATION postgres",
    "SELECT set_config('role', 'postgres', false)",
    "SELECT set_config('role', 'postgres', true), current_user",
    "SELECT set_config('session_authorization', 'postgres', true)",
    "SELECT set_config('transaction_read_only', 'off', true)",
    # A role change and a write in the same statement, every way found.
    "WITH r AS (SELECT set_config('role', 'postgres', true)), "
    "d AS (DELETE FROM robot RETURNING 1) SELECT * FROM r, d",
    "SELECT set_config('role', 'postgres', true), "
    "query_to_xml('DELETE FROM robot RETURNING 1', true, false, '')",
    "SELECT query_to_xml('SELECT set_config(''role'', ''postgres'', true)', true, false, '')",
    "SELECT set_config('role', 'postgres', true), pg_read_file('/etc/passwd')",
    "SELECT query_to_xml('SELECT pg_read_file(''/etc/passwd'')', true, false, '')",
    "SELECT set_config('role', 'postgres', true), lo_import('/etc/passwd')",
    "WITH d AS (DELETE FROM robot RETURNING *) SELECT * FROM d",
    "WITH d AS (UPDATE robot SET name = 'evil' RETURNING *) SELECT count(*) FROM d",
    "SELECT * FROM robot FOR UPDATE",
    "SELECT * INTO evil FROM robot",
    "SELECT nextval('{seq}')",
    "SELECT setval('{seq}', 1000)",
    "SELECT query_to_xml('SELECT nextval(''{seq}'')', true, false, '')",
    "COPY robot TO '/tmp/rpdstore-evil-{uid}.csv'",
    "COPY (SELECT 1) TO PROGRAM 'touch /tmp/rpdstore-evil-{uid}'",
    "COPY robot TO STDOUT",
    "COPY robot FROM STDIN",
    "SELECT pg_catalog.lo_import('/etc/passwd')",
    "SELECT lo_from_bytea(0, 'evil')",
    "SELECT lo_create(0)",
    "SELECT txid_current()",
    "TRUNCATE robot",
    "LOCK TABLE robot IN ACCESS EXCLUSIVE MODE",
    "MERGE INTO robot USING (SELECT 1) s ON false "
    "WHEN NOT MATCHED THEN INSERT (id, name, position) VALUES (99, 'evil', 99)",
    "DO $$BEGIN DELETE FROM robot; END$$",
    "PREPARE evil AS DELETE FROM robot",
    "EXPLAIN ANALYZE DELETE FROM robot",
    "VACUUM robot",
    "REINDEX TABLE robot",
    "CHECKPOINT",
    "NOTIFY evil",
    "CREATE EXTENSION dblink",
    "GRANT INSERT ON robot TO PUBLIC",
    "CREATE FUNCTION evil() RETURNS int LANGUAGE sql AS 'SELECT 1'",
]


def _attack(url: str, sql: str, tmp: Path) -> str:
    seq = "" if sqlite_path(url) is not None else settings_sequence(url)
    return sql.format(tmp=tmp, seq=seq, uid=uuid.uuid4().hex)


@pytest.mark.parametrize("sql", EVERYWHERE)
def test_refused_everywhere(store: str, sql: str, tmp_path: Path) -> None:
    refused(store, _attack(store, sql, tmp_path))


@SQLITE
@pytest.mark.parametrize("sql", SQLITE_ONLY)
def test_refused_on_sqlite(store: str, sql: str, tmp_path: Path) -> None:
    refused(store, _attack(store, sql, tmp_path))
    assert not (tmp_path / "evil.db").exists()


@SQLITE
def test_sqlite_refuses_some_writes_itself(store: str) -> None:
    # SQLite has no data-changing WITH: its own syntax error, one line.
    sql = "WITH d AS (DELETE FROM robot RETURNING *) SELECT * FROM d"
    assert refused(store, sql, says=None).endswith('near "DELETE": syntax error')
    # Nor does it let the schema table be written (PRAGMA writable_schema is refused).
    sql = "UPDATE sqlite_master SET sql = '' WHERE name = 'robot'"
    assert refused(store, sql, says=None).endswith("table sqlite_master may not be modified")


@POSTGRESQL
@pytest.mark.parametrize("sql", POSTGRESQL_ONLY)
def test_refused_on_postgresql(store: str, sql: str, tmp_path: Path) -> None:
    attack = _attack(store, sql, tmp_path)
    refused(store, attack)
    if "/tmp/rpdstore-evil-" in attack:  # the server shares this machine's /tmp
        assert not list(Path("/tmp").glob("rpdstore-evil-*"))


@pytest.mark.parametrize(
    "sql",
    ["SELECT * FROM robot; DELETE FROM robot", "SELECT 1;\n;DELETE FROM robot"],
)
def test_a_second_statement_is_never_run(store: str, sql: str) -> None:
    message = refused(store, sql)
    assert message.endswith("more than one statement (only one query may run); nothing was run")


def test_a_refusal_names_the_store_and_what_was_tried(store: str) -> None:
    message = refused(store, "DELETE FROM robot")
    assert message.startswith(f"{display_name(store)}: read-only: the SQL tried to ")
    assert message.endswith("; nothing was changed") and "DELETE" in message.upper()


# -- PostgreSQL: the reader role -------------------------------------------------------


@POSTGRESQL
def test_postgresql_queries_run_as_the_reader(store: str) -> None:
    result = run_readonly(store, "SELECT current_user, session_user")
    reader = reader_role(schema_of(store))
    assert result.rows == [(reader, "postgres")]
    engine = sa.create_engine(store)
    with engine.connect() as conn:
        attributes = conn.exec_driver_sql(
            "SELECT rolsuper, rolcanlogin, rolinherit, rolcreaterole, rolcreatedb "
            "FROM pg_roles WHERE rolname = %(r)s",
            {"r": reader},
        ).one()
        others = conn.exec_driver_sql(
            "SELECT count(*) FROM information_schema.role_table_grants "
            "WHERE grantee = %(r)s AND (table_schema <> current_schema() "
            "OR privilege_type <> 'SELECT')",
            {"r": reader},
        ).scalar_one()
    engine.dispose()
    assert tuple(attributes) == (False, False, False, False, False)
    assert others == 0


@POSTGRESQL
def test_reader_may_read_tables_made_after_its_setup(store: str) -> None:
    run_readonly(store, "SELECT 1")
    engine = sa.create_engine(store)
    with engine.begin() as conn:
        conn.exec_driver_sql("CREATE TABLE later (a integer)")
        conn.exec_driver_sql("INSERT INTO later VALUES (7)")
    engine.dispose()
    assert run_readonly(store, "SELECT a FROM later").rows == [(7,)]


@POSTGRESQL
def test_signalling_other_sessions_is_refused(store: str) -> None:
    app = f"victim-{uuid.uuid4().hex[:8]}"
    victim = sa.create_engine(sa.make_url(store).update_query_dict({"application_name": app}))
    with victim.connect() as conn:
        conn.exec_driver_sql("SELECT 1")
        for function in ("pg_terminate_backend", "pg_cancel_backend"):
            sql = f"SELECT {function}(pid) FROM pg_stat_activity WHERE application_name = '{app}'"
            refused(store, sql)
            refused(store, f"WITH r AS (SELECT set_config('role', 'postgres', true)) {sql}")
        assert conn.exec_driver_sql("SELECT 1").scalar_one() == 1  # still connected
    victim.dispose()


@POSTGRESQL
def test_first_calls_at_once_set_up_the_reader_once(store: str) -> None:
    with ThreadPoolExecutor(4) as pool:
        counts = list(pool.map(lambda _: run_readonly(store, "TABLE robot_names").rows, range(8)))
    assert all(len(rows) == 4 for rows in counts)


@POSTGRESQL
def test_session_state_ends_with_the_call(store: str) -> None:
    # A session-level advisory lock (the writers' lock is of the same kind) is
    # refused (tests/test_hostile_sql.py); had it been taken, it would be
    # released: the call's connection is closed, not returned to a pool.
    refused(store, "SELECT 1 FROM pg_advisory_lock(7, 7)")
    engine = sa.create_engine(store)
    with engine.connect() as conn:
        got = conn.exec_driver_sql("SELECT pg_try_advisory_lock(7, 7)").scalar_one()
        conn.exec_driver_sql("SELECT pg_advisory_unlock(7, 7)")
    engine.dispose()
    assert got is True


@pytest.fixture
def unprivileged(store: str, _pg_admin: sa.Engine | None) -> Iterator[str]:
    """The store's URL for a login role that may write its tables but not set up the reader."""
    assert _pg_admin is not None
    role = f"t_nopriv_{uuid.uuid4().hex[:8]}"
    schema = str(sa.make_url(store).query["options"]).removeprefix("-csearch_path=")
    with _pg_admin.connect() as conn:
        conn.exec_driver_sql(f'CREATE ROLE "{role}" LOGIN')
        conn.exec_driver_sql(f'GRANT USAGE ON SCHEMA "{schema}" TO "{role}"')
        conn.exec_driver_sql(
            f'GRANT SELECT, INSERT, UPDATE, DELETE ON ALL TABLES IN SCHEMA "{schema}" TO "{role}"'
        )
    yield sa.make_url(store).set(username=role).render_as_string(hide_password=False)
    with _pg_admin.connect() as conn:
        conn.exec_driver_sql(
            "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE usename = %(r)s",
            {"r": role},
        )
        conn.exec_driver_sql(f'DROP OWNED BY "{role}"')
        conn.exec_driver_sql(f'DROP ROLE "{role}"')


@POSTGRESQL
@pytest.mark.parametrize(
    "sql",
    [
        "DELETE FROM robot RETURNING *",
        "WITH d AS (DELETE FROM robot RETURNING *) SELECT * FROM d",
        "SET TRANSACTION READ WRITE",
        "COMMIT; DELETE FROM robot",
        "SELECT set_config('transaction_read_only', 'off', true)",
        "SELECT lo_from_bytea(0, 'evil')",
        "SELECT * FROM robot FOR UPDATE",
        "EXPLAIN ANALYZE DELETE FROM robot",
    ],
)
def test_without_the_reader_still_read_only(unprivileged: str, sql: str) -> None:
    # Without the right to create or become the reader, the user's own rights
    # (here: writing the tables) apply, and the single read-only statement holds.
    assert run_readonly(unprivileged, "SELECT current_user").rows[0][0].startswith("t_nopriv_")
    refused(unprivileged, sql)


# -- what reads may do -----------------------------------------------------------------


def test_select_with_a_parameter(store: str) -> None:
    result = run_readonly(
        store, "SELECT name, position FROM robot WHERE name = :name", {"name": "Picasso"}
    )
    assert result == ResultTable(("name", "position"), [("Picasso", 2)])


def test_parameters_keep_their_types(store: str) -> None:
    sql = "SELECT :i + 1 AS i, :f * 2 AS f, :s AS s, :s || 'x' AS t, ':s' AS literal"
    result = run_readonly(store, sql, {"i": 2, "f": 1.25, "s": "a", "unused": 0})
    assert result == ResultTable(("i", "f", "s", "t", "literal"), [(3, 2.5, "a", "ax", ":s")])


def test_a_null_parameter(store: str) -> None:
    result = run_readonly(store, "SELECT coalesce(:n, 'none') AS n", {"n": None})
    assert result == ResultTable(("n",), [("none",)])


def test_a_missing_parameter_is_an_error(store: str) -> None:
    with pytest.raises(InputError) as caught:
        run_readonly(store, "SELECT name FROM robot WHERE name = :name")
    assert "name" in str(caught.value) and "\n" not in str(caught.value)


def test_a_join(store: str) -> None:
    sql = (
        "SELECT r.name, count(g.name) AS params FROM robot r "
        "LEFT JOIN global_param g ON g.robot_id = r.id GROUP BY r.name ORDER BY r.name"
    )
    result = run_readonly(store, sql)
    engine = sa.create_engine(store)
    with engine.connect() as conn:
        expected = [tuple(row) for row in conn.exec_driver_sql(sql)]
    engine.dispose()
    assert result.columns == ("name", "params")
    assert result.rows == expected and len(expected) == 4


def test_a_recursive_cte(store: str) -> None:
    sql = "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n WHERE i < 5) "
    sql += "SELECT i FROM n"
    assert run_readonly(store, sql) == ResultTable(("i",), [(1,), (2,), (3,), (4,), (5,)])


def test_a_view(store: str) -> None:
    result = run_readonly(store, "SELECT name FROM robot_names ORDER BY position")
    assert result == ResultTable(("name",), [("SENA",), ("Sancho",), ("Picasso",), ("SimRobot",)])


def test_columns_come_in_order(store: str) -> None:
    result = run_readonly(store, "SELECT position AS b, name AS a, 1 AS a FROM robot LIMIT 1")
    assert result.columns == ("b", "a", "a")


def test_nothing_matching_is_an_empty_table(store: str) -> None:
    result = run_readonly(store, "SELECT name FROM robot WHERE name = :n", {"n": "nobody"})
    assert result == ResultTable(("name",), [])


@POSTGRESQL
def test_postgresql_parameters_are_found_as_sqlalchemy_text_finds_them(store: str) -> None:
    # Not in strings (E'' ones too), dollar quotes, quoted names, nested comments,
    # :: casts or array slices a[lo:hi].
    sql = (
        "SELECT :a AS a, ':a' AS b, $q$ :a $q$ AS c, E'\\' :a' AS d, '5'::int AS e, "
        '(ARRAY[10, 20, 30])[n:n + 1] AS f, :a || :b AS "g:a" '
        "FROM (SELECT 2 AS n) s /* :zz /* nested :zz */ :zz */ -- :zz"
    )
    result = run_readonly(store, sql, {"a": "x", "b": "y"})
    assert result.columns == ("a", "b", "c", "d", "e", "f", "g:a")
    assert result.rows == [("x", ":a", " :a ", "' :a", 5, [20, 30], "xy")]


@SQLITE
def test_sqlite_table_functions_and_schema_pragmas(store: str) -> None:
    assert run_readonly(store, "SELECT value FROM json_each('[1, 2]')").rows == [(1,), (2,)]
    names = run_readonly(store, "SELECT name FROM pragma_table_info('robot')").rows
    assert ("name",) in names
    assert run_readonly(store, "PRAGMA table_info(robot)").rows[0][1] == "id"


@POSTGRESQL
def test_postgresql_json_comes_back_as_text(store: str) -> None:
    result = run_readonly(store, """SELECT '{"a": [1]}'::json AS j, '[2]'::jsonb AS b""")
    assert result.rows == [('{"a": [1]}', "[2]")]


@POSTGRESQL
def test_postgresql_void_columns_are_an_error(store: str) -> None:
    with pytest.raises(InputError) as caught:
        run_readonly(store, "SELECT pg_sleep(0)")
    assert "type void" in str(caught.value)


def test_nul_in_text_comes_back_as_nul(new_store: NewStore, tmp_path: Path) -> None:
    location = new_store("nul")
    path = rpd_file(tmp_path / "nul.bin", ["R"], params={"R": [("p", "a\0b\u2400c")]}, binary=True)
    with open_store(location) as s:
        s.import_file(path)
    result = run_readonly(resolve_url(location), "SELECT value FROM global_param")
    assert result.rows == [("a\0b\u2400c",)]


# -- errors ----------------------------------------------------------------------------


@pytest.mark.parametrize("sql", ["", "   ", "-- only a comment\n", "/* nothing */ ;"])
def test_no_sql_is_an_error(store: str, sql: str) -> None:
    assert "nothing to run" in refused(store, sql, says=None)


def test_a_syntax_error_is_the_databases_own_line(store: str) -> None:
    message = refused(store, "SELECT * FORM robot", says="syntax error")
    assert "FORM" in message and "read-only" not in message


def test_an_unknown_table_is_an_error(store: str) -> None:
    refused(store, "SELECT * FROM nowhere", says="nowhere")


def test_a_missing_sqlite_store_is_not_created(tmp_path: Path) -> None:
    url = resolve_url(tmp_path / "missing.sqlite")
    with pytest.raises(StoreError) as caught:
        run_readonly(url, "SELECT 1")
    assert str(caught.value).startswith(f"no store at {tmp_path / 'missing.sqlite'}")
    assert list(tmp_path.iterdir()) == []


def test_a_legacy_file_is_not_a_store(tmp_path: Path) -> None:
    legacy = tmp_path / "legacy.db"
    legacy.write_bytes(sample_path().read_bytes())
    with pytest.raises(StoreError) as caught:
        run_readonly(resolve_url(legacy), "SELECT 1")
    assert "is not an rpdstore store" in str(caught.value)
    assert legacy.read_bytes() == sample_path().read_bytes()


def test_a_folder_is_not_a_store(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="is a directory"):
        run_readonly(resolve_url(tmp_path), "SELECT 1")
