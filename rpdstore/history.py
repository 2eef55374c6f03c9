"""History as users see it: what a changeset did, reverting it, the store in the past.

The rows are ``rpdstore.db.history``'s; this module turns them into diffs and
merges (a revert is a three-way merge: base the state after the changeset,
ours the current state, theirs the state before it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

from sqlalchemy import Connection

from rpdstore.db import history as h
from rpdstore.db import timeline
from rpdstore.diff import FleetDiff, diff_fleets
from rpdstore.errors import ConflictError
from rpdstore.merge import (
    Conflict,
    Prefer,
    merge_robot,
    merge_selection,
    merge_table,
    merge_whole,
)
from rpdstore.model import Fleet


@dataclass(frozen=True, slots=True)
class Shown:
    """``rpdstore show``: a changeset and what it changed (before -> after)."""

    info: timeline.ChangesetInfo
    diff: FleetDiff


def _fleets(
    states: dict[h.Key, h.State],
) -> tuple[dict[str, h.RobotState | None], dict[str, h.TableState | None], str | None]:
    robots = {
        k: cast(h.RobotState | None, s) for (scope, k), s in states.items() if scope == "robot"
    }
    tables = {
        k: cast(h.TableState | None, s) for (scope, k), s in states.items() if scope == "table"
    }
    selected = cast(str | None, states.get(h.SELECTION))
    return robots, tables, selected


def show(conn: Connection, cs: int, robots: Sequence[str] | None = None) -> Shown:
    """What ``cs`` changed; with ``robots``, only of those robots (and every table
    bound to no robot and the selection): a page of a changeset that touched thousands."""
    info = timeline.changeset(conn, cs)
    before = timeline.touched(conn, cs, robots)
    after = timeline.states_after(conn, cs, before)
    b, a = timeline.states_to_fleet(*_fleets(before)), timeline.states_to_fleet(*_fleets(after))
    return Shown(info, diff_fleets(b, a, f"before {cs}", f"after {cs}"))


def describe(conflicts: list[Conflict], sides: tuple[str, str, str]) -> list[str]:
    """One line per conflict: where, then the three values."""
    base, ours, theirs = sides
    out = []
    for c in conflicts:
        where = f"robot {c.robot!r} {c.item}" if c.robot is not None else c.item
        out.append(f"{where}: {base} {c.base!r}, {ours} {c.ours!r}, {theirs} {c.theirs!r}")
    return out


@dataclass(frozen=True, slots=True)
class Reverted:
    changeset: int | None  # the new changeset, None if there was nothing left to undo
    reverted: int
    robots: tuple[str, ...]
    plan: RevertPlan | None = field(default=None, compare=False)  # what it wrote


#: The later changesets a revert plan describes (it counts them all).
LATER_NAMED = 20


@dataclass(frozen=True, slots=True)
class RevertPlan:
    """What reverting a changeset would write, computed without writing (its preview).

    ``now`` and ``target`` hold the things the revert changes, as they are and as
    they would be; ``conflicts`` are the items later changesets changed as well,
    forced or not (a plain revert is refused over them; forced, what was there before
    the changeset wins), ``later`` those changesets.
    """

    info: timeline.ChangesetInfo
    force: bool
    revision: int  # the store's revision the plan was computed at
    now: dict[h.Key, h.State]
    target: dict[h.Key, h.State]
    conflicts: tuple[Conflict, ...]
    later: tuple[int, ...]
    later_info: tuple[timeline.ChangesetInfo, ...]  # the first LATER_NAMED of them

    def fleets(self) -> tuple[Fleet, Fleet]:
        """The things the revert changes: as they are now, and as it would leave them."""
        now = timeline.states_to_fleet(*_fleets(self.now))
        return now, timeline.states_to_fleet(*_fleets(self.target))

    def diff(self) -> FleetDiff:
        now, after = self.fleets()
        return diff_fleets(now, after, "now", f"after reverting {self.info.id}")


def plan_revert(conn: Connection, cs: int, *, force: bool) -> RevertPlan:
    """How undoing changeset ``cs`` would merge (base the state after ``cs``, ours the
    current state, theirs the state before it), with the conflicts a plain revert has."""
    info = timeline.changeset(conn, cs)
    before = timeline.touched(conn, cs)
    revision = timeline.latest(conn)
    now = timeline.states_after(conn, revision, before)
    after = timeline.states_after(conn, cs, before, now)  # the current rows read once
    target: dict[h.Key, h.State] = {}
    conflicts: list[Conflict] = []
    clashing: list[h.Key] = []
    for key in before:
        merged, clash = _merge(key, after[key], now[key], before[key], None)
        if clash:
            conflicts += clash
            clashing.append(key)
            if not force:
                continue
            merged, _settled = _merge(key, after[key], now[key], before[key], "theirs")
            if key[0] == "robot" and now[key] is None and after[key] is not None:
                continue  # removed since: forcing the changes of a robot gone must not revive it
        if merged != now[key]:
            target[key] = merged
    later = timeline.changed_after(conn, cs, clashing)
    return RevertPlan(
        info,
        force,
        revision,
        {k: now[k] for k in target},
        target,
        tuple(conflicts),
        later,
        tuple(reversed(timeline.changesets(conn, ids=later[:LATER_NAMED]))) if later else (),
    )


def _merge(
    key: h.Key, base: h.State, ours: h.State, theirs: h.State, prefer: Prefer
) -> tuple[h.State, list[Conflict]]:
    scope, name = key
    if scope == "robot":
        return merge_robot(
            name,
            cast(h.RobotState | None, base),
            cast(h.RobotState | None, ours),
            cast(h.RobotState | None, theirs),
            prefer,
        )
    if scope == "table":
        return merge_table(
            name,
            cast(h.TableState | None, base),
            cast(h.TableState | None, ours),
            cast(h.TableState | None, theirs),
            prefer,
        )
    if scope in ("profile", "layers"):
        what = f"profile {name!r}" if scope == "profile" else f"robot {name!r}'s profiles"
        return merge_whole(what, base, ours, theirs, prefer)
    return merge_selection(
        cast(str | None, base), cast(str | None, ours), cast(str | None, theirs), prefer
    )


def revert(
    conn: Connection, cs: int, *, force: bool, actor: str | None, message: str | None
) -> Reverted:
    """Undo changeset ``cs`` as a new changeset, inside the caller's write transaction.

    Items a later changeset changed as well are conflicts: refused with a
    ConflictError naming them, unless ``force`` (then ``cs``'s before wins).
    """
    plan = plan_revert(conn, cs, force=force)
    if plan.conflicts and not force:
        lines = describe(list(plan.conflicts), ("after it", "now", "before it"))
        more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
        raise ConflictError(
            f"changeset {cs} cannot be reverted: later changes touched the same rows: "
            f"{lines[0]}{more}; pass --force to revert it anyway"
        )
    rec = h.Recorder()
    h.put_state(conn, plan.target, rec)
    new = rec.commit(
        conn,
        command="revert",
        actor=actor,
        message=message or f"revert {cs}: {plan.info.message}",
        reverts=cs,
    )
    robots = tuple(k for scope, k in plan.target if scope == "robot")
    return Reverted(new, cs, robots, plan)
