"""Engines and transactions: the one place that knows SQLite from PostgreSQL.

SQLite.  Python 3.11's ``sqlite3`` autocommits DDL and only BEGINs before DML, so through
plain SQLAlchemy a failing migration leaves half a schema behind and two
processes doing read-modify-write lose updates (DESIGN.md §6).  We take over
BEGIN ourselves, SQLAlchemy's documented recipe for Pythons without
``sqlite3.Connection.autocommit`` ("Using SQLAlchemy to emit BEGIN in lieu of
SQLite's transaction control").

PostgreSQL (psycopg 3).  Writers serialise on a per-store advisory lock, the
counterpart of SQLite's ``BEGIN IMMEDIATE``; readers get one snapshot per
transaction (REPEATABLE READ); ``text`` cannot hold NUL, so text columns escape
it (:func:`escape_nul`); ``lower()`` is made ASCII-only like SQLite's
(:class:`ascii_lower`).
"""

from __future__ import annotations

import contextlib
import os
import re
import sqlite3
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

from sqlalchemy import Connection, Dialect, Engine, Table, create_engine, event, make_url
from sqlalchemy.engine import URL, ExceptionContext
from sqlalchemy.exc import ArgumentError, NoSuchModuleError, OperationalError
from sqlalchemy.ext.compiler import compiles
from sqlalchemy.pool import ConnectionPoolEntry, NullPool
from sqlalchemy.sql.compiler import SQLCompiler
from sqlalchemy.sql.functions import GenericFunction
from sqlalchemy.types import Text

from rpdstore.db import direct
from rpdstore.db.direct import DEFAULT_WAIT as DEFAULT_WAIT
from rpdstore.errors import StoreError

#: Execution option telling our SQLite "begin" hook to take the write lock up front.
_WRITE = "rpdstore_write"
#: Execution option: this write need not be on disk at COMMIT (see write_transaction).
_DEFERRED = "rpdstore_deferred_sync"
#: SQLite's default: checkpoint the WAL once it holds this many pages.
WAL_AUTOCHECKPOINT = 1000


def resolve_url(path_or_url: str | os.PathLike[str] | None) -> str:
    """A SQLAlchemy URL: a value with ``://`` is one already, anything else is a file path.

    ``None`` means ``$RPDSTORE_DB`` if set, else ``./rpdstore.sqlite``.
    """
    value = direct.store_value(path_or_url)
    path = direct.plain_path(value)
    if path is None:
        return value
    # Rendered by SQLAlchemy so that ?, # and % in a file name are escaped, not
    # read back as the start of a query string.
    return URL.create("sqlite", database=str(path)).render_as_string(hide_password=False)


def _is_sqlite(url: URL) -> bool:
    return url.get_backend_name() == "sqlite"


def _is_postgresql(url: URL) -> bool:
    return url.get_backend_name() == "postgresql"


def _uri_mode(url: URL) -> bool:
    """Whether pysqlite reads the database as a SQLite URI filename (``?uri=true``)."""
    return str(url.query.get("uri", "")).lower() in ("1", "true", "yes", "on")


def parse_url(url: str) -> URL:
    """``url`` parsed by SQLAlchemy; a malformed one is a one-line :class:`StoreError`."""
    try:
        return make_url(url)
    except (ArgumentError, ValueError) as e:
        if "invalid literal for int()" in str(e):  # SQLAlchemy's int(port)
            e = ValueError("its port is not a number")
        raise unusable_url(url, e) from None


def unusable_url(url: str, problem: Exception) -> StoreError:
    """The one line for a store URL SQLAlchemy cannot parse or has no dialect for."""
    return StoreError(
        f"cannot use store URL {_without_password(url)!r}: {problem}; give a file path "
        "(SQLite) or postgresql+psycopg://USER@HOST:PORT/DATABASE"
    )


def _without_password(url: str) -> str:
    """A URL SQLAlchemy cannot parse, for a message: anything between ':' and '@' hidden."""
    # Up to the last '@' before the query: a password may hold '/' (base64) or '@'.
    head, mark, query = url.partition("?")
    return re.sub(r"(://[^:/@]*:).*@", r"\1***@", head) + mark + query


