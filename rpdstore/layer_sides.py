"""The ``profile:NAME`` side of ``rpdstore diff``: what a robot's profiles alone give it.

Compared with ``store:ROBOT``, the side is the robot as its chain of profiles merges
*up to and including* NAME, without the robot's own layer (and without any more
specific profile): so ``diff store:Scout2 profile:model/PatrolBot`` shows exactly
what Scout2 and the profiles above model/PatrolBot set over it.  The robot's
opaque tables travel with both sides (profiles hold none), so only parameters
and settings tables differ.  A robot that does not inherit NAME, and a side
compared with anything else, get NAME's layer alone.  A lone profile side is one
robot named after the profile; two profile sides are one robot (the first's
name), so ``diff profile:A profile:B`` reads as one robot changed.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from sqlalchemy import Connection

from rpdstore import layers
from rpdstore.db import layering
from rpdstore.db.load import load_fleet, robot_id
from rpdstore.errors import EditError
from rpdstore.model import Fleet, Robot

PREFIX = "profile:"


def is_profile_side(spec: str) -> bool:
    """``profile:NAME`` that names no file (a file that exists wins, as for ``store``)."""
    return spec.startswith(PREFIX) and len(spec) > len(PREFIX) and not Path(spec).is_file()


def profile_side(conn: Connection, spec: str, other: str, first: str) -> tuple[str, Fleet]:
    """(label, fleet) for the side ``spec`` (``profile:NAME``) compared with ``other``;
    ``first`` is the diff's first side (two profile sides share its name)."""
    name = spec[len(PREFIX) :]
    layering.profile_id(conn, name)  # NotFoundError naming the profiles there are
    if other.startswith("store:") and len(other) > len("store:"):
        return spec, _robot_up_to(conn, other[len("store:") :], name)
    robot = first[len(PREFIX) :] if is_profile_side(other) and is_profile_side(first) else name
    layer = layering.read_profiles(conn, [name])[name]
    return spec, Fleet((_merged(robot, [layer], "utf-8"),))


def _robot_up_to(conn: Connection, robot: str, name: str) -> Fleet:
    robot_id(conn, robot)  # NotFoundError naming the robots there are
    stored = load_fleet(conn, [robot])
    me = stored.robots[0]
    x = layering.layerings(conn, [robot]).get(robot)
    chain = list(x.profiles) if x is not None else []
    upto = chain[: chain.index(name) + 1] if name in chain else [name]
    profiles = layering.read_profiles(conn, upto)
    merged = _merged(robot, [profiles[p] for p in upto], me.encoding)
    return replace(stored, robots=(merged,), selected=None)


def _merged(robot: str, chain: list[layers.Layer], encoding: str) -> Robot:
    try:
        return layers.merge(robot, chain, encoding)
    except EditError as e:
        raise EditError(f"robot {robot!r}: {e}") from None
