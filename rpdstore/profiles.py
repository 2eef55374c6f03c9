"""Profiles: edits of shared layers, materialised into every robot that inherits them.

Each function runs inside the caller's write transaction with its
:class:`~rpdstore.db.history.Recorder`: the profile's before image (scope
"profile"), each robot's layering that changes (scope "layers") and each robot
whose effective RPD changes (scope "robot") are recorded, so the edit is one
changeset that ``revert`` undoes whole.  The effective RPD is written to the
existing tables in the same transaction, so every reader, report and export
sees it at once and legacy files stay flat (``rpdstore.layers`` has the rules).
"""

from __future__ import annotations

import unicodedata
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Final

from sqlalchemy import Connection

from rpdstore import ini, layers, profile_extract
from rpdstore.db import history as h
from rpdstore.db import layered_writes, layering
from rpdstore.db.load import load_fleet, robot_id, robot_ids
from rpdstore.errors import ConflictError, NotFoundError, UsageError
from rpdstore.layers import KeySetting, Layer
from rpdstore.model import GlobalParam, ModuleSettings, Robot

MAX_NAME: Final = 200


@dataclass(frozen=True, slots=True)
class Materialised:
    """What a profile edit did: the robots inheriting it, and those whose RPD changed
    (with it before and after)."""

    profile: str
    users: int
    changed: tuple[tuple[Robot, Robot], ...]

    @property
    def robots(self) -> tuple[str, ...]:
        return tuple(after.name for _before, after in self.changed)