def sqlite_path(url: str) -> Path | None:
    """The file behind a SQLite URL; ``None`` for in-memory SQLite and other databases."""
    sa_url = parse_url(url)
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
    try:
        path = sqlite_path(url)
        if path is not None:
            return str(path)
        return make_url(url).render_as_string(hide_password=True)
    except StoreError:  # malformed
        return _without_password(url)


def make_engine(
    url: str, *, wait: float = DEFAULT_WAIT, create: bool = False, read_only: bool = False
) -> Engine:
    """An engine for ``url`` with real transactions.

    ``wait`` is how long (seconds) a writer waits for another writer before the
    store counts as busy.  With ``create=False`` a missing SQLite file is an
    error instead of being created by the first connection.  ``read_only``
    (SQLite): connections that cannot write, and need no write access to the
    file or its folder (``rpdstore.db.direct``).
    """
    sa_url = parse_url(url)
    try:
        if _is_postgresql(sa_url):
            engine = create_engine(sa_url)
            _install_postgresql_hooks(engine, wait)
            return engine
        if not _is_sqlite(sa_url):
            return create_engine(sa_url)
    except (ArgumentError, NoSuchModuleError) as e:  # no dialect of that name
        raise unusable_url(url, e) from None
    except ImportError as e:
        # The URL names a driver this installation lacks (psycopg for PostgreSQL).
        raise StoreError(missing_driver(url, e)) from None
    path = sqlite_path(url)
    options: dict[str, Any] = {}
    if read_only and path is not None and direct.immutable(path):
        # An immutable connection never sees the file change: none is kept for
        # the next call (a long-lived server would serve what it read first).
        options["poolclass"] = NullPool
    # pysqlite's ``timeout`` is SQLite's busy timeout: how long to retry a lock.
    engine = create_engine(sa_url, connect_args={"timeout": wait}, **options)
    _install_sqlite_hooks(engine, path, create=create, read_only=read_only)
    return engine


#: The extra that installs each driver a store URL may name.
_EXTRAS = {"psycopg": "postgresql", "psycopg2": "postgresql"}


def missing_driver(url: str, error: ImportError) -> str:
    """The one line for a store URL whose database driver is not installed."""
    module = (error.name or "").split(".")[0] or "its driver"
    extra = _EXTRAS.get(module)
    how = (
        f"pip install 'rpdstore[{extra}]'"
        if extra is not None
        else f"install the Python package {module!r}"
    )
    return f"store {display_name(url)} needs the database driver {module!r}, not installed: {how}"


def _install_sqlite_hooks(
    engine: Engine, path: Path | None, *, create: bool, read_only: bool
) -> None:
    if path is not None and read_only and not _uri_mode(engine.url):
        # mode=ro (and immutable=1 in a folder this user cannot write): see
        # rpdstore.db.direct.  Checked at each connect, not once.
        @event.listens_for(engine, "do_connect")
        def _read_only(
            dialect: Any, record: ConnectionPoolEntry, cargs: list[Any], cparams: dict[str, Any]
        ) -> None:
            cargs[:] = [direct.read_only_uri(path)]
            cparams["uri"] = True

    elif path is not None and not create and not _uri_mode(engine.url):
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
        if read_only:
            direct.prepare_read_only(dbapi_connection)  # query_only, interruptible
            return  # setting the journal mode writes the file; a writer set it
        direct.interruptible(dbapi_connection)
        dbapi_connection.execute("PRAGMA journal_mode = WAL").fetchall()
        dbapi_connection.execute("PRAGMA synchronous = FULL")

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        # A writer takes the write lock at BEGIN (waiting up to the busy
        # timeout): a deferred transaction that reads and then writes cannot
        # wait for the lock once another writer committed, and fails instead.
        options = conn.get_execution_options()
        if options.get(_WRITE):
            # A bulk run defers the per-commit fsync (synchronous=NORMAL keeps
            # every commit atomic, only not yet durable) and makes all of it
            # durable at the end with flush_to_disk().  The pragma cannot change
            # inside a transaction, so it is set here, before BEGIN.
            # Deferred commits also leave the WAL to grow instead of checkpointing
            # every 1000 pages: each checkpoint fsyncs the log and the database,
            # and a run of small commits would pay that every dozen files
            # (measured: the biggest per-file cost of a 500-file import).  The
            # one checkpoint happens when the run's connections close.
            deferred = bool(options.get(_DEFERRED))
            want = "NORMAL" if deferred else "FULL"
            info = conn.connection.info
            if info.get("synchronous") != want:
                conn.exec_driver_sql(f"PRAGMA synchronous = {want}")
                conn.exec_driver_sql(
                    f"PRAGMA wal_autocheckpoint = {0 if deferred else WAL_AUTOCHECKPOINT}"
                )
                info["synchronous"] = want
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        else:
            conn.exec_driver_sql("BEGIN")

    shown = str(path) if path is not None else display_name(engine.url.render_as_string())

    @event.listens_for(engine, "handle_error")
    def _translate(context: ExceptionContext) -> None:
        error = context.original_exception
        if isinstance(error, sqlite3.Error):
            known = direct.error_for(error, path, shown) or _write_failed(error, shown)
            if known is not None:
                raise known from error


