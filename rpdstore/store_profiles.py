"""The profile methods of :class:`rpdstore.Store`: layered profiles (``rpdstore.profiles``).

Every profile edit is one changeset in one transaction: the profile and the
effective RPD of every robot inheriting it.  ``dry_run`` runs the same edit in
a transaction that is rolled back, and returns what it would have done.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

from rpdstore.store_edits import EditMethods

if TYPE_CHECKING:
    from sqlalchemy import Connection

    from rpdstore import layers, profile_extract
    from rpdstore.db import history as db_history
    from rpdstore.db.timeline import Expect
    from rpdstore.profiles import Materialised, ProfileInfo


T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class ProfileEdit:
    """A profile edit: its changeset (None: nothing written, or a dry run) and what it did."""

    changeset: int | None
    done: Materialised
    dry_run: bool = False

    #: For an edit of what a robot inherits: "robot Scout2 inherits model/PatrolBot".
    what: str = ""

    def __str__(self) -> str:
        d = self.done
        n = len(d.changed)
        verb = "would change" if self.dry_run else "changed"
        if self.dry_run:
            head = "dry run"
        else:
            head = "nothing to change" if self.changeset is None else f"changeset {self.changeset}"
        changed = f"{verb} {n} robot{'s' if n != 1 else ''}"
        if self.what:
            return f"{head}: {self.what}; {changed}"
        users = f"{d.users} robot{'s' if d.users != 1 else ''} inherit it"
        return f"{head}: {d.profile}: {users}; {changed}"


@dataclass(frozen=True, slots=True)
class Extracted:
    """``profile extract``: its changeset (None: a dry run, or nothing to factor)."""

    changeset: int | None
    extraction: profile_extract.Extraction
    dry_run: bool = False

    def lines(self) -> list[str]:
        x = self.extraction
        if self.dry_run:
            head = "dry run"
        else:
            head = "nothing to factor" if self.changeset is None else f"changeset {self.changeset}"
        out = [f"{head}: {len(x.profiles)} profiles, {len(x.robots)} robots inherit them"]
        for r in x.reports:
            out.append(
                f"  {r.name}: {r.robots} robots; their own params {r.params_before:,} -> "
                f"{r.params_after:,}, tables {r.tables_before:,} -> {r.tables_after:,}, "
                f"keys {r.keys_before:,} -> {r.keys_after:,}; the profile holds {r.params} "
                f"params, {r.tables} tables, {r.keys} keys"
            )
        out += [f"  skipped: {line}" for line in x.skipped]
        return out


class _DryRun(Exception):
    """Rolls a dry run's transaction back."""


