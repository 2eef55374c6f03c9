"""The write methods: edits, bulk edits and reverts, as on Store, each one changeset.

A write sends the token as ``Authorization: Bearer`` and its ``expect=`` as
``If-Match``: a write checked against one robot's revision goes to that
robot's own route with ``"cN"``; a bulk edit (``POST /edits``) or a revert is
checked against the store's ``"rN"``; ``*`` writes whatever the revision (a
new robot goes unguarded).  A 412 whose revisions can be read is a
:class:`~rpdstore.errors.StaleError`, as the store raises.  A write is sent
once, never again after a connection error.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from glob import has_magic
from typing import TYPE_CHECKING, Any

from rpdstore.client.reads import ReadMethods
from rpdstore.client.transport import API
from rpdstore.errors import EditError, StaleError, UsageError
from rpdstore.store_edits import Edited
from rpdstore.urlnames import quote_name

if TYPE_CHECKING:
    from rpdstore.db.timeline import Expect
    from rpdstore.edit import NewDevice
    from rpdstore.history import Reverted

__all__ = ["WriteMethods"]


def _revision_of(etag: str | None) -> int | None:
    """N of an rpdstore ETag ``"cN"``/``"rN"`` (a 412's current revision), else None."""
    body = (etag or "").removeprefix("W/").strip('"')
    return int(body[1:]) if body[1:].isascii() and body[1:].isdigit() else None


class WriteMethods(ReadMethods):
    """The store's edits over HTTP (:class:`RemoteStore`)."""

    # -- edits, as on Store ----------------------------------------------------------------

    def _write(
        self,
        method: str,
        path: str,
        body: Mapping[str, Any] | None,
        if_match: str | None,
        guarded: str | None,
        actor: str | None,
    ) -> Edited:
        """One write; ``guarded``: the robot whose revision ``if_match`` names (412's robot)."""
        headers: dict[str, str] = {}
        if self.token is not None:
            headers["Authorization"] = f"Bearer {self.token}"
        if if_match is not None:
            headers["If-Match"] = if_match
        who = actor if actor is not None else self.actor
        if who is not None:
            if not who.isascii():
                raise UsageError(f"actor {who!r}: only ASCII travels in an HTTP header")
            headers["X-Rpdstore-Actor"] = who
        url = f"{API}{path}"
        r = self._send(method, url, headers=headers, body=body)
        if r.status_code in (200, 201):
            done = self._json(r, url)
            return Edited(done["changeset"], tuple(done["robots"]))
        if r.status_code == 412 and if_match is not None:
            # The ETag of a 412 is the revision now: the robot's "cN", the store's "rN".
            expected, current = _revision_of(if_match), _revision_of(r.headers.get("etag"))
            if expected is not None and current is not None:
                raise StaleError(guarded, expected, current)
        raise self._error(r.status_code, self._message(r), url, EditError)

    @staticmethod
    def _robot_tag(robot: str, expect: Expect | int | None) -> str:
        """``If-Match`` for a write to ``robot``: its revision ``"cN"``, or ``*``."""
        if expect is None:
            return "*"
        if isinstance(expect, int):
            return f'"c{expect}"'
        if expect.store is None and list(expect.robots) == [robot]:
            return f'"c{expect.robots[robot]}"'
        raise UsageError(
            f"a write to robot {robot!r} over HTTP is checked against that robot's revision "
            f"alone: pass expect={robot!r}'s revision (robot_revision)"
        )

    def _edit(
        self,
        op: str,
        fields: dict[str, Any],
        route: tuple[str, str, dict[str, Any] | None] | None,
        robots: Sequence[str],
        all_robots: bool,
        with_module: str | None,
        actor: str | None,
        message: str | None,
        expect: Expect | int | None,
        *,
        robot_only: bool = False,
    ) -> Edited:
        """A bulk edit as ``POST /edits`` (the store's answer, globs and all), or, checked
        against one robot's revision, that robot's own ``route`` (method, path, body)."""
        if expect is not None and not isinstance(expect, int) and expect.parts:  # not dropped
            raise UsageError("over HTTP, an edit is checked against revisions, not Expect.parts")
        by_robot = isinstance(expect, int) or (expect is not None and bool(expect.robots))
        if not by_robot and not robot_only:
            stored = None if expect is None or isinstance(expect, int) else expect.store
            body = {"op": op, **fields, "robots": list(robots), "all": all_robots}
            body.update(with_module=with_module, message=message)
            tag = "*" if stored is None else f'"r{stored}"'
            return self._write("POST", "/edits", body, tag, None, actor)
        one = robots[0] if len(robots) == 1 and not all_robots else None
        if one is None or has_magic(one) or route is None or with_module is not None or message:
            raise UsageError(
                "over HTTP, this edit goes to one robot named exactly (no glob, with_module "
                "or message); a bulk edit is checked against the store's revision, Expect(store=N)"
            )
        method, path, own = route
        tag, one = self._robot_tag(one, expect), self._as_stored(one)
        return self._write(method, f"/robots/{quote_name(one)}{path}", own, tag, one, actor)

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
        expect: Expect | int | None = None,
    ) -> Edited:
        """Set a global parameter on the robots named (globs allowed) or all.

        ``expect``: ``Expect(store=N)``, or one robot's revision (``Expect({robot: N})``
        or N itself) for a write to that robot only; None writes whatever the revision.
        """
        route = ("PUT", f"/params/{quote_name(name)}", {"value": value})
        return self._edit(
            "set_param", {"name": name, "value": value}, route,
            robots, all_robots, with_module, actor, message, expect,
        )  # fmt: skip

    def unset_param(
        self,
        name: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        route = ("DELETE", f"/params/{quote_name(name)}", None)
        return self._edit(
            "unset_param", {"name": name}, route,
            robots, all_robots, with_module, actor, message, expect,
        )  # fmt: skip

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
        expect: Expect | int | None = None,
    ) -> Edited:
        """Set (or add) the settings table MODULE:ALIAS's text on the robots named."""
        body = {"config": config, "allow_named_alias": allow_named_alias}
        route = ("PUT", f"/settings/{quote_name(module)}/{quote_name(alias)}", body)
        return self._edit(
            "set_settings", {"module": module, "alias": alias, "config": config}, route,
            robots, all_robots, with_module, actor, message, expect,
            robot_only=allow_named_alias,  # the bulk edit takes no allow_named_alias
        )  # fmt: skip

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
        expect: Expect | int | None = None,
    ) -> Edited:
        route = ("DELETE", f"/settings/{quote_name(module)}/{quote_name(alias)}", None)
        return self._edit(
            "remove_settings", {"module": module, "alias": alias}, route,
            robots, all_robots, with_module, actor, message, expect,
        )  # fmt: skip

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
        expect: Expect | int | None = None,
    ) -> Edited:
        """Set one key in the text of MODULE:ALIAS (ALIAS may be a glob) on robots having it."""
        fields = {"module": module, "alias": alias, "key": key, "value": value, "section": section}
        # The robot's own route takes the alias exactly: only an alias that is no glob.
        body = {"key": key, "value": value, "section": section}
        path = f"/settings/{quote_name(module)}/{quote_name(alias)}"
        route = None if has_magic(alias) else ("PATCH", path, body)
        return self._edit(
            "set_key", fields, route, robots, all_robots, None, actor, message, expect
        )

    def _one_robot(
        self,
        robot: str,
        method: str,
        path: str,
        body: Mapping[str, Any] | None,
        actor: str | None,
        message: str | None,
        expect: Expect | int | None,
    ) -> Edited:
        if message:
            raise UsageError("the write API records its own message for this edit")
        tag, robot = self._robot_tag(robot, expect), self._as_stored(robot)
        return self._write(method, f"/robots/{quote_name(robot)}{path}", body, tag, robot, actor)

    def add_device(
        self,
        robot: str,
        device: NewDevice,
        *,
        settings: tuple[str, str, str] | None = None,
        allow_named_alias: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        """Add a logical device to ``robot``, with its module's settings if given: one changeset."""
        from dataclasses import asdict

        if allow_named_alias:
            raise UsageError("the write API adds a device's settings under a numeric alias only")
        body: dict[str, Any] = asdict(device)
        if settings is not None:
            body["settings"] = dict(zip(("module", "alias", "config"), settings, strict=True))
        return self._one_robot(robot, "POST", "/devices", body, actor, message, expect)

    def remove_device(
        self,
        robot: str,
        device_id: int,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        path = f"/devices/{int(device_id)}"
        return self._one_robot(robot, "DELETE", path, None, actor, message, expect)

    def rename_robot(
        self,
        old: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        return self._one_robot(old, "POST", "/rename", {"name": new}, actor, message, expect)

    def remove_robots(
        self,
        robots: Sequence[str],
        *,
        all_robots: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        """Remove one robot (the write API removes one at a time, named exactly)."""
        if all_robots or len(robots) != 1 or has_magic(robots[0]):
            raise UsageError("the write API removes one robot at a time, named without globs")
        return self._one_robot(robots[0], "DELETE", "", None, actor, message, expect)

    def add_robot(
        self,
        name: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """A new robot with no parameters or settings."""
        return self._new_robot({"name": name}, actor, message, expect)

    def copy_robot(
        self,
        source: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        return self._new_robot({"name": new, "copy_of": source}, actor, message, expect)

    def _new_robot(
        self, body: dict[str, Any], actor: str | None, message: str | None, expect: Expect | None
    ) -> Edited:
        if message or expect is not None:
            raise UsageError("the write API adds a robot unguarded, with its own message")
        return self._write("POST", "/robots", body, None, None, actor)

    def revert(
        self,
        changeset: int,
        *,
        force: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Reverted:
        """Undo ``changeset`` as a new changeset (refused if later ones touched the same rows)."""
        from rpdstore.history import Reverted

        if expect is not None and (expect.robots or expect.store is None):
            raise UsageError("a revert over HTTP is checked against the store's revision only")
        tag = "*" if expect is None else f'"r{expect.store}"'
        path = f"/changesets/{int(changeset)}/revert"
        done = self._write("POST", path, {"force": force, "message": message}, tag, None, actor)
        return Reverted(done.changeset, int(changeset), done.robots)
