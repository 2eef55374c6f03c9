"""Layers of an RPD: profiles a robot inherits, then its own values; merged, explained, factored.

A :class:`Layer` holds global parameters, whole settings tables and key-level
settings (``module alias [section] key = value``).  A robot's *effective* RPD is
its layers merged, least specific first (its profiles in order, the robot's own
values last):

* **parameters**: a layer's parameter replaces, in place, the first inherited
  one of the same name (names compared as getParam compares them, ASCII case
  folded); one the layers before lack is appended.  ``unset_params`` drops the
  inherited ones of a name first.  A single layer is so its own RPD, duplicates
  and order included.
* **settings tables**: the most specific layer that defines the whole table
  gives its text; then the key-level settings of that layer and of every more
  specific one are applied in order, with ``settings set-key``'s rule (the line
  MRPT reads the key from; comments and layout of the rest kept).  Key settings
  of layers *less* specific than the whole table are shadowed by it; key
  settings of a table no layer holds whole change nothing (as ``settings
  set-key`` changes only the robots that have the table).
  ``unset_tables`` drops an inherited table.

:func:`explain` says which layer gave a value and what it overrode;
:func:`factor` finds the robot's own layer that, merged over given profiles,
gives exactly a wanted RPD (what a write to a layered robot stores).  Nothing
here touches a database.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from rpdstore import ini
from rpdstore.errors import EditError
from rpdstore.ini_edit import set_ini_value
from rpdstore.model import GlobalParam, ModuleSettings, Robot

TableKey = tuple[str, str]  # (module, alias)


class KeySetting(NamedTuple):
    """One key of one settings table, set by a layer (``section`` None: the text's
    keys before any header, as ``settings set-key`` without ``--section``)."""

    module: str
    alias: str
    section: str | None
    key: str
    value: str


@dataclass(frozen=True, slots=True)
class Layer:
    """One layer: a profile (``name`` e.g. ``model/PatrolBot``) or a robot's own values
    (``name`` ``robot Scout2``)."""

    name: str
    params: tuple[GlobalParam, ...] = ()
    tables: tuple[ModuleSettings, ...] = ()
    keys: tuple[KeySetting, ...] = ()
    #: Parameter names (any case) and tables this layer removes from those before it.
    unset_params: tuple[str, ...] = ()
    unset_tables: tuple[TableKey, ...] = ()

    @property
    def empty(self) -> bool:
        return not (
            self.params or self.tables or self.keys or self.unset_params or self.unset_tables
        )


def robot_layer_name(robot: str) -> str:
    return f"robot {robot}"


# -- merging ---------------------------------------------------------------------------


class _Table:
    __slots__ = ("keys", "layer", "text")

    def __init__(self, text: str | None, layer: int) -> None:
        self.text = text  # None: no layer defines the whole table, only keys
        self.layer = layer  # the layer that defined it (whole or first key)
        self.keys: list[KeySetting] = []


def merge_params(layers: Sequence[Layer]) -> tuple[GlobalParam, ...]:
    """The effective parameters of ``layers`` (least specific first)."""
    acc: list[GlobalParam] = []
    for layer in layers:
        if layer.unset_params:
            drop = {ini.fold(n) for n in layer.unset_params}
            acc = [p for p in acc if ini.fold(p.name) not in drop]
        first: dict[str, int] = {}
        for i, p in enumerate(acc):
            first.setdefault(ini.fold(p.name), i)
        for p in layer.params:
            i = first.pop(ini.fold(p.name), -1)  # each inherited name replaced once
            if i < 0:
                acc.append(p)
            else:
                acc[i] = p
    return tuple(acc)


def _tables(layers: Sequence[Layer]) -> dict[TableKey, _Table]:
    out: dict[TableKey, _Table] = {}
    for li, layer in enumerate(layers):
        for gone in layer.unset_tables:
            out.pop(gone, None)
        for s in layer.tables:
            key = (s.module, s.alias)
            if key in out:
                # Keeps its place; the keys set by less specific layers are shadowed.
                out[key].text, out[key].layer, out[key].keys = s.config, li, []
            else:
                out[key] = _Table(s.config, li)
        for k in layer.keys:
            t = out.get((k.module, k.alias))
            if t is None:
                t = out[(k.module, k.alias)] = _Table(None, li)
            t.keys.append(k)
    return out


def merge_tables(layers: Sequence[Layer]) -> tuple[ModuleSettings, ...]:
    """The effective settings tables of ``layers`` (EditError: a key setting MRPT would
    not read back from the text it lands in, naming the table and the layer)."""
    out = []
    for (module, alias), t in _tables(layers).items():
        if t.text is None:
            continue  # keys of a table no layer has: as set-key, only where it exists
        text = t.text
        for k in t.keys:
            text = set_key(text, k, layers)
        out.append(ModuleSettings(module, alias, text))
    return tuple(out)


def set_key(text: str, k: KeySetting, layers: Sequence[Layer] = ()) -> str:
    try:
        return _set_key(text, k)
    except EditError as e:
        owner = next((la.name for la in layers if k in la.keys), "a layer")
        raise EditError(f"{owner}: {e}") from None


@functools.lru_cache(maxsize=4096)
def _set_key(text: str, k: KeySetting) -> str:
    # Memoised: the robots of a profile share its texts, so a profile edit materialised
    # over 5,000 robots sets the same key on the same text (0.15 ms each) 5,000 times.
    return set_ini_value(text, k.section, k.key, k.value, table=f"{k.module}:{k.alias}")


def merge(name: str, layers: Sequence[Layer], encoding: str = "utf-8") -> Robot:
    """The robot ``name``'s effective RPD from its layers, least specific first."""
    return Robot(name, merge_params(layers), merge_tables(layers), encoding)


