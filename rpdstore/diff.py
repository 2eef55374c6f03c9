"""Differences between two fleets: per robot, parameters and settings tables added,
removed and changed, opaque tables too, and the selection.

A side is a legacy file, the store (``store``), one robot of it
(``store:ROBOT``), or the store as it was right after a changeset (``@N``).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from rpdstore.errors import InputError, RpdstoreError
from rpdstore.importers.csimpledb.files import read_fleet
from rpdstore.model import Fleet, OpaqueTable, Robot
from rpdstore.table_diff import TableDiff, table_diff

Kind = Literal["added", "removed", "changed"]


@dataclass(frozen=True, slots=True)
class Change:
    """One item (``param NAME``, ``settings MODULE:ALIAS``, ``table NAME``, ...)."""

    kind: Kind
    item: str
    before: Any = None
    after: Any = None
    patch: str = ""  # a unified diff, for changed text

    @property
    def what(self) -> str:
        """``param``, ``settings`` or ``table``: the item's kind."""
        return self.item.split(" ", 1)[0]

    @property
    def table(self) -> TableDiff | None:
        """A table's changes record by record (None: this is no table)."""
        if self.what != "table":
            return None
        return table_diff(self.before, self.after)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind, "item": self.item}
        if self.kind != "added":
            out["before"] = self.before
        if self.kind != "removed":
            out["after"] = self.after
        if self.patch:
            out["diff"] = self.patch
        return out


@dataclass(frozen=True, slots=True)
class RobotDiff:
    robot: str
    kind: Kind
    changes: tuple[Change, ...] = ()


@dataclass(frozen=True, slots=True)
class FleetDiff:
    a: str
    b: str
    robots: tuple[RobotDiff, ...] = ()
    tables: tuple[Change, ...] = ()  # opaque tables bound to no robot
    selected: tuple[str | None, str | None] | None = None
    notes: tuple[str, ...] = field(default=())

    @property
    def equal(self) -> bool:
        return not self.robots and not self.tables and self.selected is None

    def to_json(self) -> dict[str, Any]:
        return {
            "a": self.a,
            "b": self.b,
            "equal": self.equal,
            "robots": [
                {"robot": r.robot, "kind": r.kind, "changes": [c.to_json() for c in r.changes]}
                for r in self.robots
            ],
            "tables": [c.to_json() for c in self.tables],
            "selected": (
                None
                if self.selected is None
                else {"before": self.selected[0], "after": self.selected[1]}
            ),
        }

    def lines(self) -> list[str]:
        """The human-readable form: one line per item, indented patches."""
        if self.equal:
            return [f"{self.a} and {self.b} hold the same robots and tables"]
        out = [f"--- {self.a}", f"+++ {self.b}"]
        mark = {"added": "+", "removed": "-", "changed": "~"}
        for r in self.robots:
            out.append(f"{mark[r.kind]} robot {r.robot!r} {r.kind}")
            for c in r.changes:
                out.extend(_change_lines(c, mark, "    "))
        for c in self.tables:
            out.extend(_change_lines(c, mark, "  "))
        if self.selected is not None:
            out.append(f"~ selected: {self.selected[0]!r} -> {self.selected[1]!r}")
        return out


def _change_lines(c: Change, mark: dict[str, str], indent: str) -> list[str]:
    head = f"{indent}{mark[c.kind]} {c.item}"
    table = c.table if c.kind == "changed" else None
    if table is not None:
        return [head, *table.lines(indent + "    ")]
    if c.kind == "changed" and not c.patch:
        head += f": {c.before!r} -> {c.after!r}"
    elif c.kind == "added" and isinstance(c.after, str) and "\n" not in c.after:
        head += f" = {c.after!r}"
    lines = [head]
    if c.patch:
        lines += [indent + "    " + line for line in c.patch.splitlines()]
    return lines


def _params(r: Robot) -> dict[str, Any]:
    """name -> value, or the list of values when a name repeats (kept in order)."""
    grouped: dict[str, list[str]] = {}
    for p in r.params:
        grouped.setdefault(p.name, []).append(p.value)
    return {k: v[0] if len(v) == 1 else v for k, v in grouped.items()}


def _patch(before: str, after: str, name: str) -> str:
    """A unified diff of two texts ("" when they differ only in line endings)."""
    return "\n".join(
        difflib.unified_diff(
            before.splitlines(), after.splitlines(), f"a/{name}", f"b/{name}", lineterm=""
        )
    )


def _label(what: str, key: str) -> str:
    plain = key and key == key.strip() and key.isprintable()
    return f"{what} {key}" if plain else f"{what} {key!r}"


