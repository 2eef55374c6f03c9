"""Three-way merge of store states, item by item: what ``sync`` and ``revert`` share.

The items of a robot are its encoding, each parameter (by name: the values of
all records of that name, in order), each settings table (module, alias) and
each opaque table travelling with it.  With a base and two sides, an item
changed on one side only takes that side's value; changed the same way on both,
that value; changed differently, it is a :class:`Conflict`, which ``prefer``
("ours" or "theirs") may settle.  A robot removed on one side and changed on the
other is a conflict on the robot itself.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any, Literal

from rpdstore.db.history import RobotState, TableState
from rpdstore.model import GlobalParam, ModuleSettings, OpaqueTable, Robot

Prefer = Literal["ours", "theirs"] | None


@dataclass(frozen=True, slots=True)
class Conflict:
    """The same item changed differently on both sides."""

    robot: str | None  # None: a table bound to no robot, or the selection
    item: str
    base: Any
    ours: Any
    theirs: Any


Item = tuple[str, ...]


def _items(s: RobotState) -> dict[Item, Hashable]:
    items: dict[Item, Hashable] = {("encoding",): s.robot.encoding}
    grouped: dict[str, list[str]] = {}
    for p in s.robot.params:
        grouped.setdefault(p.name, []).append(p.value)
    for name, values in grouped.items():
        items[("param", name)] = tuple(values)
    for x in s.robot.settings:
        items[("settings", x.module, x.alias)] = x.config
    for t, _pos in s.tables:
        items[("table", t.name)] = t
    return items


def label(item: Item) -> str:
    if item[0] == "settings":
        return f"settings {item[1]}:{item[2]}"
    return " ".join(item)


def shown(item: Item, value: Any) -> Any:
    """A conflict value as people read it (JSON-friendly)."""
    if value is None:
        return None
    if item[0] == "param":
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, OpaqueTable):
        return {"fields": list(value.fields), "records": [list(r) for r in value.records]}
    return value


def _value(base: Any, ours: Any, theirs: Any) -> tuple[Any, bool]:
    """(merged value, conflict?) of one item."""
    if ours == theirs or base == theirs:
        return ours, False
    if base == ours:
        return theirs, False
    return None, True


def merge_robot(
    name: str,
    base: RobotState | None,
    ours: RobotState | None,
    theirs: RobotState | None,
    prefer: Prefer = None,
) -> tuple[RobotState | None, list[Conflict]]:
    """The merged robot (None: removed) and the conflicts ``prefer`` did not settle."""
    if ours == theirs or base == theirs:
        return ours, []
    if base == ours:
        return theirs, []
    if ours is None or theirs is None:  # removed on one side, changed on the other
        conflict = Conflict(
            name,
            "robot",
            _presence(base),
            _presence(ours),
            _presence(theirs),
        )
        if prefer is None:
            return ours, [conflict]
        return (ours if prefer == "ours" else theirs), []
    b = _items(base) if base is not None else {}
    o, t = _items(ours), _items(theirs)
    merged: dict[Item, Hashable] = {}
    conflicts: list[Conflict] = []
    for item in [*o, *(k for k in t if k not in o), *(k for k in b if k not in o and k not in t)]:
        value, clash = _value(b.get(item), o.get(item), t.get(item))
        if clash:
            if prefer is None:
                conflicts.append(
                    Conflict(
                        name,
                        label(item),
                        shown(item, b.get(item)),
                        shown(item, o.get(item)),
                        shown(item, t.get(item)),
                    )
                )
                value = o.get(item)
            else:
                value = o.get(item) if prefer == "ours" else t.get(item)
        if value is not None:
            merged[item] = value
    if merged == o:
        return ours, conflicts
    if merged == t:
        return theirs, conflicts
    return _build(name, merged, ours, theirs), conflicts


def _presence(s: RobotState | None) -> str:
    return "absent" if s is None else "present"


def _build(
    name: str, items: dict[Item, Hashable], ours: RobotState, theirs: RobotState
) -> RobotState:
    """A robot of ``items``, in ``ours``' order with what only ``theirs`` has after it."""
    params = _params(items, ours.robot.params, theirs.robot.params)
    settings: list[ModuleSettings] = []
    seen: set[Item] = set()
    for x in (*ours.robot.settings, *theirs.robot.settings):
        key: Item = ("settings", x.module, x.alias)
        if key in seen or key not in items:
            continue
        seen.add(key)
        settings.append(ModuleSettings(x.module, x.alias, str(items[key])))
    tables: list[tuple[OpaqueTable, int | None]] = []
    for t, pos in (*ours.tables, *theirs.tables):
        key = ("table", t.name)
        if key in seen or key not in items:
            continue
        seen.add(key)
        table = items[key]
        assert isinstance(table, OpaqueTable)
        tables.append((table, pos))
    encoding = str(items.get(("encoding",), ours.robot.encoding))
    robot = Robot(name, tuple(params), tuple(settings), encoding)
    return RobotState(robot, ours.position, tuple(tables))


def _params(
    items: dict[Item, Hashable],
    ours: tuple[GlobalParam, ...],
    theirs: tuple[GlobalParam, ...],
) -> list[GlobalParam]:
    """The merged parameter records, in ``ours``' record order.

    Each name's merged values take the places its records had in ``ours``, so
    names repeated out of order stay interleaved; extra values, and names only
    ``theirs`` has, follow in ``theirs``' order.
    """
    left: dict[str, list[str]] = {}
    for key, values in items.items():
        if key[0] == "param":
            assert isinstance(values, tuple)
            left[key[1]] = list(values)
    out: list[GlobalParam] = []
    for p in ours:
        if left.get(p.name):
            out.append(GlobalParam(p.name, left[p.name].pop(0)))
    for p in theirs:
        if left.get(p.name):
            out.append(GlobalParam(p.name, left[p.name].pop(0)))
    return out


def merge_table(
    name: str,
    base: TableState | None,
    ours: TableState | None,
    theirs: TableState | None,
    prefer: Prefer = None,
) -> tuple[TableState | None, list[Conflict]]:
    """An opaque table bound to no robot is one item."""
    value, clash = _value(base, ours, theirs)
    if not clash:
        return value, []
    if prefer is not None:
        return (ours if prefer == "ours" else theirs), []
    item = ("table", name)
    return ours, [
        Conflict(
            None,
            label(item),
            shown(item, base and base.table),
            shown(item, ours and ours.table),
            shown(item, theirs and theirs.table),
        )
    ]


def merge_selection(
    base: str | None, ours: str | None, theirs: str | None, prefer: Prefer = None
) -> tuple[str | None, list[Conflict]]:
    return merge_whole("selected", base, ours, theirs, prefer)


def merge_whole(
    item: str, base: Any, ours: Any, theirs: Any, prefer: Prefer = None
) -> tuple[Any, list[Conflict]]:
    """A thing merged as one value (the selection, a profile, a robot's profile list
    and own layer): either side's change, or a conflict when both changed it."""
    value, clash = _value(base, ours, theirs)
    if not clash:
        return value, []
    if prefer is not None:
        return (ours if prefer == "ours" else theirs), []
    return ours, [Conflict(None, item, base, ours, theirs)]
