"""Stores for the tests: a SQLite file under ``tmp_path``, and PostgreSQL when asked.

A test that takes ``store_url`` (or ``new_store``) runs once per backend:

* ``sqlite``: a store path under ``tmp_path`` (a plain path, which is how users
  name SQLite stores);
* ``postgresql``, when ``$RPDSTORE_TEST_PG_URL`` names a server
  (``postgresql+psycopg://postgres@127.0.0.1:5432/test``): a URL whose
  ``search_path`` is a schema made for this one store and dropped after the
  test, so every store (Alembic's ``alembic_version`` included) is isolated and
  starts empty, at the cost of a CREATE SCHEMA rather than a new database.
  Without the variable these cases are skipped, saying so.

The value a test gets is exactly what rpdstore prints for the store
(``display_name``), so tests can compare messages with it.
"""

from __future__ import annotations

import os
import time
import uuid
from collections.abc import Callable, Iterator
from importlib.resources import files
from pathlib import Path

import pytest
from sqlalchemy import Connection, Engine, create_engine, make_url, text
from sqlalchemy.exc import InternalError

from rpdstore.store import Store, open_store

PG_ENV = "RPDSTORE_TEST_PG_URL"
BACKENDS = ("sqlite", "postgresql")

#: Makes a fresh, empty store location from a short name (unique within a test).
NewStore = Callable[[str], str]


