"""Engines and transactions: the one place that knows SQLite from PostgreSQL.

Python 3.11's ``sqlite3`` autocommits DDL and only BEGINs before DML, so through
plain SQLAlchemy a failing migration leaves half a schema behind and two
processes doing read-modify-write lose updates (DESIGN.md §6).  We take over
BEGIN ourselves, SQLAlchemy's documented recipe for Pythons without
``sqlite3.Connection.autocommit`` ("Using SQLAlchemy to emit BEGIN in lieu of
SQLite's transaction control").
"""

from __future__ import annotations

import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

from sqlalchemy import Connection, Engine, create_engine, event, make_url
from sqlalchemy.engine import URL, ExceptionContext
from sqlalchemy.pool import ConnectionPoolEntry

from rpdstore.errors import StoreError

#: Used when neither a path/URL nor ``$RPDSTORE_DB`` is given.
DEFAULT_STORE = "rpdstore.sqlite"
ENV_VAR = "RPDSTORE_DB"
#: Seconds a writer waits for another process's write lock before giving up.
DEFAULT_WAIT = 5.0

#: Execution option telling our SQLite "begin" hook to take the write lock up front.
_WRITE = "rpdstore_write"


def resolve_url(path_or_url: str | os.PathLike[str] | None) -> str:
    """A SQLAlchemy URL: a value with ``://`` is one already, anything else is a file path.

    ``None`` means ``$RPDSTORE_DB`` if set, else ``./rpdstore.sqlite``.
    """
    if path_or_url is None:
        path_or_url = os.environ.get(ENV_VAR) or DEFAULT_STORE
    value = os.fspath(path_or_url)
    if "://" in value:
        return value
    path = os.path.abspath(os.path.expanduser(value))
    # Rendered by SQLAlchemy so that ?, # and % in a file name are escaped, not
    # read back as the start of a query string.
    return URL.create("sqlite", database=path).render_as_string(hide_password=False)


def _is_sqlite(url: URL) -> bool:
    return url.get_backend_name() == "sqlite"


def _uri_mode(url: URL) -> bool:
    """Whether pysqlite reads the database as a SQLite URI filename (``?uri=true``)."""
    return str(url.query.get("uri", "")).lower() in ("1", "true", "yes", "on")


def sqlite_path(url: str) -> Path | None:
    """The file behind a SQLite URL; ``None`` for in-memory SQLite and other databases."""
    sa_url = make_url(url)
    if not _is_sqlite(sa_url):
        return None
    database = sa_url.database or ""
    if _uri_mode(sa_url) and database.startswith("file:"):
        if sa_url.query.get("mode") == "memory":
            return None
        database = unquote(urlsplit(database).path)
    if database in ("", ":memory:"):
        return None
    return Path(os.path.abspath(database))


def store_exists(url: str) -> bool:
    """Whether the store is there to open: a SQLite file must exist; anything else is assumed."""
    path = sqlite_path(url)
    return path is None or path.is_file()


def display_name(url: str) -> str:
    """How messages name a store: the file for SQLite, else the URL without its password."""
    path = sqlite_path(url)
    if path is not None:
        return str(path)
    return make_url(url).render_as_string(hide_password=True)


def make_engine(url: str, *, wait: float = DEFAULT_WAIT, create: bool = False) -> Engine:
    """An engine for ``url`` with real transactions.

    ``wait`` is how long (seconds) a writer waits for another writer before the
    store counts as busy.  With ``create=False`` a missing SQLite file is an
    error instead of being created by the first connection.
    """
    sa_url = make_url(url)
    if not _is_sqlite(sa_url):
        return create_engine(sa_url)
    # pysqlite's ``timeout`` is SQLite's busy timeout: how long to retry a lock.
    engine = create_engine(sa_url, connect_args={"timeout": wait})
    _install_sqlite_hooks(engine, sqlite_path(url), create=create)
    return engine


