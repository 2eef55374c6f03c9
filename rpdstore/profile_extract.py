"""``profile extract --by PARAM``: factor what a fleet's robots share into profiles.

Robots are grouped by their effective value of one parameter (as getParam finds
it: the first of that name, ASCII case folded).  For each group of two robots or
more a new profile ``PARAM/VALUE`` takes, from the robots' *own* layers, what at
least ``min_share`` of them hold: parameters (exact name and value), whole
settings tables (exact text) and key settings.  The profile becomes each group
robot's most specific profile, and the robot's own layer is factored again
(:func:`rpdstore.layers.factor`) over its profiles, so it keeps only what
differs.  No robot's effective RPD changes: that is checked robot by robot, and
an extraction that would change one is a bug, never a result.

Beyond exact sharing (``keyed``, the default): a table that enough robots hold
in texts differing from its most common text only in key values goes to the
profile as that text, and those robots keep only their keys (``settings
set-key``'s rule, checked by :func:`rpdstore.layers.key_diff`); and a robot whose
settings already read a key setting's value, without its own layer touching that
key, counts as holding it.  So copies of a model's descriptor that differ in a
site's serial port give the model profile the table and the site profile the
port.

Parameters go to a profile only as a common *leading run* of what the robots
hold themselves: a profile's parameters come, in the merged list, before the
robot's own ones (``layers.merge_params`` appends what the layers before lack),
so a shared parameter that the robots list after one of their own cannot move
to a profile without each robot listing its whole parameter list again.  Nothing
here touches a database.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TypeVar

from rpdstore import ini
from rpdstore.errors import EditError, UsageError
from rpdstore.layers import (
    KeySetting,
    Layer,
    TableKey,
    factor,
    key_diff,
    merge_params,
    merge_tables,
    robot_layer_name,
    same_rpd,
)
from rpdstore.model import GlobalParam, ModuleSettings, Robot

T = TypeVar("T")

#: Longest profile name a parameter value may give (a name is shown on one line).
MAX_NAME = 200


@dataclass(frozen=True, slots=True)
class Layered:
    """A robot as layers: ``robot`` its effective RPD (what the store holds, which an
    extraction never changes), ``profiles`` the profiles it inherits, least specific
    first, and ``own`` its own layer."""

    robot: Robot
    profiles: tuple[str, ...]
    own: Layer

    @staticmethod
    def flat(robot: Robot) -> Layered:
        """A robot with no profiles: its own layer is all of it."""
        return Layered(robot, (), Layer(robot_layer_name(robot.name), robot.params, robot.settings))


@dataclass(frozen=True, slots=True)
class ProfileReport:
    """One new profile: how many robots inherit it, what their own layers held before
    and after (summed over those robots) and what the profile itself holds.  The
    ``unsets`` count the parameter names and tables the robots' layers remove from
    what they inherit (a robot lacking a table the profile gives removes it)."""

    name: str
    robots: int
    params_before: int
    params_after: int
    tables_before: int
    tables_after: int
    keys_before: int
    keys_after: int
    params: int
    tables: int
    keys: int
    unsets_before: int = 0
    unsets_after: int = 0

    def line(self) -> str:
        """``model/PatrolBot: 5012 robots; own tables 50120 -> 61, keys 0 -> 170, ...``"""
        return (
            f"{self.name}: {self.robots} robots, holds {self.params} params, "
            f"{self.tables} tables, {self.keys} keys; robots' own params "
            f"{self.params_before} -> {self.params_after}, tables {self.tables_before} -> "
            f"{self.tables_after}, keys {self.keys_before} -> {self.keys_after}, "
            f"removals {self.unsets_before} -> {self.unsets_after}"
        )


@dataclass(frozen=True, slots=True)
class Extraction:
    """The new profiles by name, every robot whose layering changed (its new profile
    list and own layer; ``robot`` unchanged), a report per new profile and one line
    per group not made into a profile (or robot left out of one), saying why."""

    profiles: dict[str, Layer]
    robots: dict[str, Layered]
    reports: tuple[ProfileReport, ...]
    skipped: tuple[str, ...]


def _control(text: str) -> bool:
    return any(c < " " or "\x7f" <= c <= "\x9f" for c in text)


def _check_by(by: str) -> None:
    """UsageError for a parameter name no profile name can start with."""
    if not by.strip() or _control(by) or len(by) > MAX_NAME:
        raise UsageError(
            f"--by {by!r}: a parameter name to extract by is 1 to {MAX_NAME} characters, "
            "none of them a line end or control character"
        )


def profile_name(by: str, value: str) -> str:
    """``by/value`` (``model/PatrolBot``); UsageError for a value no profile can be
    named after: empty, over ``MAX_NAME`` characters, or holding a line end or any
    other control character (a name is shown, and typed, on one line)."""
    _check_by(by)
    if not value.strip():
        raise UsageError(f"parameter {by!r} is empty: it cannot name a profile")
    if len(value) > MAX_NAME:
        raise UsageError(
            f"parameter {by!r} is {len(value)} characters long, over {MAX_NAME}: "
            "it cannot name a profile"
        )
    if _control(value):
        raise UsageError(
            f"parameter {by!r} = {value!r} holds a control character: it cannot name a profile"
        )
    return f"{by}/{value}"


def _value(robot: Robot, want: str) -> str | None:
    """getParam: the first parameter whose name is ``want``, ASCII case folded."""
    return next((p.value for p in robot.params if ini.fold(p.name) == want), None)


def _needed(min_share: float, n: int) -> int:
    # "at least min_share of n", without 0.7 * 10 == 7.000000000000001 asking for 8.
    return max(1, math.ceil(min_share * n - 1e-9))


def extract(
    robots: Sequence[Layered],
    profiles: Mapping[str, Layer],
    by: str,
    min_share: float = 0.8,
    *,
    keyed: bool = True,
) -> Extraction:
    """Factor ``robots`` into one new profile per value of parameter ``by`` (see the
    module doc); ``profiles`` are the existing ones by name.  UsageError: a
    ``min_share`` outside (0, 1], a ``by`` no profile name can start with, a new
    profile's name already taken, or a robot inheriting a profile ``profiles`` lacks.

    ``keyed`` (the default) lets a table shared up to some key values, and a key
    setting some robots already read, go to the profile too (see
    :func:`_shared_tables`, :func:`_shared_keys`); False: exact sharing only."""
    if not 0 < min_share <= 1:
        raise UsageError(f"--min-share must be above 0 and at most 1, not {min_share}")
    _check_by(by)
    unknown = sorted({p for r in robots for p in r.profiles if p not in profiles})
    if unknown:
        raise UsageError(f"robots inherit profiles that do not exist: {', '.join(unknown)}")
    want = ini.fold(by)
    groups: dict[str, list[Layered]] = {}
    lacking = 0
    for r in robots:
        value = _value(r.robot, want)
        if value is None:
            lacking += 1
        else:
            groups.setdefault(value, []).append(r)
    skipped: list[str] = []
    if lacking:
        skipped.append(f"{lacking} robot(s) have no parameter {by!r}: left as they are")
    new: dict[str, Layer] = {}
    changed: dict[str, Layered] = {}
    reports: list[ProfileReport] = []
    for value, group in groups.items():
        try:
            name = profile_name(by, value)
        except UsageError as e:
            skipped.append(f"{len(group)} robot(s): {e}")
            continue
        if name in profiles:
            raise UsageError(
                f"profile {name!r} already exists: remove it, or extract by another parameter"
            )
        if len(group) < 2:
            skipped.append(f"{name}: one robot only ({group[0].robot.name})")
            continue
        layer = _profile(name, group, profiles, _needed(min_share, len(group)), keyed)
        if layer.empty:
            skipped.append(f"{name}: its {len(group)} robots share nothing of their own")
            continue
        done = _apply(layer, group, profiles, skipped)
        if len(done) < 2:
            skipped.append(f"{name}: fewer than 2 robots can inherit it")
            continue
        new[name] = layer
        changed.update((r.robot.name, r) for r in done)
        kept = {r.robot.name for r in done}
        reports.append(_report(layer, [r for r in group if r.robot.name in kept], done))
    return Extraction(new, changed, tuple(reports), tuple(skipped))


def _inherited(r: Layered, profiles: Mapping[str, Layer]) -> list[Layer]:
    return [profiles[p] for p in r.profiles]


class _Factoring:
    """:func:`rpdstore.layers.factor` and :func:`rpdstore.layers.merge` for the robots
    of one group, their settings tables done once per distinct case.

    Both are pure, and what they do to a robot's tables depends only on its tables
    and its profiles (``factor`` checks the parameters, then the tables), while a
    copied fleet has few distinct cases: 20,000 robots of 4 models at 10 sites hold
    a few hundred.  Parameters, which differ robot by robot, are done per robot.
    """

    def __init__(self, profiles: Mapping[str, Layer], layer: Layer) -> None:
        self.profiles = profiles
        self.layer = layer
        self._own: dict[object, Layer | EditError] = {}
        self._merged: dict[object, tuple[ModuleSettings, ...]] = {}

    def layers(self, r: Layered) -> list[Layer]:
        return [*_inherited(r, self.profiles), self.layer]

    def own(self, r: Layered) -> Layer:
        """The robot's own layer over its profiles and the new one (EditError: a key
        setting MRPT would not read back from a text the robot inherits)."""
        layers, want = self.layers(r), r.robot
        # Of the layers, only their parameters: the tables are the other half.
        only = [Layer(la.name, la.params, unset_params=la.unset_params) for la in layers]
        params = factor(Robot(want.name, want.params, (), want.encoding), only)
        case = (r.profiles, want.settings)
        tables = self._own.get(case)
        if tables is None:
            try:
                tables = factor(Robot(want.name, (), want.settings, want.encoding), layers)
            except EditError as e:
                tables = e
            self._own[case] = tables
        if isinstance(tables, EditError):
            raise tables
        return Layer(
            params.name,
            params.params,
            tables.tables,
            tables.keys,
            params.unset_params,
            tables.unset_tables,
        )

    def merged(self, r: Layered, own: Layer) -> Robot:
        """What the robot's layers merge to (``layers.merge``)."""
        layers = [*self.layers(r), own]
        case = (r.profiles, own.tables, own.keys, own.unset_tables)
        tables = self._merged.get(case)
        if tables is None:
            tables = self._merged[case] = merge_tables(layers)
        return Robot(r.robot.name, merge_params(layers), tables, r.robot.encoding)