#: Modules whose tests are marked ``slow``: each runs real processes or servers for
#: seconds (the fast inner loop, ``pytest -m "not slow and not pg and not browser"``,
#: skips them; CI runs everything).
SLOW_MODULES = frozenset(
    {
        "test_schemathesis",  # fuzzes every route of the OpenAPI spec
        "test_read_only_access",  # rpdstore as user nobody, a process per command
        "test_interrupts",  # signals to real imports
        "test_serve_cli",  # real servers started and stopped
        "test_limits",  # real servers sent 1 GB bodies
        "test_hostile_sql",  # statements run to their time limits, CLI processes
        "test_reader_limits",  # hostile files read in memory-limited child processes
        "test_faults",  # 120 SIGKILLs of real commands, full disks
        "test_concurrent_writers",  # two writers x 100 edits, CLI processes and a server
    }
)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Marks from where a test runs: ``pg`` (the PostgreSQL case of a store test),
    ``browser`` (tests/test_browser*.py) and ``slow`` (SLOW_MODULES)."""
    for item in items:
        callspec = getattr(item, "callspec", None)
        if callspec is not None and callspec.params.get("backend") == "postgresql":
            item.add_marker(pytest.mark.pg)
        module = item.path.stem
        if module == "test_browser" or module.startswith("test_browser_"):
            item.add_marker(pytest.mark.browser)
        if module in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


def pytest_sessionstart(session: pytest.Session) -> None:
    """With ``$RPDSTORE_TEST_PG_URL`` set, a server that cannot be reached stops the run.

    CI sets it so that both backends always run: an unreachable server must fail
    the run with one clear message, not skip or error test by test.
    """
    url = os.environ.get(PG_ENV)
    if not url:
        return
    engine = create_engine(url, connect_args={"connect_timeout": 5}, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as conn:
            conn.exec_driver_sql("SELECT 1")
    except Exception as e:  # any failure to connect, reported as one line
        engine.dispose()
        first = (str(e).strip().splitlines() or [repr(e)])[0]
        pytest.exit(f"${PG_ENV}={url}: cannot reach the PostgreSQL server: {first}", returncode=1)
    if not hasattr(session.config, "workerinput"):  # once, not in each xdist worker
        with engine.connect() as conn:
            vacuum_catalogs(conn, full=True)  # what earlier runs left behind
    engine.dispose()


#: A worker vacuums the system catalogs after dropping this many schemas (see below).
VACUUM_EVERY = 40
_dropped = 0


def vacuum_catalogs(conn: Connection, *, full: bool = False) -> None:
    """Vacuum the system catalogs that hold many dead rows.

    The test server may run with autovacuum off (this workplace's does): each store
    made and dropped leaves ~1,000 dead rows in ``pg_attribute``, ``pg_depend``,
    ``pg_class``…, and one run of the suite left 500 MB of catalogs behind, which
    every catalog query (a migration, an inspector, DROP SCHEMA) then scans: the
    PostgreSQL half of the suite ran twice as slowly on a server that had run it
    before.  ``full`` gives the space back (it locks the catalogs: the session's
    start only); a plain VACUUM lets it be reused.  Skipped where it is locked; a
    role that may not vacuum a catalog gets a warning from the server, not an error.
    """
    found = conn.execute(
        text(
            "SELECT relname FROM pg_stat_sys_tables"
            " WHERE schemaname = 'pg_catalog' AND n_dead_tup > 1000"
        )
    )
    names = [f"pg_catalog.{name}" for (name,) in found]
    if names:
        how = "FULL, SKIP_LOCKED" if full else "SKIP_LOCKED"
        conn.exec_driver_sql(f"VACUUM ({how}) {', '.join(names)}")


@pytest.fixture(scope="session")
def _pg_admin() -> Iterator[Engine | None]:
    """An autocommit engine on the test server, or None when none is configured."""
    url = os.environ.get(PG_ENV)
    if not url:
        yield None
        return
    engine = create_engine(url, isolation_level="AUTOCOMMIT", pool_size=1)
    yield engine
    engine.dispose()


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest, _pg_admin: Engine | None) -> str:
    """The backend a store test runs on ("sqlite" or "postgresql")."""
    name: str = request.param
    if name == "postgresql" and _pg_admin is None:
        pytest.skip(f"PostgreSQL tests need ${PG_ENV} (e.g. postgresql+psycopg://…/test)")
    return name


@pytest.fixture
def new_store(backend: str, tmp_path: Path, _pg_admin: Engine | None) -> Iterator[NewStore]:
    """A factory of fresh stores on ``backend``; PostgreSQL schemas are dropped afterwards."""
    schemas: list[str] = []

    def make(name: str) -> str:
        if backend == "sqlite":
            return str(tmp_path / f"{name}.sqlite")
        assert _pg_admin is not None
        tag = "".join(c for c in name.lower() if c.isascii() and c.isalnum())[:20]
        schema = f"t_{tag}_{uuid.uuid4().hex[:12]}"
        with _pg_admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
        schemas.append(schema)
        # application_name marks the store's connections, so teardown can end
        # any a failing test left open (they would block DROP SCHEMA).
        url = make_url(_pg_admin.url).update_query_dict(
            {"options": f"-csearch_path={schema}", "application_name": schema}
        )
        return url.render_as_string(hide_password=False)

    yield make
    if _pg_admin is None:
        return
    with _pg_admin.connect() as conn:
        for schema in schemas:
            conn.execute(
                text(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                    "WHERE application_name = :name AND pid <> pg_backend_pid()"
                ),
                {"name": schema},
            )
            conn.exec_driver_sql(f'DROP SCHEMA "{schema}" CASCADE')
            _drop_reader(conn, schema)
        global _dropped
        _dropped += len(schemas)
        if _dropped >= VACUUM_EVERY:
            _dropped = 0
            vacuum_catalogs(conn)


def _drop_reader(conn: Connection, schema: str) -> None:
    """Drop the reader role 'rpdstore sql' made for the store in ``schema``: roles are
    cluster-wide and would outlive the schema."""
    from rpdstore.db.readonly_postgresql_reader import reader_role

    role = reader_role(schema)
    for attempt in range(10):
        try:
            found = conn.execute(text("SELECT 1 FROM pg_roles WHERE rolname = :r"), {"r": role})
            if found.first():
                conn.exec_driver_sql(f'DROP OWNED BY "{role}"')
                conn.exec_driver_sql(f'DROP ROLE "{role}"')
            return
        except InternalError:  # "tuple concurrently updated": another test's GRANT
            time.sleep(0.1 * (attempt + 1))


@pytest.fixture
def store_url(new_store: NewStore) -> str:
    """One fresh, empty store location (no tables yet) on the test's backend."""
    return new_store("store")


@pytest.fixture
def store(store_url: str) -> Iterator[Store]:
    """An open store on the test's backend holding the bundled device sample
    (``rpdstore legacy sample --devices``: Guide, Porter, Scout, Scout2).

    Modules whose tests want another starting point define their own ``store``.
    """
    with open_store(store_url) as s:
        s.import_file(Path(str(files("rpdstore.data").joinpath("devices.db"))))
        yield s
