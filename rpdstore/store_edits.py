"""The editing methods of :class:`rpdstore.Store`: every write but import and sync.

Each edit is one changeset in one transaction (``_edit``); the library modules
that do the work (``rpdstore.edit``, ``rpdstore.db.history``) are imported by
the methods, so that opening a store to read does not load them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from rpdstore.errors import ConflictError, EditError
from rpdstore.store_core import StoreCore

if TYPE_CHECKING:
    from sqlalchemy import Connection

    from rpdstore import edit
    from rpdstore.db import history as db_history
    from rpdstore.db.timeline import Expect


@dataclass(frozen=True, slots=True)
class Edited:
    """What an edit wrote: its changeset (None: nothing changed) and the robots it changed."""

    changeset: int | None
    robots: tuple[str, ...]

    def __str__(self) -> str:
        if self.changeset is None:
            return "nothing to change"
        n = len(self.robots)
        return f"changeset {self.changeset}: {n} robot{'s' if n != 1 else ''} changed"


class EditMethods(StoreCore):
    """Edits of parameters, settings, devices and robots, each one changeset."""

    def select(
        self,
        robot: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Make ``robot`` the selected one (``selected_RPD``), as one changeset."""
        from rpdstore.db import history as db_history
        from rpdstore.db.load import robot_id

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            robot_id(conn, robot)  # NotFoundError naming the robots there are
            db_history.put_selection(conn, robot, rec)
            return []

        return self._edit("select", actor, message or f"select {robot}", run, expect=expect)

    # -- editing -----------------------------------------------------------------------

    def _edit(
        self,
        command: str,
        actor: str | None,
        message: str,
        run: Callable[[Connection, db_history.Recorder], list[str]],
        *,
        create: bool = False,
        expect: Expect | None = None,
    ) -> Edited:
        from rpdstore.db import engine as db_engine
        from rpdstore.db import history as db_history

        if not create:
            self.engine()  # an existing store: an edit must not create an empty one
        with (
            self._removed_if_new_and_failing(),
            db_engine.write_transaction(self.engine(write=True)) as conn,
        ):
            if expect is not None:
                expect.check(conn)
            rec = db_history.Recorder()
            robots = run(conn, rec)
            cs = rec.commit(conn, command=command, actor=actor, message=message)
        return Edited(cs, tuple(robots))

    def _bulk_edit(
        self,
        change: edit.Edit,
        what: str,
        robots: Sequence[str],
        all_robots: bool,
        with_module: str | None,
        actor: str | None,
        message: str | None,
        expect: Expect | None,
    ) -> Edited:
        from rpdstore import robot_writes

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            chosen = robot_writes.choose(
                conn, robots, all_robots=all_robots, with_module=with_module
            )
            return robot_writes.apply(conn, chosen, change, rec)

        return self._edit("edit", actor, message or what, run, expect=expect)

    def _robot_edit(
        self,
        robot: str,
        change: edit.Edit,
        what: str,
        actor: str | None,
        message: str | None,
        expect: Expect | None,
        *,
        check: Callable[[Connection], None] | None = None,
    ) -> Edited:
        """``change`` on exactly ``robot`` (a name, never a glob), as one changeset."""
        from rpdstore import robot_writes
        from rpdstore.db.load import robot_id

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            robot_id(conn, robot)  # NotFoundError naming the robots there are
            if check is not None:
                check(conn)
            return robot_writes.apply(conn, [robot], change, rec)

        return self._edit("edit", actor, message or what, run, expect=expect)

    def set_param(
        self,
        name: str,
        value: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Set a global parameter on the robots named (globs allowed) or all."""
        from rpdstore import edit

        return self._bulk_edit(
            edit.set_param(name, value),
            f"param set {name}={value}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def replace_params(
        self,
        robot: str,
        params: Sequence[tuple[str, str]],
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Make ``robot``'s global parameters exactly ``params`` (name, value), in order."""
        from rpdstore import edit

        return self._robot_edit(
            robot, edit.replace_params(params), f"param table of {robot}", actor, message, expect
        )

    def unset_param(
        self,
        name: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        from rpdstore import edit

        return self._bulk_edit(
            edit.unset_param(name),
            f"param unset {name}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def set_settings(
        self,
        module: str,
        alias: str,
        config: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        allow_named_alias: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Set (or add) the settings table MODULE:ALIAS's text on the robots named."""
        from rpdstore import edit

        return self._bulk_edit(
            edit.set_settings(module, alias, config, allow_named_alias=allow_named_alias),
            f"settings set {module}:{alias}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def remove_settings(
        self,
        module: str,
        alias: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        from rpdstore import edit

        return self._bulk_edit(
            edit.remove_settings(module, alias),
            f"settings remove {module}:{alias}",
            robots,
            all_robots,
            with_module,
            actor,
            message,
            expect,
        )

    def set_key(
        self,
        module: str,
        alias: str,
        key: str,
        value: str,
        *,
        section: str | None = None,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Set one key in the text of MODULE:ALIAS (ALIAS may be a glob) on robots having it."""
        from rpdstore import edit

        where = f"[{section}] " if section is not None else ""
        return self._bulk_edit(
            edit.set_key(module, alias, key, value, section),
            f"settings set-key {module}:{alias} {where}{key}={value}",
            robots,
            all_robots,
            module,
            actor,
            message,
            expect,
        )

    def add_robot(
        self,
        name: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """A new robot with no parameters or settings (the store is created if missing)."""
        from rpdstore import robot_writes

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            robot_writes.add_robot(conn, name, rec)
            return [name]

        return self._edit(
            "edit", actor, message or f"robot add {name}", run, create=True, expect=expect
        )

    def remove_robots(
        self,
        robots: Sequence[str],
        *,
        all_robots: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        from rpdstore import robot_writes

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            if not robots and not all_robots:  # choose()'s hint names --robot, not arguments
                raise EditError("name the robots to remove (globs allowed) or pass --all")
            chosen = robot_writes.choose(conn, robots, all_robots=all_robots)
            robot_writes.remove_robots(conn, chosen, rec)
            return chosen

        what = "all robots" if all_robots else " ".join(robots)
        return self._edit("edit", actor, message or f"robot remove {what}", run, expect=expect)

    def rename_robot(
        self,
        old: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        from rpdstore import robot_writes

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            robot_writes.rename_robot(conn, old, new, rec)
            return [new]

        return self._edit("edit", actor, message or f"robot rename {old} {new}", run, expect=expect)

    def copy_robot(
        self,
        source: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        from rpdstore import profiles, robot_writes

        def run(conn: Connection, rec: db_history.Recorder) -> list[str]:
            robot_writes.copy_robot(conn, source, new, rec)
            profiles.copy_layering(conn, source, new, rec)  # a layered robot's copy too
            return [new]

        return self._edit(
            "edit", actor, message or f"robot copy {source} {new}", run, expect=expect
        )

    def add_device(
        self,
        robot: str,
        device: edit.NewDevice,
        *,
        settings: tuple[str, str, str] | None = None,
        allow_named_alias: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Add a logical device to ``robot`` ("add sensor"), with its module's settings
        (``(module, alias, config)``) if given: one changeset.  Settings that exist
        already are kept (an empty or equal config) or refused, never overwritten."""
        from rpdstore import devices, edit
        from rpdstore.db import history as db_history

        # The device first: a robot without a device table gets one holding the
        # devices inferred from its modules as they were, not with the new one.
        steps = [edit.add_device(device)]
        if settings is not None:
            module, alias, config = settings
            steps.append(
                edit.add_settings(module, alias, config, allow_named_alias=allow_named_alias)
            )

        def bound_device_table(conn: Connection) -> None:
            name = devices.table_name(robot)
            if db_history.table_states(conn, [name]):
                raise ConflictError(
                    f"the store keeps table {name!r} unbound (from a file that did not list "
                    f"robot {robot!r}); re-import that file with the robot to edit its devices"
                )

        what = f"device add {device.type} to {robot}"
        return self._robot_edit(
            robot, edit.compose(*steps), what, actor, message, expect, check=bound_device_table
        )

    def remove_device(
        self,
        robot: str,
        device_id: int,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """Remove logical device ``device_id`` from ``robot``'s device table."""
        from rpdstore import edit

        what = f"device remove {device_id} from {robot}"
        return self._robot_edit(robot, edit.remove_device(device_id), what, actor, message, expect)
