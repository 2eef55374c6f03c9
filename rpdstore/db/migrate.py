"""Schema revisions: open a store at the right revision, upgrade it, check drift.

Alembic is driven in code (no alembic.ini): ``script_location`` comes from the
installed package, so this works from any directory and from a wheel.  Every
upgrade runs in one of our transactions, so a failing migration leaves the
store as it was.
"""

from __future__ import annotations

import io
import os
from functools import cache
from importlib.resources import files
from typing import TYPE_CHECKING, Any

from sqlalchemy import Connection, Engine, inspect, select

from rpdstore.db.direct import SCHEMA_HEAD, check_writable
from rpdstore.db.engine import (
    DEFAULT_WAIT,
    display_name,
    make_engine,
    migration_transaction,
    read_connection,
    resolve_url,
    sqlite_path,
)
from rpdstore.errors import StoreError, StoreVersionError

if TYPE_CHECKING:
    from alembic.config import Config

# Alembic is imported by the functions that migrate or check a store, not here:
# opening a store at head (every read and write) only compares alembic_version
# with SCHEMA_HEAD, and importing Alembic costs more than such a command.

PathOrUrl = str | os.PathLike[str] | None


def _script_location(script_location: str | os.PathLike[str] | None) -> str:
    if script_location is not None:
        return os.fspath(script_location)
    # Not "rpdstore:migrations": that form fails in editable installs (DESIGN.md §2).
    return str(files("rpdstore.migrations"))


def alembic_config(
    connection: Connection | None = None,
    *,
    script_location: str | os.PathLike[str] | None = None,
) -> Config:
    """An Alembic ``Config`` for our migrations, handing ``connection`` to env.py.

    ``script_location`` replaces the packaged migrations (tests use it).
    """
    from alembic.config import Config

    config = Config(stdout=io.StringIO())  # commands' chatter is not ours to print
    # The option goes through ConfigParser interpolation: a literal % must be doubled.
    config.set_main_option("script_location", _script_location(script_location).replace("%", "%%"))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


@cache
def _head(location: str) -> str:
    from alembic.script import ScriptDirectory

    head = ScriptDirectory.from_config(alembic_config(script_location=location)).get_current_head()
    if head is None:
        raise RuntimeError(f"no migrations found in {location}")
    return head


def known_revisions(*, script_location: str | os.PathLike[str] | None = None) -> set[str]:
    """Every revision this code's migrations know."""
    from alembic.script import ScriptDirectory

    script = ScriptDirectory.from_config(alembic_config(script_location=script_location))
    return {rev.revision for rev in script.walk_revisions()}


def head_revision(*, script_location: str | os.PathLike[str] | None = None) -> str:
    """The revision this code expects a store to be at."""
    return _head(_script_location(script_location))


def _current(conn: Connection) -> str | None:
    """What Alembic's ``get_current_revision`` answers, without loading Alembic."""
    if not inspect(conn).has_table("alembic_version"):
        return None
    versions = [r[0] for r in conn.exec_driver_sql("SELECT version_num FROM alembic_version")]
    if len(versions) > 1:
        raise StoreError(f"the store has several schema revisions ({', '.join(versions)})")
    return versions[0] if versions else None


def current_revision(engine: Engine) -> str | None:
    """The store's revision; ``None`` for a store no migration has run on."""
    with read_connection(engine) as conn:
        return _current(conn)


def _upgrade(conn: Connection, revision: str, script_location: str | None) -> None:
    from alembic import command
    from alembic.util import CommandError

    try:
        command.upgrade(alembic_config(conn, script_location=script_location), revision)
    except CommandError as e:
        # E.g. the store is at a revision this code does not know (written by a
        # newer rpdstore): Alembic's message says which.
        raise StoreError(f"cannot upgrade the store: {e}; is it from a newer rpdstore?") from None


def upgrade(
    engine: Engine,
    revision: str = "head",
    *,
    script_location: str | os.PathLike[str] | None = None,
) -> None:
    """Upgrade the store to ``revision`` in one transaction: all of it or none of it.

    A database with tables but no rpdstore revision is refused: adding rpdstore's
    tables to somebody else's database would make it neither.
    """
    location = _script_location(script_location)
    with migration_transaction(engine) as conn:
        foreign = set(inspect(conn).get_table_names()) - {"alembic_version"}
        if _current(conn) is None and foreign:
            name = display_name(engine.url.render_as_string(hide_password=False))
            raise StoreError(f"{name} has tables but no rpdstore revision: not an rpdstore store")
        _upgrade(conn, revision, location)


def downgrade(
    engine: Engine,
    revision: str,
    *,
    script_location: str | os.PathLike[str] | None = None,
) -> None:
    """Downgrade the store to ``revision`` (``"base"``: no schema) in one transaction."""
    from alembic import command

    location = _script_location(script_location)
    with migration_transaction(engine) as conn:
        command.downgrade(alembic_config(conn, script_location=location), revision)