def _write_failed(error: sqlite3.Error, shown: str) -> StoreError | None:
    """A full disk (or file-size limit: EFBIG) under SQLite: the transaction rolled back."""
    primary = getattr(error, "sqlite_errorcode", 0) & 0xFF
    if primary not in (sqlite3.SQLITE_FULL, sqlite3.SQLITE_IOERR):
        return None
    why = "the disk is full" if primary == sqlite3.SQLITE_FULL else "disk I/O error"
    return StoreError(
        f"store {shown}: cannot write it: {why} (no space left, or a file-size limit?); "
        "nothing was written"
    )


#: First key of the PostgreSQL writers' advisory lock (any constant: "rpds" in
#: ASCII); the second is the store's schema, so stores in different schemas of
#: one database do not wait for each other.
_LOCK_CLASS = 0x72706473


def postgresql_error(error: BaseException, shown: str) -> StoreError | None:
    """The one-line error for a psycopg error we know (None: not one of those).

    Used by the engine's error hook, and by the COPY path, which runs on the
    driver connection where the hook does not see its errors.
    """
    # psycopg errors carry the SQLSTATE; psycopg itself is not imported
    # here, so SQLite-only installs need not have it.
    state = getattr(error, "sqlstate", None)
    if state == "55P03":  # lock_not_available: lock_timeout expired
        return StoreError(
            f"store {shown} is busy: another process is writing it; retry or pass --wait SECONDS"
        )
    if state in ("40001", "40P01"):  # serialization_failure, deadlock_detected
        return StoreError(
            f"store {shown} was changed by another process during this write; "
            "nothing was written: retry"
        )
    if state == "23505":  # unique_violation
        # Our writers serialise on the advisory lock, so this is a writer
        # that does not take it (an older rpdstore, a hand-made INSERT)
        # racing ours: the transaction rolled back whole.
        constraint = getattr(getattr(error, "diag", None), "constraint_name", None)
        return StoreError(
            f"store {shown}: another process wrote the same rows at the same time "
            f"(unique constraint {constraint or '?'}); nothing was written: retry"
        )
    if state == "3F000":  # invalid_schema_name: nothing on the search_path exists
        return StoreError(
            f"store {shown}: no schema of its search_path exists; create it first "
            "(CREATE SCHEMA ...)"
        )
    return None


