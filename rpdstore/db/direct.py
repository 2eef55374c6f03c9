"""A SQLite store through the driver alone: read-only connections, and why a write cannot be.

Read commands (``selected``, ``param``, ``settings``, ...) and the query layer
open a SQLite store with :mod:`sqlite3` only: importing SQLAlchemy and Alembic
would cost several times the whole command (``benchmarks/bench_startup.py``).
Nothing here imports more than the standard library.

Read-only access is a first-class way to use a store:

* no read connection can write: ``PRAGMA query_only`` on every one, and where
  this user may not write the file or its folder, ``mode=ro`` too, so a store
  you may read but not write (a mode-444 file, a file of another user) reads as
  any other.  Where you may write both, the connection is opened read-write
  (``mode=rw``, never creating the file) all the same: only such a connection
  can remove the ``-wal`` and ``-shm`` files SQLite makes beside the store when
  it is the last to close, and a reader's leftovers, owned by the reader, would
  lock the store's owner out of writing;
* when the store's folder is not writable for you and no ``-wal`` file
  exists, the connection is also ``immutable=1``: SQLite then takes no locks
  and creates no ``-shm`` file (which it could not).  The price is that such a
  reader does not see a writer: if the owner writes the store meanwhile, a read
  may see a mix of before and after, or fail with "database disk image is
  malformed".  :func:`changed` tells a long-lived reader that the file changed,
  so that it opens it again instead of serving what it read before.  A folder
  you cannot write is a store somebody else maintains: read it when nobody
  writes, or ask for write access to the folder (a ``-shm`` file beside the
  store then coordinates readers and writers);
* a long query can be stopped: every connection gets a progress handler that
  lets Python run its signal handlers (Ctrl-C, SIGTERM) while SQLite works, and
  the statement then ends as ``SQLITE_INTERRUPT`` (:func:`error_for` raises
  KeyboardInterrupt for it);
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
SCHEMA_HEAD = "0004"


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


def immutable(path: Path) -> bool:
    """Whether a read-only connection opens ``path`` ``immutable=1`` (see the module doc)."""
    return not _writable(path.parent) and not Path(f"{path}-wal").exists()


def read_only_uri(path: Path) -> str:
    """The URI filename a read connection opens ``path`` with (see the module doc).

    The connection must then run :func:`prepare_read_only`.
    """
    if _writable(path) and _writable(path.parent):
        return f"{path.as_uri()}?mode=rw"
    uri = f"{path.as_uri()}?mode=ro"
    if immutable(path):
        uri += "&immutable=1"
    return uri


#: SQLite virtual-machine steps between two calls of the progress handler
#: (about a millisecond of work): often enough for Ctrl-C, too rare to cost.
PROGRESS_STEPS = 100_000


def _let_signals_run() -> int:
    # Python runs pending signal handlers between bytecodes, and a long SQLite
    # call has none: this call gives it some.  A handler that raises (Ctrl-C)
    # makes it fail, which SQLite takes as "interrupt the statement".
    return 0


def interruptible(conn: sqlite3.Connection) -> None:
    """Let Ctrl-C and SIGTERM stop a long statement on ``conn`` (see the module doc)."""
    conn.set_progress_handler(_let_signals_run, PROGRESS_STEPS)


def prepare_read_only(conn: sqlite3.Connection) -> None:
    """What every read connection runs first: no writes, and interruptible."""
    conn.execute("PRAGMA query_only = ON")
    interruptible(conn)


def signature(path: Path) -> tuple[int, int, int] | None:
    """What :func:`changed` compares: the file's inode, size and modification time."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def changed(path: Path, seen: tuple[int, int, int] | None) -> bool:
    """Whether the file at ``path`` changed since its :func:`signature` was ``seen``."""
    return signature(path) != seen


def error_for(error: sqlite3.Error, path: Path | None, shown: str) -> StoreError | None:
    """The one-line error for a SQLite error about the store itself (None: not one of those)."""
    code = getattr(error, "sqlite_errorcode", 0)
    primary = code & 0xFF  # strip the extended part
    if primary == sqlite3.SQLITE_INTERRUPT:
        # A signal handler stopped the statement (interruptible): Ctrl-C or SIGTERM.
        raise KeyboardInterrupt from error
    if primary == sqlite3.SQLITE_CORRUPT:
        return StoreError(
            f"store {shown} is damaged (database disk image is malformed); if its owner was "
            "writing it while you read it from a folder you cannot write, retry, else restore "
            "it from a copy"
        )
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
    if primary == sqlite3.SQLITE_CANTOPEN:
        found = open_problem(path, shown) if path is not None else None
        return found or StoreError(f"store {shown} cannot be opened; give the path of a store file")
    return None


def open_problem(path: Path, shown: str) -> StoreError | None:
    """Why the store file at ``path`` cannot be opened to read, if it can be told."""
    if not path.exists():
        return StoreError(f"no store at {shown}: import a file first or run 'rpdstore db upgrade'")
    if path.is_dir():
        return StoreError(f"store {shown} is a directory; give the path of a store file")
    if not path.is_file():  # a FIFO or a device: opening it could wait forever
        return StoreError(f"store {shown} is not a regular file; give the path of a store file")
    if not os.access(path, os.R_OK):
        return StoreError(f"store {shown} is not readable for you (permission denied)")
    for suffix in ("-wal", "-shm"):
        side = Path(f"{path}{suffix}")
        if side.exists() and not os.access(side, os.R_OK):
            return StoreError(f"store {shown}: {side.name} is not readable for you")
    if Path(f"{path}-wal").exists() and not _writable(path.parent) and _stranded(path):
        return StoreError(
            f"store {shown} has a -wal file (writes not yet folded into the store) and "
            "its folder is not writable for you, so SQLite cannot read them; ask its "
            "owner to open it once (any rpdstore command folds them in), or copy the "
            "store with its -wal file into a folder you can write"
        )
    return None


def _stranded(path: Path) -> bool:
    # A -wal needs a -shm to be read; in a folder you cannot write, SQLite cannot make one.
    return not Path(f"{path}-shm").exists()


def connect_read_only(path: Path, *, wait: float = DEFAULT_WAIT) -> sqlite3.Connection:
    """An autocommit, read-only connection to the existing store at ``path``.

    Never creates anything.  Errors are one-line :class:`StoreError`\\ s.
    """
    shown = str(path)
    problem = open_problem(path, shown)
    if problem is not None:
        raise problem
    try:
        # isolation_level=None: pysqlite emits no BEGIN; each statement is its
        # own read transaction unless the caller begins one.
        # check_same_thread=False, as SQLAlchemy's pysqlite does for files: a
        # library user may share one Store between threads.
        conn = sqlite3.connect(
            read_only_uri(path),
            uri=True,
            isolation_level=None,
            timeout=wait,
            check_same_thread=False,
        )
    except sqlite3.Error as e:
        raise (error_for(e, path, shown) or StoreError(f"store {shown}: {e}")) from None
    prepare_read_only(conn)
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