class ProfileMethods(EditMethods):
    def _profile_edit(
        self,
        command: str,
        actor: str | None,
        message: str,
        run: Callable[[Connection, db_history.Recorder], Materialised],
        dry_run: bool,
        what: str = "",
    ) -> ProfileEdit:
        from rpdstore.db import engine as db_engine
        from rpdstore.db import history as db_history

        self.engine()  # an existing store
        done: list[Materialised] = []
        try:
            with db_engine.write_transaction(self.engine(write=True)) as conn:
                rec = db_history.Recorder()
                done.append(run(conn, rec))
                if dry_run:
                    raise _DryRun
                cs = rec.commit(conn, command=command, actor=actor, message=message)
        except _DryRun:
            return ProfileEdit(None, done[0], dry_run=True, what=what)
        return ProfileEdit(cs, done[0], what=what)

    def _read_profiles(self, read: Callable[[Connection], T]) -> T:
        from rpdstore.db import engine as db_engine

        with db_engine.read_connection(self.engine()) as conn:
            return read(conn)

    # -- profiles ------------------------------------------------------------------------

    def create_profile(
        self, name: str, *, actor: str | None = None, message: str | None = None
    ) -> ProfileEdit:
        from rpdstore import profiles
        from rpdstore.profiles import Materialised

        def run(conn: Connection, rec: db_history.Recorder) -> Materialised:
            profiles.create(conn, name, rec)
            return Materialised(name, 0, ())

        msg = message or f"profile create {name}"
        return self._profile_edit("edit", actor, msg, run, False, f"created profile {name}")

    def remove_profile(
        self, name: str, *, actor: str | None = None, message: str | None = None
    ) -> ProfileEdit:
        from rpdstore import profiles
        from rpdstore.profiles import Materialised

        def run(conn: Connection, rec: db_history.Recorder) -> Materialised:
            profiles.remove(conn, name, rec)
            return Materialised(name, 0, ())

        msg = message or f"profile remove {name}"
        return self._profile_edit("edit", actor, msg, run, False, f"removed profile {name}")

    def profile(self, name: str) -> ProfileInfo:
        from rpdstore import profiles

        return self._read_profiles(lambda conn: profiles.show(conn, name))

    def profiles(self) -> list[tuple[str, layers.Layer, int]]:
        """Every profile: (name, layer, robots inheriting it), by name."""
        from rpdstore import profiles

        return self._read_profiles(profiles.listing)

    def profile_set_param(
        self,
        profile: str,
        name: str,
        value: str,
        *,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> ProfileEdit:
        from rpdstore import profiles

        return self._profile_edit(
            "edit",
            actor,
            message or f"profile {profile}: param set {name}={value}",
            lambda conn, rec: profiles.set_param(conn, profile, name, value, rec),
            dry_run,
        )

    def profile_unset_param(
        self,
        profile: str,
        name: str,
        *,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> ProfileEdit:
        from rpdstore import profiles

        return self._profile_edit(
            "edit",
            actor,
            message or f"profile {profile}: param unset {name}",
            lambda conn, rec: profiles.unset_param(conn, profile, name, rec),
            dry_run,
        )

    def profile_set_settings(
        self,
        profile: str,
        module: str,
        alias: str,
        text: str,
        *,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> ProfileEdit:
        from rpdstore import profiles

        return self._profile_edit(
            "edit",
            actor,
            message or f"profile {profile}: settings set {module}:{alias}",
            lambda conn, rec: profiles.set_table(conn, profile, module, alias, text, rec),
            dry_run,
        )

    def profile_remove_settings(
        self,
        profile: str,
        module: str,
        alias: str,
        *,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> ProfileEdit:
        from rpdstore import profiles

        return self._profile_edit(
            "edit",
            actor,
            message or f"profile {profile}: settings remove {module}:{alias}",
            lambda conn, rec: profiles.remove_table(conn, profile, module, alias, rec),
            dry_run,
        )

    def profile_set_key(
        self,
        profile: str,
        module: str,
        alias: str,
        key: str,
        value: str,
        *,
        section: str | None = None,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> ProfileEdit:
        from rpdstore import profiles

        where = f"[{section}] " if section else ""
        return self._profile_edit(
            "edit",
            actor,
            message or f"profile {profile}: set-key {module}:{alias} {where}{key}={value}",
            lambda conn, rec: profiles.set_key(
                conn, profile, module, alias, key, value, section, rec
            ),
            dry_run,
        )

    def profile_unset_key(
        self,
        profile: str,
        module: str,
        alias: str,
        key: str,
        *,
        section: str | None = None,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> ProfileEdit:
        from rpdstore import profiles

        where = f"[{section}] " if section else ""
        return self._profile_edit(
            "edit",
            actor,
            message or f"profile {profile}: unset-key {module}:{alias} {where}{key}",
            lambda conn, rec: profiles.unset_key(conn, profile, module, alias, key, section, rec),
            dry_run,
        )

    # -- robots --------------------------------------------------------------------------

    def robot_profiles(self, robot: str) -> tuple[str, ...]:
        """The profiles ``robot`` inherits, least specific first (empty: none)."""
        from rpdstore import profiles

        return self._read_profiles(lambda conn: profiles.robot_profiles(conn, robot))

    def set_robot_profiles(
        self,
        robot: str,
        chain: Sequence[str],
        *,
        adopt: bool = False,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> ProfileEdit:
        """Make ``robot`` inherit ``chain``; its RPD stays as it is unless ``adopt``."""
        from rpdstore import profiles

        shown = ", ".join(chain) or "no profile"
        return self._profile_edit(
            "edit",
            actor,
            message or f"robot {robot} inherits {shown}",
            lambda conn, rec: profiles.set_robot_profiles(conn, robot, chain, rec, adopt=adopt),
            dry_run,
            f"robot {robot} inherits {shown}",
        )

    def robot_layers(self, robot: str) -> list[layers.Layer]:
        """``robot``'s layers, least specific first: its profiles, then its own values
        (none: it inherits no profile, its RPD is all its own)."""
        from rpdstore import profiles

        robot = self.queries.stored_robot(robot)
        return self._read_profiles(lambda conn: profiles.robot_layers(conn, robot))

    def reset_to_profile(
        self,
        robot: str,
        *,
        param: str | None = None,
        table: tuple[str, str] | None = None,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> ProfileEdit:
        """Drop ``robot``'s own value of ``param`` or of settings ``table`` (module, alias)
        so its profiles' shows: one changeset (``expect``: checked in its transaction)."""
        from rpdstore import profiles

        robot = self.queries.stored_robot(robot)
        shown = f"param {param}" if param is not None else ":".join(table or ("", ""))
        what = f"robot {robot}: {shown} reset to profile"

        def run(conn: Connection, rec: db_history.Recorder) -> Materialised:
            if expect is not None:
                expect.check(conn)
            return profiles.reset_to_profile(conn, robot, rec, param=param, table=table)

        return self._profile_edit("edit", actor, message or what, run, dry_run, what)

    def explain(
        self,
        robot: str,
        *,
        param: str | None = None,
        module: str | None = None,
        alias: str | None = None,
        key: str | None = None,
        section: str | None = None,
    ) -> layers.Explanation:
        """Where ``robot``'s value comes from: its layers, most specific first."""
        from rpdstore import profiles

        robot = self.queries.stored_robot(robot)
        return self._read_profiles(
            lambda conn: profiles.explain(
                conn, robot, param=param, module=module, alias=alias, key=key, section=section
            )
        )

    def extract_profiles(
        self,
        by: str,
        *,
        min_share: float = 0.8,
        dry_run: bool = False,
        actor: str | None = None,
        message: str | None = None,
    ) -> Extracted:
        """Factor the fleet into a profile per value of parameter ``by`` (``profile
        extract``): every robot's RPD, and every export, stays byte for byte the same."""
        from rpdstore import profiles
        from rpdstore.db import engine as db_engine
        from rpdstore.db import history as db_history

        self.engine()
        found: list[profile_extract.Extraction] = []
        try:
            with db_engine.write_transaction(self.engine(write=True)) as conn:
                rec = db_history.Recorder()
                found.append(profiles.extract(conn, by, min_share, rec))
                if dry_run:
                    raise _DryRun
                msg = message or f"profile extract --by {by} --min-share {min_share:g}"
                cs = rec.commit(conn, command="edit", actor=actor, message=msg)
        except _DryRun:
            return Extracted(None, found[0], dry_run=True)
        return Extracted(cs, found[0])