def _install_postgresql_hooks(engine: Engine, wait: float) -> None:
    timeout_ms = max(1, round(wait * 1000))

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Connection) -> None:
        options = conn.get_execution_options()
        if options.get(_WRITE):
            # Under READ COMMITTED two imports racing would both find a robot
            # missing and both insert it (a unique-violation traceback), and two
            # read-modify-writes would lose an update.  One writer at a time per
            # store, as SQLite's BEGIN IMMEDIATE gives: an advisory lock held to
            # COMMIT/ROLLBACK, waited for at most --wait seconds (lock_timeout).
            # Each later statement still sees everything committed before it.
            # A bulk run's commits do not wait for the WAL flush
            # (synchronous_commit off: each still atomic, only not yet durable),
            # as SQLite's synchronous=NORMAL; flush_to_disk() makes them durable
            # at the end (measured: ~3 ms of fsync per file of a 500-file run).
            # One round trip for all of it (the simple protocol takes several
            # statements when there are no parameters).
            deferred = "SET LOCAL synchronous_commit = off; " if options.get(_DEFERRED) else ""
            conn.exec_driver_sql(
                f"SET LOCAL lock_timeout = {timeout_ms}; {deferred}"
                f"SELECT pg_advisory_xact_lock({_LOCK_CLASS}, "
                "hashtext(coalesce(current_schema(), '')))"
            )
        else:
            # READ COMMITTED takes a new snapshot per statement; a read (an
            # export) must see one state of the store, as it does on SQLite.
            conn.exec_driver_sql("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ")

    shown = display_name(engine.url.render_as_string(hide_password=False))

    @event.listens_for(engine, "handle_error")
    def _translate(context: ExceptionContext) -> None:
        error = context.original_exception
        known = postgresql_error(error, shown)
        if known is not None:
            raise known from error
        if context.connection is None and isinstance(
            context.sqlalchemy_exception, OperationalError
        ):
            # Connecting failed (server down, unknown database or role): one
            # line, the first of the driver's message.
            first = str(error).strip().splitlines()[0] if str(error).strip() else repr(error)
            raise StoreError(f"cannot connect to store {shown}: {first}") from error


#: PostgreSQL's ``text`` cannot hold NUL (U+0000), which the binary legacy
#: format carries and SQLite stores as is.  On PostgreSQL every text column of
#: the schema (``schema.FileText``), the bulk inserts and the raw queries store
#: NUL as ``NUL_ESCAPE`` + "0" and a literal ``NUL_ESCAPE`` as two of it; any
#: other text is stored unchanged.  U+2400 SYMBOL FOR NULL shows a SQL reader
#: where the NUL was, and it does not occur in the legacy files in practice.
NUL_ESCAPE = "\u2400"
_ESCAPED = re.compile(NUL_ESCAPE + "(.)", re.S)


def escape_nul(value: str) -> str:
    """``value`` as PostgreSQL stores it: NUL -> ``␀0``, ``␀`` -> ``␀␀``."""
    if "\0" not in value and NUL_ESCAPE not in value:
        return value
    return value.replace(NUL_ESCAPE, NUL_ESCAPE * 2).replace("\0", NUL_ESCAPE + "0")


def _unescape_one(match: re.Match[str]) -> str:
    follower = match.group(1)
    if follower == "0":
        return "\0"
    if follower == NUL_ESCAPE:
        return NUL_ESCAPE
    return match.group(0)  # not written by escape_nul (an SQL user's own text): kept


def unescape_nul(value: str) -> str:
    """The inverse of :func:`escape_nul`."""
    if NUL_ESCAPE not in value:
        return value
    return _ESCAPED.sub(_unescape_one, value)


#: (to the database, from the database) for the text of a dialect; None: as is.
TextCodec = tuple[Callable[[str], str], Callable[[str], str]]
_NUL_CODEC: TextCodec = (escape_nul, unescape_nul)


def text_codec(dialect: Dialect) -> TextCodec | None:
    """How text travels to and from ``dialect``: the NUL escape on PostgreSQL, else None.

    For code that bypasses SQLAlchemy's type processing (raw driver calls).
    """
    return _NUL_CODEC if dialect.name == "postgresql" else None


class ascii_lower(GenericFunction[str]):
    """``lower()`` folding only ASCII letters, as MRPT's strcasecmp-based query() does.

    SQLite's ``lower()`` is ASCII-only already.  PostgreSQL's follows the
    collation (``É`` -> ``é`` under most locales), except under ``"C"``.
    """

    type = Text()
    identifier = "ascii_lower"
    name = "lower"
    inherit_cache = True


@compiles(ascii_lower, "postgresql")
def _pg_ascii_lower(element: ascii_lower, compiler: SQLCompiler, **kw: Any) -> str:
    return f'lower(({compiler.process(element.clauses, **kw)}) COLLATE "C")'