def same_rpd(a: Robot, b: Robot) -> bool:
    """Whether two robots are the same RPD as every export writes it: parameters in
    order, settings tables by name (exports write tables sorted by name)."""
    return (
        a.name == b.name
        and a.encoding == b.encoding
        and a.params == b.params
        and sorted(a.settings) == sorted(b.settings)
    )


# -- explaining ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Setter:
    """One layer's say on a value: ``how`` is "param", "key" (a key setting), "table"
    (the line ``line`` of its whole table), "unset" (it removes the value) or
    "shadowed" (a key setting the whole table of a more specific layer hides)."""

    layer: str
    value: str | None
    how: str
    line: int | None = None
    table: str | None = None  # "module:alias", for a line of a whole table


@dataclass(frozen=True, slots=True)
class Explanation:
    """The effective value (None: unset) and who set it, most specific layer first:
    the first setter gave the value (when ``value`` is not None)."""

    what: str
    value: str | None
    setters: tuple[Setter, ...]

    def to_json(self, robot: str) -> dict[str, Any]:
        """As ``rpdstore explain --json`` prints it and the HTTP API answers it."""
        return {
            "robot": robot,
            "what": self.what,
            "value": self.value,
            "layers": [
                {"layer": s.layer, "value": s.value, "how": s.how, "line": s.line, "table": s.table}
                for s in self.setters
            ],
        }

    def line(self) -> str:
        """``4800  (overrides model/PatrolBot: 9600, line 3 of HAD_GPS:0)``"""
        if self.value is None:
            return f"{self.what}: not set" + (
                f"  ({_describe(self.setters[0])})" if self.setters else ""
            )
        first, rest = self.setters[0], self.setters[1:]
        out = f"{first.layer}: {self.value}"
        if first.how == "table":
            out += f"  (line {first.line} of {first.table})"
        if rest:
            out += "  (overrides " + "; ".join(_describe(s) for s in rest) + ")"
        return out


def _describe(s: Setter) -> str:
    if s.how == "unset":
        return f"{s.layer}: removed"
    text = f"{s.layer}: {s.value}"
    if s.how == "table":
        text += f", line {s.line} of {s.table}"
    elif s.how == "shadowed":
        text += ", shadowed by a whole table above"
    return text


def explain_param(layers: Sequence[Layer], name: str) -> Explanation:
    """Who set the parameter ``name`` (as getParam finds it: its first one, any case)."""
    want = ini.fold(name)
    setters: list[Setter] = []
    for layer in reversed(layers):
        hit = next((p for p in layer.params if ini.fold(p.name) == want), None)
        if hit is not None:
            setters.append(Setter(layer.name, hit.value, "param"))
        if any(ini.fold(n) == want for n in layer.unset_params):
            setters.append(Setter(layer.name, None, "unset"))
            break  # nothing below reaches the robot
    value = next((p.value for p in merge_params(layers) if ini.fold(p.name) == want), None)
    return Explanation(f"param {name}", value, tuple(setters))