def _install_sqlite_hooks(engine: Engine, path: Path | None, *, create: bool) -> None:
    if path is not None and not create and not _uri_mode(engine.url):
        # Open the file read-write but never create it: a URI filename with
        # mode=rw, so merely connecting to a missing store leaves no file behind.
        @event.listens_for(engine, "do_connect")
        def _no_create(
            dialect: Any, record: ConnectionPoolEntry, cargs: list[Any], cparams: dict[str, Any]
        ) -> None:
            cargs[:] = [f"{path.as_uri()}?mode=rw"]
            cparams["uri"] = True

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: sqlite3.Connection, record: ConnectionPoolEntry) -> None:
        # Stop pysqlite from emitting BEGIN (it skips DDL and SELECT); the
        # "begin" hook below emits it for every transaction instead.
        dbapi_connection.isolation_level = None
        # SQLite ships with foreign keys off, per connection.
        dbapi_connection.execute("PRAGMA foreign_keys = ON")
        # Bulk-import speed comes from one transaction per import, not from
        # these pragmas: 300k rows in one transaction took 0.35 s in every
        # journal/synchronous combination measured here.  They decide the rest:
        # WAL lets readers run while an import writes, makes each commit cheaper
        # (0.16 ms against 0.9 ms with a rollback journal) and is crash-safe
        # (an interrupted transaction is simply not in the log).
        # synchronous=FULL fsyncs the log at each commit, so a committed import
        # also survives power loss; NORMAL would save that one fsync per
        # transaction but could silently lose the last imports on power loss.
        dbapi_connection.execute("PRAGMA journal_mode = WAL").fetchall()
        dbapi_connection.execute("PRAGMA synchronous = FULL")

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        # A writer takes the write lock at BEGIN (waiting up to the busy
        # timeout): a deferred transaction that reads and then writes cannot
        # wait for the lock once another writer committed, and fails instead.
        if conn.get_execution_options().get(_WRITE):
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        else:
            conn.exec_driver_sql("BEGIN")

    shown = str(path) if path is not None else display_name(engine.url.render_as_string())

    @event.listens_for(engine, "handle_error")
    def _translate(context: ExceptionContext) -> None:
        error = context.original_exception
        if not isinstance(error, sqlite3.OperationalError):
            return
        code = getattr(error, "sqlite_errorcode", 0)
        primary = code & 0xFF  # strip the extended part
        # BUSY_SNAPSHOT is not contention a wait would cure: a read transaction
        # tried to write after another process committed (use write_transaction).
        if primary == sqlite3.SQLITE_BUSY and code != sqlite3.SQLITE_BUSY_SNAPSHOT:
            raise StoreError(
                f"store {shown} is busy: another process is writing it; "
                "retry or pass --wait SECONDS"
            ) from error
        if primary == sqlite3.SQLITE_CANTOPEN and path is not None and not path.exists():
            raise StoreError(
                f"no store at {shown}: import a file first or run 'rpdstore db upgrade'"
            ) from error


@contextmanager
def write_transaction(engine: Engine) -> Iterator[Connection]:
    """A connection in a transaction that commits on success and rolls back on error.

    On SQLite it starts with ``BEGIN IMMEDIATE``, so concurrent read-modify-write
    transactions serialise instead of losing updates.
    """
    with engine.connect() as conn:
        conn.execution_options(**{_WRITE: True})
        with conn.begin():
            yield conn


@contextmanager
def read_connection(engine: Engine) -> Iterator[Connection]:
    """A connection in one transaction, so every read sees the same snapshot; rolled back after."""
    with engine.connect() as conn:
        transaction = conn.begin()
        try:
            yield conn
        finally:
            if transaction.is_active:  # the caller may have ended it already
                transaction.rollback()


@contextmanager
def migration_transaction(engine: Engine) -> Iterator[Connection]:
    """A write transaction for schema changes.

    Alembic's batch mode rebuilds a SQLite table by copy, drop and rename; with
    foreign keys on, the drop would cascade-delete every child row.  The pragma
    is a no-op inside a transaction, so it is switched off before BEGIN, the
    foreign keys are checked before COMMIT, and it is switched back on before
    the connection returns to the pool.
    """
    if not _is_sqlite(engine.url):
        with write_transaction(engine) as conn:
            yield conn
        return
    with engine.connect() as conn:
        # Straight on the DBAPI connection: through SQLAlchemy the statement
        # would autobegin a transaction first.
        raw = conn.connection.dbapi_connection
        assert raw is not None
        raw.cursor().execute("PRAGMA foreign_keys = OFF")
        try:
            conn.execution_options(**{_WRITE: True})
            with conn.begin():
                yield conn
                broken = conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                if broken:
                    raise StoreError(
                        f"migration left {len(broken)} row(s) breaking foreign keys, "
                        f"first in table {broken[0][0]!r}; nothing was changed"
                    )
        finally:
            raw.cursor().execute("PRAGMA foreign_keys = ON")


@contextmanager
def autocommit_dbapi(engine: Engine) -> Iterator[Any]:
    """A raw DBAPI connection where each statement sees the latest committed data.

    The query layer runs SQL compiled once by SQLAlchemy for this dialect
    straight on the driver: Core's per-call overhead (~30 µs) would be six times
    the indexed lookup itself.  pysqlite is already in autocommit mode through
    our connect hook; psycopg needs ``autocommit`` switched on, and off again
    before the connection goes back to the pool.
    """
    proxy = engine.raw_connection()
    driver = proxy.driver_connection
    sqlite = _is_sqlite(engine.url)
    try:
        if not sqlite:
            driver.autocommit = True  # type: ignore[union-attr]
        yield driver
    finally:
        if not sqlite:
            driver.autocommit = False  # type: ignore[union-attr]
        proxy.close()
