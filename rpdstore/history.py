"""History as users see it: what a changeset did, reverting it, the store in the past.

The rows are ``rpdstore.db.history``'s; this module turns them into diffs and
merges (a revert is a three-way merge: base the state after the changeset,
ours the current state, theirs the state before it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

from sqlalchemy import Connection

from rpdstore.db import history as h
from rpdstore.db import timeline
from rpdstore.diff import FleetDiff, diff_fleets
from rpdstore.errors import ConflictError
from rpdstore.merge import Conflict, Prefer, merge_robot, merge_selection, merge_table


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


def revert(
    conn: Connection, cs: int, *, force: bool, actor: str | None, message: str | None
) -> Reverted:
    """Undo changeset ``cs`` as a new changeset, inside the caller's write transaction.

    Items a later changeset changed as well are conflicts: refused with a
    ConflictError naming them, unless ``force`` (then ``cs``'s before wins).
    """
    info = timeline.changeset(conn, cs)
    before = timeline.touched(conn, cs)
    after = timeline.states_after(conn, cs, before)
    now = timeline.states_after(conn, timeline.latest(conn), before)
    prefer: Prefer = "theirs" if force else None
    target: dict[h.Key, h.State] = {}
    conflicts: list[Conflict] = []
    for key in before:
        scope, name = key
        merged: h.State
        if scope == "robot":
            merged, clash = merge_robot(
                name,
                cast(h.RobotState | None, after[key]),
                cast(h.RobotState | None, now[key]),
                cast(h.RobotState | None, before[key]),
                prefer,
            )
        elif scope == "table":
            merged, clash = merge_table(
                name,
                cast(h.TableState | None, after[key]),
                cast(h.TableState | None, now[key]),
                cast(h.TableState | None, before[key]),
                prefer,
            )
        else:
            merged, clash = merge_selection(
                cast(str | None, after[key]),
                cast(str | None, now[key]),
                cast(str | None, before[key]),
                prefer,
            )
        if force and scope == "robot" and now[key] is None and after[key] is not None:
            continue  # removed since: forcing the changes of a robot gone must not revive it
        conflicts += clash
        if merged != now[key]:
            target[key] = merged
    if conflicts:
        lines = describe(conflicts, ("after it", "now", "before it"))
        more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
        raise ConflictError(
            f"changeset {cs} cannot be reverted: later changes touched the same rows: "
            f"{lines[0]}{more}; pass --force to revert it anyway"
        )
    rec = h.Recorder()
    h.put_state(conn, target, rec)
    new = rec.commit(
        conn,
        command="revert",
        actor=actor,
        message=message or f"revert {cs}: {info.message}",
        reverts=cs,
    )
    robots = tuple(k for scope, k in target if scope == "robot")
    return Reverted(new, cs, robots)