def _apply(
    layer: Layer, group: list[Layered], profiles: Mapping[str, Layer], skipped: list[str]
) -> list[Layered]:
    """The group's robots layered over ``layer`` too, each checked unchanged."""
    out = []
    work = _Factoring(profiles, layer)
    for r in group:
        try:
            own = work.own(r)
        except EditError as e:
            # A key setting of the new profile MRPT would not read back from a text
            # this robot inherits: the robot stays as it was.
            skipped.append(f"{r.robot.name}: not layered over {layer.name}: {e}")
            continue
        if not same_rpd(work.merged(r, own), r.robot):
            raise AssertionError(f"extracting {layer.name} would change robot {r.robot.name}")
        out.append(Layered(r.robot, (*r.profiles, layer.name), own))
    return out


def _profile(
    name: str, group: list[Layered], profiles: Mapping[str, Layer], need: int, keyed: bool
) -> Layer:
    params = _shared_params(group, profiles, need)
    tables = _shared_tables(group, need, keyed)
    keys = _shared_keys(group, need, keyed)
    return Layer(name, params, tables, keys)


def _counted(per_robot: Iterable[Iterable[T]]) -> Counter[T]:
    """How many robots hold each item (once per robot), in order of first appearance."""
    counts: Counter[T] = Counter()
    for items in per_robot:
        counts.update(dict.fromkeys(items, 1))
    return counts


