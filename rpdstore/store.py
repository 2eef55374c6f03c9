"""The store as one object: ``open_store(path_or_url)`` is the Python API's front door."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from types import TracebackType

from sqlalchemy import Engine

from rpdstore import bulk, diff, pipeline
from rpdstore.db import engine as db_engine
from rpdstore.db import migrate
from rpdstore.db.load import load_fleet, robot_id, set_selection
from rpdstore.model import Fleet, Shape2D
from rpdstore.query import Queries

PathOrUrl = str | os.PathLike[str] | None


class Store:
    """An rpdstore store: RPD_Server services, import and export.

    Reads need an existing store at head; the first write creates a missing
    SQLite file at head.  Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path_or_url: PathOrUrl = None, *, wait: float = db_engine.DEFAULT_WAIT):
        self.url = db_engine.resolve_url(path_or_url)
        self.wait = wait
        self._engine: Engine | None = None
        self._writable = False
        self._stack = contextlib.ExitStack()
        self._queries: Queries | None = None

    # -- lifecycle ---------------------------------------------------------------------

    def __enter__(self) -> Store:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._stack.close()
        self._queries = None
        if self._engine is not None:
            self._engine.dispose()
            self._engine = None

    @property
    def display(self) -> str:
        return db_engine.display_name(self.url)

    def engine(self, *, write: bool = False) -> Engine:
        """The store's engine; ``write=True`` creates and migrates a new store first."""
        if self._engine is None or (write and not self._writable):
            if self._engine is not None:
                self.close()
            opener = migrate.open_for_write if write else migrate.open_for_read
            self._engine = opener(self.url, wait=self.wait)
            self._writable = write
        return self._engine

    @property
    def queries(self) -> Queries:
        if self._queries is None:
            eng = self.engine()
            raw = self._stack.enter_context(db_engine.autocommit_dbapi(eng))
            self._queries = Queries(eng, raw)
        return self._queries

    # -- RPD_Server services -----------------------------------------------------------

    def robot_name(self) -> str:
        return self.queries.robot_name()

    def robots(self) -> list[str]:
        return self.queries.robots()

    def get_param(self, name: str, robot: str | None = None) -> str:
        return self.queries.get_param(name, robot)

    def settings_for_module(self, module: str, alias: str = "", robot: str | None = None) -> str:
        return self.queries.settings_for_module(module, alias, robot)

    def alias_count(self, module: str, robot: str | None = None) -> int:
        return self.queries.alias_count(module, robot)

    def aliases(self, module: str, robot: str | None = None) -> list[str]:
        return self.queries.aliases(module, robot)

    def shape_2d(self, robot: str | None = None) -> Shape2D:
        return self.queries.shape_2d(robot)

    def select(self, robot: str) -> None:
        """Make ``robot`` the selected one (``selected_RPD``)."""
        self.engine()  # an existing store: selecting must not create an empty one
        eng = self.engine(write=True)
        with db_engine.write_transaction(eng) as conn:
            set_selection(conn, robot_id(conn, robot))

    # -- import / export ---------------------------------------------------------------

    def import_file(
        self,
        path: str | os.PathLike[str],
        *,
        on_conflict: pipeline.OnConflict = "error",
        replace: bool = False,
        force: bool = False,
    ) -> pipeline.ImportSummary:
        """Import one legacy file in one transaction (``replace=True``: on_conflict "replace")."""
        with self._removed_if_new_and_failing():
            return pipeline.import_file(
                self.engine(write=True),
                path,
                on_conflict="replace" if replace else on_conflict,
                force=force,
            )

    @contextlib.contextmanager
    def _removed_if_new_and_failing(self) -> Iterator[None]:
        """Remove a SQLite store that this call created, if the call fails.

        A failed import must leave things as they were, and "as they were" for a
        store that did not exist is no file at all.
        """
        path = db_engine.sqlite_path(self.url)
        fresh = path is not None and not path.exists()
        try:
            yield
        except BaseException:
            if fresh:
                self._remove_store()
            raise

    def _remove_store(self) -> None:
        self.close()
        path = db_engine.sqlite_path(self.url)
        if path is not None:
            db_engine.remove_sqlite_store(path)

    def preview_import(
        self, path: str | os.PathLike[str], *, on_conflict: pipeline.OnConflict = "replace"
    ) -> diff.FleetDiff:
        """What importing ``path`` (replacing its robots) would change; writes nothing.

        A store that does not exist yet counts as empty (and is not created).
        """
        if not db_engine.store_exists(self.url):
            return pipeline.preview_import(None, path, on_conflict=on_conflict)
        return pipeline.preview_import(self.engine(), path, on_conflict=on_conflict)

    def import_paths(
        self,
        paths: Sequence[str | os.PathLike[str]],
        *,
        pattern: str = "*",
        on_conflict: pipeline.OnConflict = "error",
        force: bool = False,
        progress: bulk.Progress | None = None,
    ) -> bulk.BulkResult:
        """Import files and folders (recursively), each file in its own transaction.

        A store that this call creates is removed again if no file was imported.
        """
        path = db_engine.sqlite_path(self.url)
        fresh = path is not None and not path.exists()
        with self._removed_if_new_and_failing():
            result = bulk.import_paths(
                self.engine(write=True),
                paths,
                pattern=pattern,
                on_conflict=on_conflict,
                force=force,
                progress=progress,
            )
        if fresh and not any(
            isinstance(r, pipeline.ImportSummary) and r.status == "imported" for r in result.results
        ):
            self._remove_store()
        return result

    def export_file(
        self,
        out: str | os.PathLike[str],
        *,
        fmt: str | None = None,
        robots: list[str] | None = None,
        select: str | None = None,
    ) -> str:
        """Write the store (or ``robots``) as one legacy file; see ``pipeline.export_file``."""
        return pipeline.export_file(self.engine(), out, fmt=fmt, robots=robots, select=select)

    def diff(self, a: str, b: str) -> diff.FleetDiff:
        """Compare two sides: legacy files, ``store`` or ``store:ROBOT``.

        With a ``store:ROBOT`` side, both sides are narrowed to that robot.
        """

        def load(robots: list[str] | None) -> Fleet:
            with db_engine.read_connection(self.engine()) as conn:
                return load_fleet(conn, robots)

        a_name, a_fleet = diff.resolve_side(a, load)
        b_name, b_fleet = diff.resolve_side(b, load)
        scoped = [s.split(":", 1)[1] for s in (a, b) if s.startswith("store:")]
        if scoped:
            a_fleet, b_fleet = diff.only(a_fleet, scoped), diff.only(b_fleet, scoped)
        return diff.diff_fleets(a_fleet, b_fleet, a_name, b_name)

    def export_per_robot(
        self,
        folder: str | os.PathLike[str],
        *,
        fmt: str | None = None,
        robots: list[str] | None = None,
    ) -> list[pipeline.DeployedFile]:
        """One deployment file per robot in ``folder`` (see ``pipeline.export_per_robot``)."""
        return pipeline.export_per_robot(self.engine(), folder, fmt=fmt, robots=robots)


def open_store(path_or_url: PathOrUrl = None, *, wait: float = db_engine.DEFAULT_WAIT) -> Store:
    """The store at ``path_or_url``.

    A plain path means SQLite; None means ``$RPDSTORE_DB``, else ``./rpdstore.sqlite``.
    """
    return Store(path_or_url, wait=wait)