def reset_id_sequences(conn: Connection, tables: Iterable[Table]) -> None:
    """Move PostgreSQL's id sequences past ids that were inserted explicitly.

    SQLite's INTEGER PRIMARY KEY takes max(id) + 1 by itself; a PostgreSQL
    SERIAL column keeps counting from its sequence, which inserts with explicit
    ids (``rpdstore db copy``) do not advance.
    """
    if conn.dialect.name != "postgresql":
        return
    quote = conn.dialect.identifier_preparer
    for table in tables:
        for column in table.primary_key.columns:
            sequence = conn.exec_driver_sql(
                "SELECT pg_get_serial_sequence(%(t)s, %(c)s)",
                {"t": quote.format_table(table), "c": column.name},
            ).scalar()
            if sequence is None:
                continue
            conn.exec_driver_sql(
                f"SELECT setval(%(s)s, coalesce((SELECT max({quote.quote(column.name)}) "
                f"FROM {quote.format_table(table)}), 0) + 1, false)",
                {"s": sequence},
            )


@contextmanager
def write_transaction(engine: Engine, *, durable: bool = True) -> Iterator[Connection]:
    """A connection in a transaction that commits on success and rolls back on error.

    On SQLite it starts with ``BEGIN IMMEDIATE``, so concurrent read-modify-write
    transactions serialise instead of losing updates.  ``durable=False``
    commits without waiting for the disk: still atomic, and crash-safe, but the
    last such commits may be lost on power failure until :func:`flush_to_disk`.
    A bulk import of many files saves one fsync per file this way.
    """
    with engine.connect() as conn:
        conn.execution_options(**{_WRITE: True, _DEFERRED: not durable})
        with conn.begin():
            yield conn


#: The files a SQLite store may consist of, besides the database file itself.
SQLITE_SIDE_FILES = ("-wal", "-shm", "-journal")


def sqlite_files(path: Path) -> list[Path]:
    """The database file and the side files SQLite may keep next to it."""
    return [path, *(Path(f"{path}{suffix}") for suffix in SQLITE_SIDE_FILES)]


def remove_sqlite_store(path: Path) -> None:
    """Delete a SQLite store (a new one a failed command created) with its side files."""
    for p in sqlite_files(path):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def flush_to_disk(engine: Engine) -> None:
    """Make every commit so far durable (after ``write_transaction(durable=False)``).

    In WAL mode a commit is durable once its log frames are on disk; fsyncing the
    ``-wal`` file writes out all of them at once.  The deferred commits also left
    the log unchecked (see ``_on_begin``): one passive checkpoint folds it into
    the database now, as a single large import's commit does.  On PostgreSQL
    the WAL is sequential: one synchronous commit of a transaction with an id
    waits for the flush of every record before its own, the deferred commits'
    included.
    """
    if _is_postgresql(engine.url):
        with engine.connect() as conn, conn.begin():
            # An id, so the commit writes a record, and waits for its flush.
            conn.exec_driver_sql("SET LOCAL synchronous_commit = on; SELECT pg_current_xact_id()")
        return
    path = sqlite_path(engine.url.render_as_string(hide_password=False))
    if path is None:
        return
    wal = Path(f"{path}-wal")
    folding: StoreError | None = None
    with engine.connect() as conn:  # never blocks: PASSIVE skips what readers still use
        try:
            conn.exec_driver_sql("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
        except StoreError as e:  # a full disk: the commits are in the log all the same
            folding = e
    try:
        fd = os.open(wal, os.O_RDONLY)
    except FileNotFoundError:
        return  # checkpointed and removed: already in the database file
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    if folding is not None:
        raise StoreError(
            f"store {display_name(str(path))}: the writes were committed, but folding them "
            f"into the database file failed (no space left, or a file-size limit?); they "
            f"are safe in {wal.name} and are folded in by the next write with room"
        ) from folding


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
        # A batch rebuild drops the table and renames the copy into place; by
        # default SQLite then checks every view and fails on those naming the
        # dropped table (the views of 0003).  The legacy rename leaves views
        # alone: they name the table again once the copy is renamed.
        raw.cursor().execute("PRAGMA legacy_alter_table = ON")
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
            raw.cursor().execute("PRAGMA legacy_alter_table = OFF")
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
    assert driver is not None  # a checked-out connection has one
    sqlite = _is_sqlite(engine.url)
    try:
        if not sqlite:
            # psycopg refuses to switch inside a transaction (SQLAlchemy's
            # first-connect checks may have left one open on a new connection).
            if driver.info.transaction_status != 0:  # not IDLE
                driver.rollback()
            driver.autocommit = True
        yield driver
    finally:
        if not sqlite:
            driver.autocommit = False
        proxy.close()
