"""The file methods of :class:`rpdstore.Store`: import, export, diff and sync of legacy files.

The codec and pipeline modules are imported by the methods, so that opening a
store to read does not load them.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

from rpdstore.store_core import StoreCore

if TYPE_CHECKING:
    from rpdstore import bulk, deploy, diff, pipeline, sync
    from rpdstore.model import Fleet


class FileMethods(StoreCore):
    """Legacy files in and out of the store."""

    # -- import / export ---------------------------------------------------------------

    def import_file(
        self,
        path: str | os.PathLike[str],
        *,
        on_conflict: pipeline.OnConflict = "error",
        replace: bool = False,
        force: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> pipeline.ImportSummary:
        """Import one legacy file in one transaction (``replace=True``: on_conflict "replace")."""
        from rpdstore import pipeline

        with self._removed_if_new_and_failing():
            return pipeline.import_file(
                self.engine(write=True),
                path,
                on_conflict="replace" if replace else on_conflict,
                force=force,
                actor=actor,
                message=message,
            )

    def preview_import(
        self, path: str | os.PathLike[str], *, on_conflict: pipeline.OnConflict = "replace"
    ) -> diff.FleetDiff:
        """What importing ``path`` (replacing its robots) would change; writes nothing.

        A store that does not exist yet counts as empty (and is not created).
        """
        from rpdstore import pipeline
        from rpdstore.db import engine as db_engine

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
        actor: str | None = None,
        message: str | None = None,
    ) -> bulk.BulkResult:
        """Import files and folders (recursively), each file in its own transaction.

        A store that this call creates is removed again if no file was imported.
        """
        from rpdstore import bulk, pipeline

        path = self._sqlite_file()
        fresh = path is not None and not path.exists()
        with self._removed_if_new_and_failing():
            result = bulk.import_paths(
                self.engine(write=True),
                paths,
                pattern=pattern,
                on_conflict=on_conflict,
                force=force,
                progress=progress,
                actor=actor,
                message=message,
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
        at: int | None = None,
        force: bool = False,
    ) -> str:
        """Write the store (or ``robots``) as one legacy file; see ``pipeline.export_file``.

        ``at``: the store as it was right after that changeset.  ``force``: over a
        file linked for sync too (refused otherwise), moving its link to the export.
        """
        from rpdstore import pipeline

        engine = self.engine()
        if force and pipeline.linked_file(engine, out) is not None:
            engine = self.engine(write=True)  # the link moves to what is written
        return pipeline.export_file(
            engine, out, fmt=fmt, robots=robots, select=select, at=at, force=force
        )

    def diff(self, a: str, b: str) -> diff.FleetDiff:
        """Compare two sides: legacy files, ``store``, ``store:ROBOT``, ``@CHANGESET`` or
        ``profile:NAME`` (``rpdstore.layer_sides``: with ``store:ROBOT``, the robot's
        chain of profiles up to NAME, without its own values).

        With a ``store:ROBOT`` side, both sides are narrowed to that robot.
        """
        from rpdstore import diff, layer_sides
        from rpdstore.db import engine as db_engine
        from rpdstore.db import timeline
        from rpdstore.db.load import load_fleet

        def load(robots: list[str] | None, at: int | None = None) -> Fleet:
            with db_engine.read_connection(self.engine()) as conn:
                if at is not None:
                    return timeline.fleet_at(conn, at)
                return load_fleet(conn, robots)

        def side(spec: str, other: str) -> tuple[str, Fleet]:
            if not layer_sides.is_profile_side(spec):
                return diff.resolve_side(spec, load)
            with db_engine.read_connection(self.engine()) as conn:
                return layer_sides.profile_side(conn, spec, other, a)

        a_name, a_fleet = side(a, b)
        b_name, b_fleet = side(b, a)
        scoped = [s.split(":", 1)[1] for s in (a, b) if s.startswith("store:")]
        if scoped:
            a_fleet, b_fleet = diff.only(a_fleet, scoped), diff.only(b_fleet, scoped)
        return diff.diff_fleets(a_fleet, b_fleet, a_name, b_name)

    def sync(
        self,
        paths: Sequence[str | os.PathLike[str]] = (),
        *,
        pattern: str = "*",
        dry_run: bool = False,
        prefer: sync.Side | None = None,
        on_conflict: pipeline.OnConflict = "error",
        actor: str | None = None,
        message: str | None = None,
        progress: sync.Progress | None = None,
        force: bool = False,
    ) -> sync.SyncResult:
        """Two-way sync of linked legacy files (no paths: all of them); see ``rpdstore.sync``.

        ``force``: also where the sync removes robots from the store or a file.
        """
        from rpdstore import bulk, pipeline, sync
        from rpdstore.db import engine as db_engine

        if dry_run and not db_engine.store_exists(self.url):
            eng = None
        else:
            eng = self.engine(write=not dry_run)
        if eng is None:
            return sync.SyncResult(
                [
                    sync.FileSync(str(p), "linked", to_store=pipeline.preview_import(None, p))
                    for p in bulk.expand(paths, pattern)
                ]
            )
        with self._removed_if_new_and_failing():
            return sync.sync_paths(
                eng,
                paths,
                pattern=pattern,
                dry_run=dry_run,
                prefer=prefer,
                on_conflict=on_conflict,
                actor=actor,
                message=message,
                progress=progress,
                force=force,
            )

    def export_per_robot(
        self,
        folder: str | os.PathLike[str],
        *,
        fmt: str | None = None,
        robots: list[str] | None = None,
        force: bool = False,
    ) -> list[deploy.DeployedFile]:
        """One deployment file per robot in ``folder`` (see ``deploy.export_per_robot``)."""
        from rpdstore import deploy

        return deploy.export_per_robot(self.engine(), folder, fmt=fmt, robots=robots, force=force)