def check_name(name: str) -> str:
    """A profile name as given, or UsageError: one line of printable text, at most 200."""
    if not name.strip():
        raise UsageError("a profile name cannot be empty")
    if len(name) > MAX_NAME:
        raise UsageError(f"profile name {name[:40]!r}… is over {MAX_NAME} characters")
    for part in ("/params/", "/settings/"):
        if part in f"/{name}/":
            raise UsageError(
                f"profile name {name!r} holds {part!r}, which the HTTP API's routes read "
                "as an edit of a profile's parameters or settings"
            )
    bad = next((c for c in name if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp")), None)
    if bad is not None:
        raise UsageError(f"profile name {name!r} holds the control character U+{ord(bad):04X}")
    return name


# -- profiles ------------------------------------------------------------------------------


def create(conn: Connection, name: str, rec: h.Recorder) -> None:
    check_name(name)
    if layering.profile_ids(conn, [name]):
        raise ConflictError(f"profile {name!r} exists already")
    rec.profiles(conn, [name])
    layering.write_profile(conn, layering.create_profile(conn, name), Layer(name))


def remove(conn: Connection, name: str, rec: h.Recorder) -> None:
    pid = layering.profile_id(conn, name)
    using = layering.users(conn, pid)
    if using:
        shown = ", ".join(using[:5]) + (f" and {len(using) - 5} more" if len(using) > 5 else "")
        raise ConflictError(
            f"profile {name!r} is inherited by {len(using)} robot"
            f"{'s' if len(using) != 1 else ''} ({shown}); remove it from them first "
            f"('rpdstore robot profiles ROBOT --remove {name}')"
        )
    rec.profiles(conn, [name])
    layering.delete_profile(conn, pid)


def edit_profile(
    conn: Connection, name: str, change: Callable[[Layer], Layer], rec: h.Recorder
) -> Materialised:
    """Change profile ``name``'s layer and materialise every robot inheriting it."""
    pid = layering.profile_id(conn, name)
    old = layering.read_profiles(conn, [name])[name]
    new = change(old)
    if new == old:
        return Materialised(name, len(layering.users(conn, pid)), ())
    rec.profiles(conn, [name])
    layering.write_profile(conn, pid, new)
    return materialise(conn, name, layering.users(conn, pid), rec)


def materialise(
    conn: Connection, profile: str, robots: Sequence[str], rec: h.Recorder
) -> Materialised:
    """Write the effective RPD of each of ``robots`` from its layers as they now are."""
    users, changed = layered_writes.rematerialise(conn, robots, rec)
    return Materialised(profile, users, tuple(changed))


def set_param(
    conn: Connection, profile: str, name: str, value: str, rec: h.Recorder
) -> Materialised:
    def change(layer: Layer) -> Layer:
        params = list(layer.params)
        at = next((i for i, p in enumerate(params) if ini.fold(p.name) == ini.fold(name)), None)
        if at is None:
            params.append(GlobalParam(name, value))
        else:
            params[at] = GlobalParam(name, value)
        return replace(layer, params=tuple(params))

    return edit_profile(conn, profile, change, rec)


def unset_param(conn: Connection, profile: str, name: str, rec: h.Recorder) -> Materialised:
    def change(layer: Layer) -> Layer:
        kept = tuple(p for p in layer.params if ini.fold(p.name) != ini.fold(name))
        if len(kept) == len(layer.params):
            raise NotFoundError(f"profile {profile!r} sets no parameter {name!r}")
        return replace(layer, params=kept)

    return edit_profile(conn, profile, change, rec)


def set_table(
    conn: Connection, profile: str, module: str, alias: str, text: str, rec: h.Recorder
) -> Materialised:
    def change(layer: Layer) -> Layer:
        others = [s for s in layer.tables if (s.module, s.alias) != (module, alias)]
        mine = ModuleSettings(module, alias, text)
        at = next(
            (i for i, s in enumerate(layer.tables) if (s.module, s.alias) == (module, alias)), None
        )
        tables = (
            [*others, mine] if at is None else [*layer.tables[:at], mine, *layer.tables[at + 1 :]]
        )
        return replace(layer, tables=tuple(tables))

    return edit_profile(conn, profile, change, rec)


def remove_table(
    conn: Connection, profile: str, module: str, alias: str, rec: h.Recorder
) -> Materialised:
    def change(layer: Layer) -> Layer:
        kept = tuple(s for s in layer.tables if (s.module, s.alias) != (module, alias))
        if len(kept) == len(layer.tables):
            raise NotFoundError(f"profile {profile!r} holds no table {module}:{alias}")
        return replace(layer, tables=kept)

    return edit_profile(conn, profile, change, rec)


def _same_key(k: KeySetting, module: str, alias: str, key: str, section: str | None) -> bool:
    return (
        (k.module, k.alias) == (module, alias)
        and ini.fold(k.key.strip(" \t")) == ini.fold(key.strip(" \t"))
        and ini.fold((k.section or "").strip(" \t")) == ini.fold((section or "").strip(" \t"))
    )


def set_key(
    conn: Connection,
    profile: str,
    module: str,
    alias: str,
    key: str,
    value: str,
    section: str | None,
    rec: h.Recorder,
) -> Materialised:
    def change(layer: Layer) -> Layer:
        mine = KeySetting(module, alias, section, key, value)
        layers.set_key("", mine)  # the same refusals as settings set-key (a newline, "=")
        keys = [k for k in layer.keys if not _same_key(k, module, alias, key, section)]
        return replace(layer, keys=(*keys, mine))

    return edit_profile(conn, profile, change, rec)


def unset_key(
    conn: Connection,
    profile: str,
    module: str,
    alias: str,
    key: str,
    section: str | None,
    rec: h.Recorder,
) -> Materialised:
    def change(layer: Layer) -> Layer:
        kept = tuple(k for k in layer.keys if not _same_key(k, module, alias, key, section))
        if len(kept) == len(layer.keys):
            where = f"[{section}] " if section else ""
            raise NotFoundError(f"profile {profile!r} sets no key {module}:{alias} {where}{key}")
        return replace(layer, keys=kept)

    return edit_profile(conn, profile, change, rec)


# -- robots --------------------------------------------------------------------------------


def robot_profiles(conn: Connection, robot: str) -> tuple[str, ...]:
    robot_id(conn, robot)
    x = layering.layerings(conn, [robot]).get(robot)
    return () if x is None else x.profiles


def set_robot_profiles(
    conn: Connection, robot: str, chain: Sequence[str], rec: h.Recorder, *, adopt: bool = False
) -> Materialised:
    """Make ``robot`` inherit ``chain`` (least specific first; empty: flat again).

    The robot's own values keep priority: its own layer is factored over the new
    chain, so what it shares with a profile follows that profile from then on.
    An added profile brings what the robot lacks (a parameter, a table, a key);
    a removed profile's values that the robot reads stay, as its own.  With
    ``adopt``, the values the added profiles define are taken from them instead
    (the robot's own ones are dropped).
    """
    rid = robot_id(conn, robot)
    if len(set(chain)) != len(chain):
        raise UsageError(f"a profile is named twice in {list(chain)}")
    profiles = layering.read_profiles(conn, chain)
    missing = [p for p in chain if p not in profiles]
    if missing:
        layering.profile_id(conn, missing[0])  # NotFoundError naming the profiles there are
    old = layering.layerings(conn, [robot]).get(robot)
    if tuple(chain) == (() if old is None else old.profiles):
        return Materialised(robot, 1, ())
    state = h.robot_states(conn, [robot])[robot]
    inherited = [profiles[p] for p in chain]
    rec.layerings(conn, [robot])
    if not chain:
        layering.write_layering(conn, rid, None)  # flat: the effective RPD is all its own
        return Materialised(robot, 1, ())
    own = layers.factor(state.robot, inherited)
    added = [profiles[p] for p in chain if old is None or p not in old.profiles]
    if added:
        own = _inherit_missing(own, added)
    if adopt:
        own = _without(own, added)
    layering.write_layering(conn, rid, layering.Layering(tuple(chain), own))
    return materialise(conn, robot, [robot], rec)


def copy_layering(conn: Connection, source: str, new: str, rec: h.Recorder) -> None:
    """A copy of a layered robot inherits what its source does: the same profiles, the
    source's own values as its own (``new`` must exist already, as the source's copy)."""
    x = layering.layerings(conn, [source]).get(source)
    if x is not None:
        own = replace(x.own, name=layers.robot_layer_name(new))
        layered_writes.put_layerings(conn, {new: layering.Layering(x.profiles, own)}, rec)


def reset_to_profile(
    conn: Connection,
    robot: str,
    rec: h.Recorder,
    *,
    param: str | None = None,
    table: tuple[str, str] | None = None,
) -> Materialised:
    """Drop ``robot``'s own value of parameter ``param`` or of settings table ``table``
    (its whole text, its key settings, its removal), so what its profiles set shows.

    UsageError when the robot inherits no profile, when no profile sets the value
    (resetting would remove it: that is a removal, say so), or when the robot has
    no own value of it (nothing to reset).
    """
    if (param is None) == (table is None):
        raise UsageError("reset a parameter or a settings table, one of them")
    rid = robot_id(conn, robot)
    x = layering.layerings(conn, [robot]).get(robot)
    if x is None:
        raise UsageError(f"robot {robot!r} inherits no profile: there is nothing to reset to")
    inherited = list(layering.read_profiles(conn, x.profiles).values())
    own = x.own
    if param is not None:
        want = ini.fold(param)
        if not any(ini.fold(p.name) == want for d in inherited for p in d.params):
            raise UsageError(
                f"no profile of robot {robot!r} sets parameter {param!r}: remove it instead"
            )
        new = replace(
            own,
            params=tuple(p for p in own.params if ini.fold(p.name) != want),
            unset_params=tuple(n for n in own.unset_params if ini.fold(n) != want),
        )
        what = f"parameter {param!r}"
    else:
        assert table is not None
        # Key settings alone make no table (layers.merge_tables): resetting to them
        # would remove the robot's table.
        if not any((s.module, s.alias) == table for d in inherited for s in d.tables):
            raise UsageError(
                f"no profile of robot {robot!r} sets table {table[0]}:{table[1]}: remove it instead"
            )
        new = replace(
            own,
            tables=tuple(s for s in own.tables if (s.module, s.alias) != table),
            keys=tuple(k for k in own.keys if (k.module, k.alias) != table),
            unset_tables=tuple(t for t in own.unset_tables if t != table),
        )
        what = f"table {table[0]}:{table[1]}"
    if new == own:
        raise UsageError(f"robot {robot!r} has no own value of {what}: it shows its profile's")
    rec.layerings(conn, [robot])
    layering.write_layering(conn, rid, layering.Layering(x.profiles, new))
    return materialise(conn, robot, [robot], rec)


def _inherit_missing(own: Layer, added: Sequence[Layer]) -> Layer:
    """``own`` without the removals that only hide what ``added`` brings: a robot that
    lacks a parameter or table an added profile defines gets it."""
    names = {ini.fold(p.name) for d in added for p in d.params}
    tables = {(s.module, s.alias) for d in added for s in d.tables}
    tables |= {(k.module, k.alias) for d in added for k in d.keys}
    return replace(
        own,
        unset_params=tuple(n for n in own.unset_params if ini.fold(n) not in names),
        unset_tables=tuple(t for t in own.unset_tables if t not in tables),
    )


def _without(own: Layer, defined: Sequence[Layer]) -> Layer:
    """``own`` without what any of ``defined`` sets (those values come from them)."""
    names = {ini.fold(p.name) for d in defined for p in d.params}
    tables = {(s.module, s.alias) for d in defined for s in d.tables}
    keys = {(k.module, k.alias, ini.fold(k.key)) for d in defined for k in d.keys}
    return replace(
        own,
        params=tuple(p for p in own.params if ini.fold(p.name) not in names),
        unset_params=tuple(n for n in own.unset_params if ini.fold(n) not in names),
        tables=tuple(s for s in own.tables if (s.module, s.alias) not in tables),
        unset_tables=tuple(t for t in own.unset_tables if t not in tables),
        keys=tuple(
            k
            for k in own.keys
            if (k.module, k.alias, ini.fold(k.key)) not in keys
            and (k.module, k.alias) not in tables
        ),
    )


def chain_with(
    chain: Sequence[str], add: str | None, before: str | None, remove: str | None
) -> tuple[str, ...]:
    """``chain`` with ``add`` appended (most specific) or put before ``before``, and
    ``remove`` taken out (UsageError: not in it)."""
    out = list(chain)
    if remove is not None:
        if remove not in out:
            raise UsageError(
                f"the robot does not inherit profile {remove!r} (it has {out or 'none'})"
            )
        out.remove(remove)
    if add is not None:
        if add in out:
            raise UsageError(f"the robot inherits profile {add!r} already")
        if before is None:
            out.append(add)
        elif before not in out:
            raise UsageError(
                f"--before {before!r}: the robot does not inherit it (it has {out or 'none'})"
            )
        else:
            out.insert(out.index(before), add)
    return tuple(out)


# -- reading -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ProfileInfo:
    name: str
    layer: Layer
    robots: tuple[str, ...]


def show(conn: Connection, name: str) -> ProfileInfo:
    pid = layering.profile_id(conn, name)
    return ProfileInfo(
        name, layering.read_profiles(conn, [name])[name], tuple(layering.users(conn, pid))
    )


def listing(conn: Connection) -> list[tuple[str, Layer, int]]:
    counts = layering.use_counts(conn)
    return [(n, layer, counts.get(n, 0)) for n, layer in layering.read_profiles(conn).items()]


def layers_of(conn: Connection, robot: str) -> list[Layer]:
    """``robot``'s layers, least specific first: its profiles, then its own values (a
    flat robot: one layer, the whole RPD)."""
    robot_id(conn, robot)
    x = layering.layerings(conn, [robot]).get(robot)
    if x is None:
        r = load_fleet(conn, [robot]).robots[0]
        return [Layer(layers.robot_layer_name(robot), r.params, r.settings)]
    profiles = layering.read_profiles(conn, x.profiles)
    return [*(profiles[p] for p in x.profiles), x.own]


def robot_layers(conn: Connection, robot: str) -> list[Layer]:
    """``robot``'s layers as :func:`layers_of` has them, or none when it inherits no
    profile (one query then, not a flat robot's whole RPD)."""
    if not layering.chain_of(conn, robot):
        return []
    x = layering.layerings(conn, [robot])[robot]
    profiles = layering.read_profiles(conn, x.profiles)
    return [*(profiles[p] for p in x.profiles), x.own]


def explain(
    conn: Connection,
    robot: str,
    *,
    param: str | None = None,
    module: str | None = None,
    alias: str | None = None,
    key: str | None = None,
    section: str | None = None,
) -> layers.Explanation:
    """Where ``robot``'s parameter ``param``, or key ``key`` of ``module:alias``, comes from."""
    chain = layers_of(conn, robot)
    if param is not None:
        return layers.explain_param(chain, param)
    if module is None or alias is None or key is None:
        raise UsageError("explain a parameter (--param NAME) or a key (MODULE ALIAS KEY)")
    return layers.explain_key(chain, module, alias, key, section)


# -- factoring a fleet -------------------------------------------------------------------------


def extract(
    conn: Connection, by: str, min_share: float, rec: h.Recorder
) -> profile_extract.Extraction:
    """Factor the store's robots into profiles by parameter ``by`` (``rpdstore.profile_extract``)
    and store them: new profiles, each robot's new profile list and own layer.  No robot's
    effective RPD changes, so none is written again (and every export stays the same)."""
    fleet = load_fleet(conn)
    lay = layering.layerings(conn)
    profiles = layering.read_profiles(conn)
    robots = [
        profile_extract.Layered(r, lay[r.name].profiles, lay[r.name].own)
        if r.name in lay
        else profile_extract.Layered(
            r, (), Layer(layers.robot_layer_name(r.name), r.params, r.settings)
        )
        for r in fleet.robots
    ]
    done = profile_extract.extract(robots, profiles, by, min_share)
    if done.profiles:
        layered_writes.put_profiles(conn, done.profiles, rec)
        rec.layerings(conn, list(done.robots), known=lay)  # lay: every robot's
        layering.write_layerings(
            conn,
            robot_ids(conn, list(done.robots)),
            {n: layering.Layering(x.profiles, x.own) for n, x in done.robots.items()},
        )
    return done