def is_current(engine: Engine) -> bool:
    """Whether the store is at the head revision."""
    return current_revision(engine) == SCHEMA_HEAD


def ensure_current(engine: Engine, url: str) -> None:
    """Raise :class:`StoreVersionError` unless the store is at the head revision."""
    current = current_revision(engine)
    if current != SCHEMA_HEAD:
        raise StoreVersionError(url, current, SCHEMA_HEAD)


def check_drift(
    engine: Engine, *, script_location: str | os.PathLike[str] | None = None
) -> list[tuple[Any, ...]]:
    """What ``alembic check`` reports: the differences between models and store, or ``[]``.

    The store must be at head (Alembic refuses otherwise).
    """
    from alembic import command
    from alembic.util.exc import AutogenerateDiffsDetected

    with read_connection(engine) as conn:
        try:
            command.check(alembic_config(conn, script_location=script_location))
        except AutogenerateDiffsDetected as drift:
            return list(drift.diffs)
    return []


def open_engine(
    url_or_path: PathOrUrl,
    *,
    create: bool = False,
    wait: float = DEFAULT_WAIT,
    read_only: bool = False,
) -> Engine:
    """An engine on the store, with no revision check (``rpdstore db upgrade`` uses it).

    With ``create=True`` a missing SQLite file is created, in a folder that must
    exist.  Unless ``read_only``, a SQLite store this user may not write is
    refused here, with one line saying why, before anything is opened.
    """
    url = resolve_url(url_or_path)
    path = sqlite_path(url)
    if path is not None and create and not path.parent.is_dir():
        raise StoreError(f"cannot create store {path}: folder {path.parent} does not exist")
    if path is not None and path.exists() and not path.is_file() and not path.is_dir():
        # A FIFO or a device: SQLite's open() could wait on it forever.
        raise StoreError(f"store {path} is not a regular file; give the path of a store file")
    if path is not None and not create and not path.is_file():
        raise StoreError(f"no store at {path}: import a file first or run 'rpdstore db upgrade'")
    if path is not None and not read_only:
        check_writable(path)
    return make_engine(url, wait=wait, create=create, read_only=read_only)


def open_for_write(url_or_path: PathOrUrl, *, wait: float = DEFAULT_WAIT) -> Engine:
    """An engine on a store at head, creating and migrating a new, empty store.

    A store behind (or ahead of) head raises :class:`StoreVersionError`: upgrading
    an existing store is an explicit ``rpdstore db upgrade``.
    """
    engine = open_engine(url_or_path, create=True, wait=wait)
    try:
        _prepare_for_write(engine)
    except BaseException:
        engine.dispose()
        raise
    return engine


def _prepare_for_write(engine: Engine) -> None:
    head = SCHEMA_HEAD
    name = display_name(engine.url.render_as_string(hide_password=False))
    if current_revision(engine) == head:
        return
    # Check again under the write lock: another process may be creating it too.
    with migration_transaction(engine) as conn:
        current = _current(conn)
        if current == head:
            return
        if current is not None:
            raise StoreVersionError(name, current, head)
        if inspect(conn).get_table_names():
            raise StoreError(f"{name} has tables but no rpdstore revision: not an rpdstore store")
        _upgrade(conn, "head", None)


def upgrade_empty(conn: Connection, name: str) -> None:
    """Bring an empty store to head inside the caller's migration transaction.

    Refuses (nothing changed) a store with rows in any table, a store at another
    revision, and a database with tables but no rpdstore revision.
    """
    head = SCHEMA_HEAD
    current = _current(conn)
    if current is None:
        if inspect(conn).get_table_names():
            raise StoreError(f"{name} has tables but no rpdstore revision: not an rpdstore store")
        _upgrade(conn, "head", None)
        return
    if current != head:
        raise StoreVersionError(name, current, head)
    from rpdstore.db.schema import metadata

    for table in metadata.sorted_tables:
        if conn.execute(select(table).limit(1)).first() is not None:
            raise StoreError(
                f"store {name} is not empty (table {table.name!r} has rows): "
                "copy into a new or empty store"
            )


def open_for_read(url_or_path: PathOrUrl, *, wait: float = DEFAULT_WAIT) -> Engine:
    """An engine on an existing store at head; never creates or writes anything.

    SQLite: read-only connections, which need no write access (``rpdstore.db.direct``).
    """
    engine = open_engine(url_or_path, create=False, wait=wait, read_only=True)
    try:
        ensure_current(engine, display_name(engine.url.render_as_string(hide_password=False)))
    except BaseException:
        engine.dispose()
        raise
    return engine