def _compare(
    before: dict[str, Any], after: dict[str, Any], label: str, text_patch: str | None = None
) -> list[Change]:
    out: list[Change] = []
    for key in sorted(before.keys() | after.keys()):
        item = _label(label, key)
        if key not in after:
            out.append(Change("removed", item, before[key]))
        elif key not in before:
            out.append(Change("added", item, after=after[key]))
        elif before[key] != after[key]:
            a, b = before[key], after[key]
            patch = ""
            if text_patch is not None and isinstance(a, str) and isinstance(b, str):
                patch = _patch(a, b, f"{text_patch}:{key}")
            out.append(Change("changed", item, a, b, patch))
    return out


def _opaque(tables: Iterable[OpaqueTable]) -> dict[str, Any]:
    return {
        t.name: {"fields": list(t.fields), "records": [list(r) for r in t.records]} for t in tables
    }


def _robot_changes(
    a: Robot, b: Robot, a_opaque: dict[str, Any], b_opaque: dict[str, Any]
) -> list[Change]:
    changes = _compare(_params(a), _params(b), "param")
    a_set = {f"{s.module}:{s.alias}": s.config for s in a.settings}
    b_set = {f"{s.module}:{s.alias}": s.config for s in b.settings}
    changes += _compare(a_set, b_set, "settings", text_patch=a.name)
    changes += _compare(a_opaque, b_opaque, "table")
    return changes


def only(fleet: Fleet, robots: Iterable[str]) -> Fleet:
    """``fleet`` narrowed to ``robots`` and their tables, with no selection."""
    keep = set(robots)
    return Fleet(
        tuple(r for r in fleet.robots if r.name in keep),
        None,
        tuple(o for o in fleet.opaque if o.robot in keep),
    )


def diff_fleets(a: Fleet, b: Fleet, a_name: str = "a", b_name: str = "b") -> FleetDiff:
    """What changes from ``a`` to ``b``."""
    a_robots = {r.name: r for r in a.robots}
    b_robots = {r.name: r for r in b.robots}
    bound_a = _bound(a)
    bound_b = _bound(b)
    robots: list[RobotDiff] = []
    for name in [*a_robots, *(n for n in b_robots if n not in a_robots)]:
        if name not in b_robots:
            robots.append(RobotDiff(name, "removed"))
        elif name not in a_robots:
            robots.append(
                RobotDiff(
                    name,
                    "added",
                    tuple(_robot_changes(Robot(name), b_robots[name], {}, bound_b.get(name, {}))),
                )
            )
        else:
            changes = _robot_changes(
                a_robots[name], b_robots[name], bound_a.get(name, {}), bound_b.get(name, {})
            )
            if changes:
                robots.append(RobotDiff(name, "changed", tuple(changes)))
    tables = _compare(
        _opaque(o for o in a.opaque if o.robot is None),
        _opaque(o for o in b.opaque if o.robot is None),
        "table",
    )
    selected = None if a.selected == b.selected else (a.selected, b.selected)
    return FleetDiff(a_name, b_name, tuple(robots), tuple(tables), selected)


def _bound(f: Fleet) -> dict[str, dict[str, Any]]:
    return {robot: _opaque(ts) for robot, ts in f.bound().items()}


class SideError(RpdstoreError):
    """A diff side that is neither a legacy file nor the store."""


def resolve_side(spec: str, load_store: Any) -> tuple[str, Fleet]:
    """(label, fleet) for ``spec``: ``store``, ``store:ROBOT``, ``@CHANGESET`` or a file.

    ``load_store(robots, at=None)`` loads the store (robots None: all of it) now
    or as it was right after changeset ``at``.  A file that exists
    wins over the keywords (``./store`` is always the file).
    """
    path = Path(spec)
    if path.is_file():
        _source, fleet = read_fleet(path)
        return os.fspath(path), fleet
    if spec == "store":
        return "store", load_store(None)
    if spec.startswith("store:") and len(spec) > len("store:"):
        robot = spec[len("store:") :]
        return spec, load_store([robot])
    if spec.startswith("@"):
        number = spec[1:]
        if not (number.isascii() and number.isdigit()):
            raise SideError(f"{spec}: a changeset side is @NUMBER (see 'rpdstore history')")
        return spec, load_store(None, int(number))
    if path.exists():
        raise InputError(path, "is a directory, not a legacy RPD file")
    raise SideError(
        f"{spec}: no such file (a side is a legacy file, store, store:ROBOT, @N or profile:NAME)"
    )