def _shared(counts: Counter[T], need: int, slot: Callable[[T], Hashable]) -> list[T]:
    """The items at least ``need`` robots hold, in order of first appearance, and of
    items for one slot (one parameter name, table or key) only the most held: with
    ``min_share`` at most one half, two values of a name can both reach it."""
    best: dict[Hashable, tuple[int, int, T]] = {}
    for i, (x, n) in enumerate(counts.items()):
        if n >= need:
            where = slot(x)
            if where not in best or n > best[where][0]:
                best[where] = (n, i, x)
    return [x for _n, _i, x in sorted(best.values(), key=lambda b: b[1])]


def _table_slot(s: ModuleSettings) -> TableKey:
    return (s.module, s.alias)


def _key_slot(k: KeySetting) -> tuple[str, str, str, str]:
    return (
        k.module,
        k.alias,
        ini.fold((k.section or "").strip(" \t")),
        ini.fold(k.key.strip(" \t")),
    )


def _shared_tables(group: list[Layered], need: int, keyed: bool) -> tuple[ModuleSettings, ...]:
    """Whole tables ``need`` robots hold identically; with ``keyed``, also a table
    ``need`` robots hold in texts that differ from its most common text only in key
    values (each of those robots then sets its keys over the profile's text)."""
    counts = _counted(r.own.tables for r in group)
    out = _shared(counts, need, _table_slot)
    if keyed:
        have = {_table_slot(s) for s in out}
        texts: dict[TableKey, list[tuple[ModuleSettings, int]]] = {}
        for s, n in counts.items():
            if _table_slot(s) not in have:
                texts.setdefault(_table_slot(s), []).append((s, n))
        for variants in texts.values():
            if sum(n for _s, n in variants) < need:
                continue
            base = max(variants, key=lambda v: v[1])[0]
            near = sum(
                n
                for s, n in variants
                if s is base or key_diff(s.module, s.alias, base.config, s.config) is not None
            )
            if near >= need:
                out.append(base)
    return tuple(out)


