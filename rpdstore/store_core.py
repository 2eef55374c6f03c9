"""What every part of :class:`rpdstore.Store` stands on: naming the store, opening it, closing it.

The store is opened as late as possible, and only as far as the call needs:

* the RPD_Server services on a SQLite file go through ``sqlite3`` alone
  (``rpdstore.db.direct``), read-only: no SQLAlchemy, no Alembic, no write
  access needed;
* other reads get a read-only SQLAlchemy engine; writes a read-write one,
  which creates and migrates a missing SQLite store first.

Nothing here imports SQLAlchemy at module level: ``import rpdstore`` and a read
command stay fast (``benchmarks/bench_startup.py``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from sqlite3 import Connection, Error
from types import TracebackType
from typing import TYPE_CHECKING

from rpdstore.db import direct
from rpdstore.errors import StoreError

if TYPE_CHECKING:
    from sqlalchemy import Engine

    from rpdstore.query import Queries

PathOrUrl = str | os.PathLike[str] | None


class StoreCore:
    """The store's location and its connections (see :class:`rpdstore.Store`)."""

    def __init__(
        self,
        path_or_url: PathOrUrl = None,
        *,
        wait: float = direct.DEFAULT_WAIT,
        read_only: bool = False,
    ) -> None:
        self._value = direct.store_value(path_or_url)
        #: The SQLite file when the store is named by a plain path (None: a URL).
        self._path = direct.plain_path(self._value)
        self._url: str | None = None
        self.wait = wait
        #: Refuse every write (reads never write, whatever this says).
        self.read_only = read_only
        self._engine: Engine | None = None
        self._writable = False
        self._stack = contextlib.ExitStack()
        self._queries: Queries | None = None
        #: The services' own sqlite3 connection (a store named by a path), and
        #: the file's signature when that connection is immutable.
        self._raw: Connection | None = None
        self._watched: tuple[int, int, int] | None = None

    # -- lifecycle ---------------------------------------------------------------------

    def __enter__(self) -> StoreCore:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _close_raw(self) -> None:
        if self._raw is not None:
            self._raw.close()
            self._raw = None
            self._queries = None

    def close(self) -> None:
        self._close_raw()
        self._stack.close()
        self._queries = None
        if self._engine is not None:
            self._engine.dispose()
            self._engine = None

    @property
    def url(self) -> str:
        """The store's SQLAlchemy URL (a plain path becomes ``sqlite:///...``)."""
        if self._url is None:
            from rpdstore.db.engine import resolve_url

            self._url = resolve_url(self._value)
        return self._url

    @property
    def display(self) -> str:
        """How messages name the store: its file, or its URL without the password."""
        if self._path is not None:
            return str(self._path)
        from rpdstore.db.engine import display_name

        return display_name(self.url)

    def engine(self, *, write: bool = False) -> Engine:
        """The store's engine; ``write=True`` creates and migrates a new store first.

        A read engine cannot write (on SQLite its connections are ``mode=ro``).
        """
        if write and self.read_only:
            raise StoreError(
                f"store {self.display} was opened read-only (read_only=True): nothing is written"
            )
        if self._engine is None or (write and not self._writable):
            from rpdstore.db import migrate

            if self._engine is not None:
                self.close()
            opener = migrate.open_for_write if write else migrate.open_for_read
            self._engine = opener(self.url, wait=self.wait)
            self._writable = write
        return self._engine

    @property
    def queries(self) -> Queries:
        """The RPD_Server services on one autocommit driver connection."""
        # An immutable connection (a folder this user cannot write) never sees the
        # file change: once it has, read it anew (rpdstore.db.direct).
        path, watched = self._path, self._watched
        if self._raw is not None and path and watched and direct.changed(path, watched):
            self._close_raw()
        if self._queries is None:
            from rpdstore.query import Queries

            if self._path is not None:
                path, shown = self._path, str(self._path)
                self._watched = direct.signature(path) if direct.immutable(path) else None
                self._raw = direct.open_current(path, wait=self.wait)

                def translate(e: Exception) -> Exception | None:
                    return direct.error_for(e, path, shown) if isinstance(e, Error) else None

                self._queries = Queries(
                    self._raw, "sqlite", track_commits=True, translate=translate
                )
            else:
                from rpdstore.db import engine as db_engine

                eng = self.engine()
                raw = self._stack.enter_context(db_engine.autocommit_dbapi(eng))
                self._queries = Queries(
                    raw,
                    eng.dialect.name,
                    codec=db_engine.text_codec(eng.dialect),
                    track_commits=db_engine.sqlite_path(self.url) is not None
                    and eng.dialect.name == "sqlite",
                )
        return self._queries

    # -- a store this call created -----------------------------------------------------

    def _sqlite_file(self) -> Path | None:
        if self._path is not None:
            return self._path
        from rpdstore.db.engine import sqlite_path

        return sqlite_path(self.url)

    @contextlib.contextmanager
    def _removed_if_new_and_failing(self) -> Iterator[None]:
        """Remove a SQLite store that this call created, if the call fails before committing.

        A failed command must leave things as they were, and "as they were" for a
        store that did not exist is no file at all.  Once something is committed
        (the first files of an interrupted bulk import), the store stays.
        """
        path = self._sqlite_file()
        fresh = path is not None and not path.exists()
        try:
            yield
        except BaseException:
            if fresh and path is not None and not direct.has_committed_data(path):
                self._remove_store()
            raise

    def _remove_store(self) -> None:
        from rpdstore.db.engine import remove_sqlite_store

        self.close()
        path = self._sqlite_file()
        if path is not None:
            remove_sqlite_store(path)
