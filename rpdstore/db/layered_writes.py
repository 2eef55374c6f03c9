"""Writes that keep layered robots what their layers merge to (issue 15).

Profiles and robots' layerings written from history states (a revert), a
layered robot's own layer factored again after its effective RPD was written
(:func:`reconcile`, called by ``history.put_robots``), and a layered robot kept
layered when an import replaces it.  Apart from ``history`` by concern: these
are the writes of ``rpdstore.db.layering``'s rows, over ``history``'s
recorder.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace

from sqlalchemy import Connection, select

from rpdstore.errors import ConflictError, EditError
from rpdstore.layers import Layer, factor, merge, same_rpd
from rpdstore.model import Robot

from . import layering
from .history import Recorder
from .load import load_fleet, robot_ids


def reconcile(conn: Connection, names: list[str], rec: Recorder) -> None:
    """Keep each layered robot of ``names`` what its layers merge to: a robot whose
    effective RPD was written (an edit, an import, a sync, a revert) gets its own
    layer factored again over its profiles, so the write is its own value and the
    profiles stay as they are (``rpdstore.layers.factor``)."""
    anyone = select(layering.robot_profile_t.c.robot_id).limit(1)
    if not names or conn.execute(anyone).first() is None:
        return  # no robot inherits a profile: nothing to keep
    layered = layering.layerings(conn, names)
    if not layered:
        return
    profiles = layering.read_profiles(conn, {p for x in layered.values() for p in x.profiles})
    effective = {r.name: r for r in load_fleet(conn, list(layered)).robots}
    again: dict[str, layering.Layering] = {}
    for name, x in layered.items():
        robot = effective[name]
        inherited = [profiles[p] for p in x.profiles]
        try:
            if same_rpd(merge(name, [*inherited, x.own], robot.encoding), robot):
                continue
        except EditError:
            pass  # a key of the old own layer no longer lands: factored again
        again[name] = layering.Layering(x.profiles, factor(robot, inherited))
    if again:
        rec.layerings(conn, list(again))  # as they were (read before the write below)
        layering.write_layerings(conn, robot_ids(conn, list(again)), again)


def layerings_before_replace(
    conn: Connection, names: list[str], rec: Recorder | None
) -> dict[str, layering.Layering]:
    """The layering of robots an import is about to delete and insert again (the delete
    cascades it away), recorded as it was: :func:`layer_replaced` puts it back."""
    if (
        not names
        or conn.execute(select(layering.robot_profile_t.c.robot_id).limit(1)).first() is None
    ):
        return {}
    kept = layering.layerings(conn, names)
    if kept and rec is not None:
        rec.layerings(conn, list(kept))
    return kept


def layer_replaced(
    conn: Connection,
    kept: Mapping[str, layering.Layering],
    ids: Mapping[str, int],
    rec: Recorder | None,
) -> str | None:
    """Give replaced robots their layering back (the profiles they inherit, their own
    layer), then factor their own layer again so the file's values are their own over
    the profiles; returns the note that says so (None: no layered robot replaced)."""
    if not kept:
        return None
    for name, x in kept.items():
        layering.write_layering(conn, ids[name], x)
    reconcile(conn, list(kept), rec if rec is not None else Recorder())
    if len(kept) == 1:
        ((name, x),) = kept.items()
        return (
            f"{name} keeps inheriting {', '.join(x.profiles)}: "
            "the file's values are its own over them"
        )
    return f"{len(kept)} replaced robots keep their profiles: the file's values are their own"


def put_profiles(conn: Connection, states: Mapping[str, Layer | None], rec: Recorder) -> None:
    """Make each named profile exactly ``states[name]`` (None: no such profile; it must
    then be unused).  Robots are not materialised here: their states are written too."""
    if not states:
        return
    rec.profiles(conn, states)
    ids = layering.profile_ids(conn, states)
    for name, layer in states.items():
        if layer is None:
            if name in ids:
                using = layering.users(conn, ids[name])
                if using:
                    raise ConflictError(
                        f"profile {name!r} cannot be removed: {len(using)} robot"
                        f"{'s' if len(using) != 1 else ''} inherit it ({', '.join(using[:5])}); "
                        f"remove it from them first ('rpdstore robot profiles ROBOT "
                        f"--remove {name}')"
                    )
                layering.delete_profile(conn, ids[name])
            continue
        pid = ids.get(name)
        if pid is None:
            pid = layering.create_profile(conn, name)
        layering.write_profile(conn, pid, layer)


def put_layerings(
    conn: Connection, states: Mapping[str, layering.Layering | None], rec: Recorder
) -> None:
    """Make each named robot inherit ``states[name]`` (None: flat); then its own layer
    is checked against the profiles as they now are (:func:`reconcile`)."""
    if not states:
        return
    rec.layerings(conn, states)
    ids = robot_ids(conn, list(states))
    here = [n for n in states if n in ids]
    layered = {n: x for n in here if (x := states[n]) is not None and x.profiles}
    flat = [n for n in here if n not in layered]
    for name in flat:
        layering.write_layering(conn, ids[name], None)
    layering.write_layerings(conn, ids, layered)
    reconcile(conn, here, rec)


def rematerialise(
    conn: Connection, robots: Sequence[str], rec: Recorder
) -> tuple[int, list[tuple[Robot, Robot]]]:
    """Write the effective RPD of each layered robot of ``robots`` from its layers as
    they now are; (how many are layered, (before, after) of each that changed)."""
    from . import history as h
    from . import settings_texts

    lay = layering.layerings(conn, robots)
    profiles = layering.read_profiles(conn, {p for x in lay.values() for p in x.profiles})
    now = h.robot_states(conn, list(lay))
    changed: list[tuple[Robot, Robot]] = []
    new: dict[str, h.RobotState] = {}
    texts: dict[str, tuple[h.RobotState, Robot]] = {}
    for name, x in lay.items():
        state = now[name]
        try:
            robot = merge(name, [*(profiles[p] for p in x.profiles), x.own], state.robot.encoding)
        except EditError as e:
            raise EditError(f"robot {name!r}: {e}") from None
        if not same_rpd(robot, state.robot):
            if settings_texts.texts_only(state.robot, robot):
                texts[name] = (state, robot)
            else:
                new[name] = replace(state, robot=robot)
            changed.append((state.robot, robot))
    settings_texts.put_texts(conn, texts, rec)  # the usual profile edit: a key, a text
    rec.robots_known({n: now[n] for n in new})
    h.put_robots(conn, new, rec, reconcile_layers=False)
    return len(lay), changed


def profiles_written(
    conn: Connection, names: Sequence[str], written: set[str], rec: Recorder
) -> None:
    """After profiles were written from history states (a revert): every robot that
    inherits one of them now, other than the robots ``written`` with them, gets its
    effective RPD from the profiles as they now are."""
    ids = layering.profile_ids(conn, names)
    users = {r for pid in ids.values() for r in layering.users(conn, pid)} - written
    if users:
        rematerialise(conn, sorted(users), rec)
