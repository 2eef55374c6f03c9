"""What a change does, counted by kind and said in words: "removes 500 robots, 6,683
settings tables", "restores HAD_GPS:0 on Scout2".

A summary compares two fleets (the things a change touches, before and after
it, as ``rpdstore.history`` gives them).  Kinds are robots, parameters (by
name, a repeated name counting once), settings tables, devices (the records of
a robot's ``RPD_logical_devices`` table, by id; devices inferred from
``HAD_*`` modules come and go with their settings tables and are not counted
again) and other opaque tables.  A robot added or removed counts its
parameters, settings tables, devices and tables as added or removed with it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

from rpdstore import devices, ini
from rpdstore.model import Fleet, OpaqueTable, Robot

Verb = Literal["removed", "added", "changed"]
Kind = Literal["robot", "settings", "param", "device", "table"]

VERBS: tuple[Verb, ...] = ("removed", "added", "changed")
KINDS: tuple[Kind, ...] = ("robot", "settings", "param", "device", "table")
_PLURAL = {
    "robot": ("robot", "robots"),
    "settings": ("settings table", "settings tables"),
    "param": ("parameter", "parameters"),
    "device": ("device", "devices"),
    "table": ("table", "tables"),
}
_WORDS = {
    False: {"removed": "removes", "added": "adds", "changed": "changes"},
    True: {"removed": "removed", "added": "added", "changed": "changed"},
}


@dataclass(slots=True)
class Tally:
    """How many things of one kind a change adds, removes or changes; the first's name."""

    count: int = 0
    first: str = ""

    def add(self, label: str, n: int = 1) -> None:
        if n <= 0:
            return
        if not self.count:
            self.first = label
        self.count += n


@dataclass(slots=True)
class Summary:
    counts: dict[tuple[Verb, Kind], Tally] = field(default_factory=dict)
    selected: tuple[str | None, str | None] | None = None

    def tally(self, verb: Verb, kind: Kind) -> Tally:
        return self.counts.setdefault((verb, kind), Tally())

    def count(self, verb: Verb, kind: Kind) -> int:
        found = self.counts.get((verb, kind))
        return 0 if found is None else found.count

    @property
    def empty(self) -> bool:
        return self.selected is None and not any(t.count for t in self.counts.values())

    def to_json(self) -> dict[str, Any]:
        return {
            verb: {kind: self.count(verb, kind) for kind in KINDS if self.count(verb, kind)}
            for verb in VERBS
        } | {"selected": None if self.selected is None else list(self.selected)}

    def words(self, *, past: bool = False, revert: bool = False) -> str:
        """One line: "removes 500 robots, 6,683 settings tables; changes parameter
        max_speed on Guide".  ``revert``: what comes back is "restores"; ``past``: "removed"."""
        verbs = dict(_WORDS[past])
        if revert:
            verbs["added"] = "restored" if past else "restores"
        parts: list[str] = []
        for verb in VERBS:
            items = []
            for kind in KINDS:
                t = self.counts.get((verb, kind))
                if t is None or not t.count:
                    continue
                one, many = _PLURAL[kind]
                if t.count == 1:
                    items.append(t.first if kind == "settings" else f"{one} {t.first}")
                else:
                    items.append(f"{t.count:,} {many}")
            if items:
                parts.append(f"{verbs[verb]} {', '.join(items)}")
        if self.selected is not None:
            was, now = self.selected
            if now is None:
                parts.append(f"{'unselected' if past else 'unselects'} {was}")
            else:
                parts.append(f"{'selected' if past else 'selects'} {now}")
        return "; ".join(parts) if parts else ("changed nothing" if past else "changes nothing")


def summarize(before: Fleet, after: Fleet) -> Summary:
    """What changes from ``before`` to ``after``, counted by kind."""
    out = Summary()
    a = {r.name: r for r in before.robots}
    b = {r.name: r for r in after.robots}
    bound_a, bound_b = before.bound(), after.bound()
    for name in [*a, *(n for n in b if n not in a)]:
        ra, rb = a.get(name), b.get(name)
        ta, tb = bound_a.get(name, ()), bound_b.get(name, ())
        if rb is None:
            out.tally("removed", "robot").add(name)
            _whole(out, "removed", name, ra, ta)
        elif ra is None:
            out.tally("added", "robot").add(name)
            _whole(out, "added", name, rb, tb)
        else:
            _robot(out, name, ra, rb, ta, tb)
    _items(out, "table", _tables(o for o in before.opaque if o.robot is None),
           _tables(o for o in after.opaque if o.robot is None), "{}")  # fmt: skip
    if before.selected != after.selected:
        out.selected = (before.selected, after.selected)
    return out


def _whole(out: Summary, verb: Verb, name: str, r: Robot | None, tables: Any) -> None:
    assert r is not None
    on = f" on {name}"
    out.tally(verb, "param").add(next((p.name + on for p in r.params), ""), len(_params(r)))
    out.tally(verb, "settings").add(
        next((f"{s.module}:{s.alias}{on}" for s in r.settings), ""), len(r.settings)
    )
    found = _devices(name, tables)
    out.tally(verb, "device").add(f"{next(iter(found), '')}{on}", len(found))
    others = _tables(tables, skip=devices.table_name(name))
    out.tally(verb, "table").add(next(iter(others), ""), len(others))


def _robot(
    out: Summary,
    name: str,
    a: Robot,
    b: Robot,
    ta: tuple[OpaqueTable, ...],
    tb: tuple[OpaqueTable, ...],
) -> None:
    on = f" on {name}"
    _items(out, "param", _params(a), _params(b), "{}" + on)
    sa = {f"{s.module}:{s.alias}": s.config for s in a.settings}
    sb = {f"{s.module}:{s.alias}": s.config for s in b.settings}
    _items(out, "settings", sa, sb, "{}" + on)
    _items(out, "device", _devices(name, ta), _devices(name, tb), "{}" + on)
    skip = devices.table_name(name)
    _items(out, "table", _tables(ta, skip=skip), _tables(tb, skip=skip), "{}")


def _items(out: Summary, kind: Kind, a: dict[str, Any], b: dict[str, Any], label: str) -> None:
    for key in sorted(a.keys() | b.keys()):  # in name order: the one a summary names is the first
        if key not in b:
            out.tally("removed", kind).add(label.format(key))
        elif key not in a:
            out.tally("added", kind).add(label.format(key))
        elif a[key] != b[key]:
            out.tally("changed", kind).add(label.format(key))


def _params(r: Robot) -> dict[str, tuple[str, ...]]:
    grouped: dict[str, list[str]] = {}
    for p in r.params:
        grouped.setdefault(p.name, []).append(p.value)
    return {k: tuple(v) for k, v in grouped.items()}


def _devices(robot: str, tables: Iterable[OpaqueTable]) -> dict[str, tuple[str, ...]]:
    """The records of the robot's device table by id (any table it holds, read or not)."""
    table = devices.device_table(robot, tables)
    if table is None:
        return {}
    fields = [ini.fold(f.strip(" \t")) for f in table.fields]
    at = fields.index("id") if "id" in fields else None
    out: dict[str, tuple[str, ...]] = {}
    for n, rec in enumerate(table.records):
        key = rec[at].strip(" \t") if at is not None and at < len(rec) else f"#{n + 1}"
        out[key] = rec
    return out


def _tables(tables: Iterable[OpaqueTable], skip: str = "") -> dict[str, Any]:
    return {t.name: (t.fields, t.records) for t in tables if t.name != skip}
