"""A SQLite store through the driver alone: read-only connections, and why a write cannot be.

Read commands (``selected``, ``param``, ``settings``, ...) and the query layer
open a SQLite store with :mod:`sqlite3` only: importing SQLAlchemy and Alembic
would cost several times the whole command (``benchmarks/bench_startup.py``).
Nothing here imports more than the standard library.

Read-only access is a first-class way to use a store:

* every read connection is ``mode=ro``: it never creates, writes or changes
  the journal mode of the file, so a store you may read but not write (a
  mode-444 file, a file of another user) reads as any other;
* when the store's folder is not writable for you and no ``-wal`` file
  exists, the connection is also ``immutable=1``: SQLite then takes no locks
  and creates no ``-shm`` file (which it could not).  The price is that such a
  reader does not see a writer: if the owner writes the store meanwhile, a read
  may see a mix of before and after, or fail with "database disk image is
  malformed".  A folder you cannot write is a store somebody else maintains:
  read it when nobody writes, or ask for write access to the folder (a
  ``-shm`` file beside the store then coordinates readers and writers);
* a write on a store you may not write is refused before anything starts,
  with one line saying why (:func:`write_problem`).
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from rpdstore.errors import StoreError, StoreVersionError

#: Used when neither a path/URL nor ``$RPDSTORE_DB`` is given.
DEFAULT_STORE = "rpdstore.sqlite"
ENV_VAR = "RPDSTORE_DB"
#: Seconds a writer waits for another process's write lock before giving up.
DEFAULT_WAIT = 5.0
#: The schema revision this code reads and writes: the newest migration under
#: migrations/versions (a test checks it against Alembic's head).  Reads compare
#: the store's ``alembic_version`` with it, so they need not load Alembic.
SCHEMA_HEAD = "0003"


def store_value(path_or_url: str | os.PathLike[str] | None) -> str:
    """What names the store: the argument, else ``$RPDSTORE_DB``, else ``./rpdstore.sqlite``."""
    if path_or_url is None:
        path_or_url = os.environ.get(ENV_VAR) or DEFAULT_STORE
    return os.fspath(path_or_url)


def plain_path(value: str) -> Path | None:
    """The SQLite file a store value names as a plain path; None for a URL (``://``)."""
    if "://" in value:
        return None
    return Path(os.path.abspath(os.path.expanduser(value)))


def _writable(path: Path) -> bool:
    return os.access(path, os.W_OK)


def write_problem(path: Path) -> str | None:
    """Why this user cannot write the SQLite store at ``path`` (None: nothing stops it).

    Writing needs the file and, for the ``-wal`` and ``-shm`` files SQLite
    creates and removes beside it, its folder; side files that exist must be
    writable too.  A missing store needs a folder to be created in.
    """
    folder = path.parent
    if not path.exists():
        if not folder.is_dir():
            return None  # the opener reports a missing folder itself
        return None if _writable(folder) else f"cannot create files in folder {folder}"
    if path.is_dir():
        return None  # "is a directory" is reported by the opener
    if not _writable(path):
        return "the file is not writable for you"
    if not _writable(folder):
        return f"its folder {folder} is not writable for you (SQLite keeps -wal/-shm files there)"
    for suffix in ("-wal", "-shm"):
        side = Path(f"{path}{suffix}")
        if side.exists() and not _writable(side):
            return f"{side.name} is not writable for you"
    return None


def read_only_error(path: Path, why: str) -> StoreError:
    return StoreError(
        f"store {path} is read-only for you: {why}; read commands still work "
        "(ask its owner for write access, or copy it with 'rpdstore db copy')"
    )


def check_writable(path: Path) -> None:
    """Raise the one-line "read-only for you" error if this user cannot write ``path``."""
    why = write_problem(path)
    if why is not None:
        raise read_only_error(path, why)


def read_only_uri(path: Path) -> str:
    """The URI filename a read-only connection opens ``path`` with (see the module doc)."""
    uri = f"{path.as_uri()}?mode=ro"
    if not _writable(path.parent) and not Path(f"{path}-wal").exists():
        uri += "&immutable=1"
    return uri


def error_for(error: sqlite3.Error, path: Path | None, shown: str) -> StoreError | None:
    """The one-line error for a SQLite error about the store itself (None: not one of those)."""
    code = getattr(error, "sqlite_errorcode", 0)
    primary = code & 0xFF  # strip the extended part
    if primary == sqlite3.SQLITE_NOTADB:
        # E.g. --db pointed at a legacy .db file (XML), which is no store.
        return StoreError(
            f"{shown} is not an rpdstore store (not a SQLite database); "
            "to read a legacy file, use 'rpdstore import' or 'rpdstore legacy dump'"
        )
    if primary == sqlite3.SQLITE_READONLY and path is not None:
        return read_only_error(path, write_problem(path) or "SQLite refused to write it")
    if not isinstance(error, sqlite3.OperationalError):
        return None
    # BUSY_SNAPSHOT is not contention a wait would cure: a read transaction
    # tried to write after another process committed (use write_transaction).
    if primary == sqlite3.SQLITE_BUSY and code != sqlite3.SQLITE_BUSY_SNAPSHOT:
        return StoreError(
            f"store {shown} is busy: another process is writing it; retry or pass --wait SECONDS"
        )
    if primary == sqlite3.SQLITE_CANTOPEN and path is not None and not path.exists():
        return StoreError(f"no store at {shown}: import a file first or run 'rpdstore db upgrade'")
    if primary == sqlite3.SQLITE_CANTOPEN and path is not None and path.is_dir():
        return StoreError(f"store {shown} is a directory; give the path of a store file")
    if primary == sqlite3.SQLITE_CANTOPEN and path is not None and not os.access(path, os.R_OK):
        return StoreError(f"store {shown} is not readable for you (permission denied)")
    if primary == sqlite3.SQLITE_CANTOPEN:
        return StoreError(f"store {shown} cannot be opened; give the path of a store file")
    return None


def connect_read_only(path: Path, *, wait: float = DEFAULT_WAIT) -> sqlite3.Connection:
    """An autocommit, read-only connection to the existing store at ``path``.

    Never creates anything.  Errors are one-line :class:`StoreError`\\ s.
    """
    shown = str(path)
    if not path.exists():
        raise StoreError(f"no store at {shown}: import a file first or run 'rpdstore db upgrade'")
    if path.is_dir():
        raise StoreError(f"store {shown} is a directory; give the path of a store file")
    if not os.access(path, os.R_OK):
        raise StoreError(f"store {shown} is not readable for you (permission denied)")
    try:
        # isolation_level=None: pysqlite emits no BEGIN; each statement is its
        # own read transaction unless the caller begins one.
        # check_same_thread=False, as SQLAlchemy's pysqlite does for files: the
        # HTTP server answers from a thread pool on one read-only connection.
        conn = sqlite3.connect(
            read_only_uri(path),
            uri=True,
            isolation_level=None,
            timeout=wait,
            check_same_thread=False,
        )
    except sqlite3.Error as e:
        raise (error_for(e, path, shown) or StoreError(f"store {shown}: {e}")) from None
    return conn


def schema_revision(conn: sqlite3.Connection, path: Path) -> str | None:
    """The store's schema revision (``alembic_version``), None for a database without one."""
    shown = str(path)
    try:
        row = conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name = 'alembic_version'"
        ).fetchone()
        if row is None:
            return None
        version = conn.execute("SELECT version_num FROM alembic_version").fetchone()
    except sqlite3.Error as e:
        raise (error_for(e, path, shown) or StoreError(f"store {shown}: {e}")) from None
    return None if version is None else str(version[0])


def open_current(path: Path, *, wait: float = DEFAULT_WAIT) -> sqlite3.Connection:
    """A read-only connection to the store at ``path``, which must be at :data:`SCHEMA_HEAD`."""
    conn = connect_read_only(path, wait=wait)
    try:
        current = schema_revision(conn, path)
        if current != SCHEMA_HEAD:
            raise StoreVersionError(str(path), current, SCHEMA_HEAD)
    except BaseException:
        conn.close()
        raise
    return conn


def has_committed_data(path: Path) -> bool:
    """Whether the SQLite store at ``path`` holds a committed changeset (cleanup's test)."""
    try:
        conn = sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True, isolation_level=None)
    except sqlite3.Error:
        return False
    try:
        return conn.execute("SELECT 1 FROM changeset LIMIT 1").fetchone() is not None
    except sqlite3.Error:
        return False  # no schema yet: nothing was committed
    finally:
        conn.close()