def explain_key(
    layers: Sequence[Layer], module: str, alias: str, key: str, section: str | None = None
) -> Explanation:
    """Who set ``key`` of table ``module:alias`` (``section``: as ``settings get``)."""
    what = f"{module}:{alias} {'[' + section + '] ' if section else ''}{key}"
    tables = _tables(layers)
    t = tables.get((module, alias))
    setters: list[Setter] = []
    want_key = ini.fold(key.strip(" \t"))
    want_section = None if section is None else ini.fold(section.strip(" \t"))

    def matches(k: KeySetting) -> bool:
        return ini.fold(k.key.strip(" \t")) == want_key and (
            want_section is None or ini.fold((k.section or "").strip(" \t")) == want_section
        )

    whole_at = None if t is None or t.text is None else t.layer
    for li in range(len(layers) - 1, -1, -1):
        layer = layers[li]
        for k in reversed([k for k in layer.keys if (k.module, k.alias) == (module, alias)]):
            if matches(k):
                how = "shadowed" if whole_at is not None and li < whole_at else "key"
                setters.append(Setter(layer.name, k.value, how))
        for s in layer.tables:
            if (s.module, s.alias) == (module, alias):
                hits = ini.lookup(s.config, key, section)
                if hits:
                    e = hits[-1]
                    setters.append(
                        Setter(layer.name, e.value, "table", e.line, f"{module}:{alias}")
                    )
        if (module, alias) in layer.unset_tables:
            setters.append(Setter(layer.name, None, "unset"))
            break
    value = None
    if t is not None and t.text is not None:
        text = next(
            s.config for s in merge_tables(layers) if (s.module, s.alias) == (module, alias)
        )
        hits = ini.lookup(text, key, section)
        value = hits[-1].value if hits else None
    # The setter that gave the value first: a key setting above the whole table, or it.
    live = [s for s in setters if s.how in ("key", "table") and s.value == value]
    if value is not None and live and setters[0] is not live[0]:
        setters.remove(live[0])
        setters.insert(0, live[0])
    return Explanation(what, value, tuple(setters))


# -- factoring -------------------------------------------------------------------------


def factor(want: Robot, inherited: Sequence[Layer]) -> Layer:
    """The robot's own layer that, merged over ``inherited``, gives exactly ``want``
    (:func:`same_rpd`): as little as it takes.

    Parameters that differ become the robot's own; when the inherited order or
    duplicates cannot be kept that way, the robot's layer removes every inherited
    parameter and holds its whole list.  A table whose text differs is a few key
    settings when setting them on the inherited text gives exactly the wanted
    text, else the whole table.
    """
    name = robot_layer_name(want.name)
    base = merge_params(inherited)
    # Inherited duplicates the robot keeps: _factor_params would list the second of
    # each as the robot's own (a duplicate cannot replace in place), needlessly.
    params = ((), ()) if want.params == base else _factor_params(want.params, base)
    got = merge_params([*inherited, Layer(name, params[0], unset_params=params[1])])
    if got != want.params:  # order or duplicates: the robot's whole list
        params = (want.params, tuple(dict.fromkeys(ini.fold(p.name) for p in base)))
    tables, keys, unset = _factor_tables(want.settings, merge_tables(inherited))
    layer = Layer(name, params[0], tables, keys, params[1], unset)
    if not same_rpd(merge(want.name, [*inherited, layer], want.encoding), want):
        # Every table whole: exact by construction, whatever the texts hold.
        drop = tuple((s.module, s.alias) for s in merge_tables(inherited))
        layer = Layer(name, params[0], want.settings, (), params[1], drop)
    return layer


def _factor_params(
    want: tuple[GlobalParam, ...], base: tuple[GlobalParam, ...]
) -> tuple[tuple[GlobalParam, ...], tuple[str, ...]]:
    inherited: dict[str, GlobalParam] = {}
    for p in base:
        inherited.setdefault(ini.fold(p.name), p)
    wanted = {ini.fold(p.name) for p in want}
    own: list[GlobalParam] = []
    seen: set[str] = set()
    for p in want:
        f = ini.fold(p.name)
        if f in seen or inherited.get(f) != p:
            own.append(p)
        seen.add(f)
    unset = tuple(f for f in inherited if f not in wanted)
    return tuple(own), unset


def _factor_tables(
    want: tuple[ModuleSettings, ...], base: tuple[ModuleSettings, ...]
) -> tuple[tuple[ModuleSettings, ...], tuple[KeySetting, ...], tuple[TableKey, ...]]:
    inherited = {(s.module, s.alias): s.config for s in base}
    tables: list[ModuleSettings] = []
    keys: list[KeySetting] = []
    for s in want:
        text = inherited.get((s.module, s.alias))
        if text == s.config:
            continue
        as_keys = None if text is None else key_diff(s.module, s.alias, text, s.config)
        if as_keys is None:
            tables.append(s)
        else:
            keys.extend(as_keys)
    present = {(s.module, s.alias) for s in want}
    unset = tuple(k for k in inherited if k not in present)
    return tuple(tables), tuple(keys), unset


def key_diff(module: str, alias: str, base: str, want: str) -> list[KeySetting] | None:
    """Key settings that turn ``base`` into exactly ``want``, or None when setting keys
    cannot (a key removed, a comment or the layout changed, a text MRPT reads oddly)."""
    have = {(ini.fold(e.section), ini.fold(e.key)): e for e in ini.entries(base)}
    out: list[KeySetting] = []
    text = base
    for e in ini.entries(want):
        old = have.get((ini.fold(e.section), ini.fold(e.key)))
        if old is not None and old.value == e.value:
            continue
        k = KeySetting(module, alias, e.section or None, e.key, e.value)
        try:
            text = set_key(text, k)
        except EditError:
            return None
        out.append(k)
    return out if text == want else None