def _shared_keys(group: list[Layered], need: int, keyed: bool) -> tuple[KeySetting, ...]:
    """Key settings ``need`` robots hold; with ``keyed``, a robot whose own layer does
    not touch that key and whose settings already read its value holds it too
    (setting it over what the robot inherits changes nothing)."""
    counts = _counted(r.own.keys for r in group)
    if keyed:
        for k, n in list(counts.items()):
            if n < 2 or n >= need:
                continue  # a robot's own drift, or shared without help
            counts[k] += sum(1 for r in group if _reads(r, k))
    return tuple(_shared(counts, need, _key_slot))


def _reads(r: Layered, k: KeySetting) -> bool:
    """Whether ``r`` already reads ``k``'s value from settings its own layer leaves
    as inherited (neither the whole table nor that key its own)."""
    if any(_table_slot(s) == (k.module, k.alias) for s in r.own.tables):
        return False
    if any(_key_slot(o) == _key_slot(k) for o in r.own.keys):
        return False
    text = next((s.config for s in r.robot.settings if _table_slot(s) == (k.module, k.alias)), None)
    if text is None:
        return False
    # The entry set_key would change: of a key set without a section, the first of
    # that name in any section (``ini_edit.set_ini_value``).
    hits = ini.lookup(text, k.key, k.section)
    return bool(hits) and hits[0].value == k.value


def _appended(r: Layered, profiles: Mapping[str, Layer]) -> list[GlobalParam]:
    """The robot's own parameters that no profile it inherits names (first of each
    name), in its order: those its merged list holds after the inherited ones."""
    inherited = {ini.fold(p.name) for p in merge_params(_inherited(r, profiles))}
    seen: set[str] = set()
    out = []
    for p in r.robot.params:
        f = ini.fold(p.name)
        if f not in inherited and f not in seen:
            out.append(p)
        seen.add(f)
    return out


def _shared_params(
    group: list[Layered], profiles: Mapping[str, Layer], need: int
) -> tuple[GlobalParam, ...]:
    """The parameters ``need`` robots hold of their own, in the order most hold them,
    cut to the leading run that ``need`` robots list first (see the module doc)."""
    own = [_appended(r, profiles) for r in group]
    shared = _shared(_counted(own), need, lambda p: ini.fold(p.name))
    if not shared:
        return ()
    # Most robots' order: by the median place each shared parameter has among them.
    places: dict[GlobalParam, list[int]] = {p: [] for p in shared}
    for ps in own:
        for i, p in enumerate(ps):
            if p in places:
                places[p].append(i)
    order = sorted(shared, key=lambda p: sorted(places[p])[len(places[p]) // 2])
    names = [ini.fold(p.name) for p in order]
    run = 0
    while run < len(order):
        k = run + 1
        leading = sum(1 for ps in own if [ini.fold(p.name) for p in ps[:k]] == names[:k])
        if leading < need:
            break
        run = k
    return tuple(order[:run])


def _counts(layer: Layer) -> tuple[int, int, int, int]:
    return (
        len(layer.params),
        len(layer.tables),
        len(layer.keys),
        len(layer.unset_params) + len(layer.unset_tables),
    )


def _total(layers: Iterable[Layer]) -> list[int]:
    out = [0, 0, 0, 0]
    for layer in layers:
        out = [a + b for a, b in zip(out, _counts(layer), strict=True)]
    return out


def _report(layer: Layer, before: list[Layered], after: list[Layered]) -> ProfileReport:
    b, a = _total(r.own for r in before), _total(r.own for r in after)
    return ProfileReport(
        layer.name,
        len(after),
        params_before=b[0],
        params_after=a[0],
        tables_before=b[1],
        tables_after=a[1],
        keys_before=b[2],
        keys_after=a[2],
        params=len(layer.params),
        tables=len(layer.tables),
        keys=len(layer.keys),
        unsets_before=b[3],
        unsets_after=a[3],
    )


__all__ = [
    "Extraction",
    "Layered",
    "ProfileReport",
    "extract",
    "profile_name",
]
