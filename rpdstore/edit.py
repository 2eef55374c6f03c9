"""Editing, as the old visual RPD editor offered it: robots, parameters, settings tables.

Each operation is a pure function from a robot's state to its new state, with
the checks the legacy format demands; :func:`apply` runs one over many robots
in the caller's write transaction and records one changeset.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rpdstore import devices, ini
from rpdstore.db import history as h
from rpdstore.errors import (
    EditError,
    InputError,
    NotFoundError,
    RpdstoreError,
)
from rpdstore.ini_edit import set_ini_value
from rpdstore.model import GlobalParam, ModuleSettings, OpaqueTable, Robot
from rpdstore.query import SHAPE_PARAM, parse_shape

Edit = Callable[[h.RobotState], h.RobotState]


def ascii_lower(s: str) -> str:
    return s.translate(_LOWER)


_LOWER = {c: c + 32 for c in range(ord("A"), ord("Z") + 1)}


def check_text(what: str, value: str, *, empty: bool = True) -> None:
    if "\x00" in value:
        raise EditError(f"{what} contains a NUL byte, which the legacy format cannot hold")
    if not empty and not value.strip():
        raise EditError(f"{what} is empty")


def check_robot_name(name: str) -> None:
    check_text("robot name", name, empty=False)
    if ":" in name:
        raise EditError(
            f"robot name {name!r} contains ':', which separates the parts of table names"
        )


_ALIAS = re.compile(r"[0-9]+")


def check_settings_key(module: str, alias: str, *, allow_named_alias: bool) -> None:
    check_text("module name", module, empty=False)
    if ":" in module:
        raise EditError(f"module name {module!r} contains ':', which separates table name parts")
    check_text("alias", alias)
    if not allow_named_alias and not (alias.isascii() and _ALIAS.fullmatch(alias)):
        raise EditError(
            f"alias {alias!r} of module {module!r} is not a non-negative integer "
            "(pass --allow-named-alias to use a name)"
        )


def _encodable(state: h.RobotState, what: str, value: str) -> None:
    try:
        value.encode(state.robot.encoding)
    except UnicodeEncodeError:
        raise EditError(
            f"robot {state.robot.name!r}: {what} cannot be written in the robot's "
            f"encoding ({state.robot.encoding})"
        ) from None


def _with(
    state: h.RobotState,
    *,
    params: tuple[GlobalParam, ...] | None = None,
    settings: tuple[ModuleSettings, ...] | None = None,
) -> h.RobotState:
    r = state.robot
    robot = Robot(
        r.name,
        r.params if params is None else params,
        r.settings if settings is None else settings,
        r.encoding,
    )
    return dataclasses.replace(state, robot=robot)


# -- the operations ---------------------------------------------------------------------


def set_param(name: str, value: str) -> Edit:
    """Set the parameter RPD_Server's getParam reads (the first record matching ``name``
    ASCII-case-insensitively), or append ``name = value``."""
    check_text("parameter name", name, empty=False)
    check_text(f"parameter {name!r}", value)
    is_shape = ascii_lower(name) == ascii_lower(SHAPE_PARAM)

    def edit(state: h.RobotState) -> h.RobotState:
        if is_shape and value.strip():  # empty: no footprint, as some legacy files have
            try:
                parse_shape(value, state.robot.name)
            except RpdstoreError as e:
                raise EditError(str(e)) from None  # names robot, value and problem
        _encodable(state, f"parameter {name!r}", name + value)
        params = list(state.robot.params)
        key = ascii_lower(name)
        for i, p in enumerate(params):
            if ascii_lower(p.name) == key:
                params[i] = GlobalParam(p.name, value)
                break
        else:
            params.append(GlobalParam(name, value))
        return _with(state, params=tuple(params))

    return edit


def replace_params(params: Sequence[tuple[str, str]]) -> Edit:
    """Make the robot's global parameters exactly ``params``, in that order (the
    editor's parameter table), checked as :func:`set_param` checks one."""
    for name, value in params:
        check_text("parameter name", name, empty=False)
        check_text(f"parameter {name!r}", value)
    new = tuple(GlobalParam(n, v) for n, v in params)
    shape_key = ascii_lower(SHAPE_PARAM)

    def edit(state: h.RobotState) -> h.RobotState:
        for p in new:
            _encodable(state, f"parameter {p.name!r}", p.name + p.value)
        shape = next((p for p in new if ascii_lower(p.name) == shape_key), None)
        if shape is not None and shape.value.strip():
            try:
                parse_shape(shape.value, state.robot.name)
            except RpdstoreError as e:
                raise EditError(str(e)) from None
        return _with(state, params=new)

    return edit


def unset_param(name: str) -> Edit:
    """Remove every record ``name`` matches (so getParam no longer finds it)."""
    key = ascii_lower(name)

    def edit(state: h.RobotState) -> h.RobotState:
        kept = tuple(p for p in state.robot.params if ascii_lower(p.name) != key)
        return _with(state, params=kept)

    return edit


def set_settings(module: str, alias: str, config: str, *, allow_named_alias: bool = False) -> Edit:
    """Set (or add) the ``config`` text of table ``<robot>:<module>:<alias>``."""
    check_settings_key(module, alias, allow_named_alias=allow_named_alias)
    check_text(f"settings {module}:{alias}", config)

    def edit(state: h.RobotState) -> h.RobotState:
        _encodable(state, f"settings {module}:{alias}", module + alias + config)
        settings = list(state.robot.settings)
        for i, s in enumerate(settings):
            if (s.module, s.alias) == (module, alias):
                settings[i] = ModuleSettings(module, alias, config)
                break
        else:
            settings.append(ModuleSettings(module, alias, config))
        return _with(state, settings=tuple(settings))

    return edit


def add_settings(module: str, alias: str, config: str, *, allow_named_alias: bool = False) -> Edit:
    """Add table ``<robot>:<module>:<alias>``; one that exists is kept as it is when
    ``config`` is empty or the same, and refused otherwise (never overwritten)."""
    add = set_settings(module, alias, config, allow_named_alias=allow_named_alias)

    def edit(state: h.RobotState) -> h.RobotState:
        old = next(
            (s for s in state.robot.settings if (s.module, s.alias) == (module, alias)), None
        )
        if old is None:
            return add(state)
        if not config.strip() or config == old.config:
            return state
        raise EditError(
            f"robot {state.robot.name!r} already has settings {module}:{alias}; edit them "
            "in its settings table, or leave the new sensor's settings empty"
        )

    return edit


def remove_settings(module: str, alias: str) -> Edit:
    def edit(state: h.RobotState) -> h.RobotState:
        kept = tuple(s for s in state.robot.settings if (s.module, s.alias) != (module, alias))
        return _with(state, settings=kept)

    return edit


def set_key(
    module: str, alias_pattern: str, key: str, value: str, section: str | None = None
) -> Edit:
    """Set ``key = value`` in each matching settings table's text.

    Keys are matched as MRPT's CConfigFile reads them: trimmed and
    ASCII-case-insensitively.  ``section`` None: the key's first line wherever
    it is; a key the text lacks is then refused (:class:`SectionNeededError`)
    unless the text has no sections at all, as MRPT would read a key added
    before the first section as one of no section.  "" the keys before any
    section; else that ``[section]`` (added at the end if missing).  The line
    keeps its key and spacing.  Robots without such a table are left alone.
    """
    check_text("key", key, empty=False)
    check_text(f"key {key!r}", value)
    if "\n" in value or "\r" in value:
        raise EditError(f"the value of {key!r} spans lines")

    def edit(state: h.RobotState) -> h.RobotState:
        settings = list(state.robot.settings)
        for i, s in enumerate(settings):
            if s.module == module and fnmatch.fnmatchcase(s.alias, alias_pattern):
                table = f"{state.robot.name}:{module}:{s.alias}"
                text = set_ini_value(s.config, section, key, value, table=table)
                _encodable(state, f"settings {module}:{s.alias}", text)
                settings[i] = ModuleSettings(s.module, s.alias, text)
        return _with(state, settings=tuple(settings))

    return edit


# -- devices ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class NewDevice:
    """A logical device to add: ``id`` None takes the next free id."""

    type: str
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    base: int | None = None
    chaining: bool = False
    joint: str | None = None
    module: str | None = None
    alias: str | None = None
    id: int | None = None


def _number(x: float) -> str:
    """A float as a device table holds it: ``1`` not ``1.0``; full precision."""
    if not math.isfinite(x):
        raise EditError(f"device pose value {x!r} is not a finite number")
    return str(int(x)) if x == int(x) and abs(x) < 1e15 else repr(x)


def _device_record(fields: Sequence[str], values: dict[str, str]) -> tuple[str, ...]:
    return tuple(values.get(ini.fold(f.strip(" \t")), "") for f in fields)


def _as_values(d: devices.LogicalDevice | NewDevice, dev_id: int) -> dict[str, str]:
    pose = (
        d.pose.as_tuple()
        if isinstance(d, devices.LogicalDevice)
        else (d.x, d.y, d.z, d.yaw, d.pitch, d.roll)
    )
    out = {
        "id": str(dev_id),
        "type": d.type,
        "chaining": "1" if d.chaining else "0",
        "base": "" if d.base is None else str(d.base),
        "joint": d.joint or "",
        "module": d.module or "",
        "alias": d.alias or "",
    }
    out.update(zip(("x", "y", "z", "yaw", "pitch", "roll"), map(_number, pose), strict=True))
    return out


def _device_table(state: h.RobotState) -> tuple[OpaqueTable, int | None] | None:
    want = devices.table_name(state.robot.name)
    return next(((t, pos) for t, pos in state.tables if t.name == want), None)


def _with_device_table(state: h.RobotState, table: OpaqueTable) -> h.RobotState:
    try:
        devices.parse_table(table)
    except devices.DeviceTableError as e:
        raise EditError(f"robot {state.robot.name!r}: table {table.name!r}: {e}") from None
    _encodable(
        state,
        f"table {table.name!r}",
        "".join(table.fields) + "".join(v for r in table.records for v in r),
    )
    old = _device_table(state)
    rest = tuple(item for item in state.tables if old is None or item[0].name != old[0].name)
    pos = None if old is None else old[1]
    return dataclasses.replace(state, tables=(*rest, (table, pos)))


def add_device(device: NewDevice) -> Edit:
    """Add a logical device to the robot's ``RPD_logical_devices`` table.

    A robot without one gets it, holding first the devices inferred from its
    ``HAD_*`` modules (so none of them disappears) and then the new one.
    """
    check_text("device type", device.type, empty=False)
    for what, text in (("module", device.module), ("alias", device.alias)):
        if text is not None:
            check_text(f"device {what}", text)
    if device.joint is not None and ini.fold(device.joint) not in devices.JOINTS:
        raise EditError(f"device joint {device.joint!r} is not one of {', '.join(devices.JOINTS)}")

    def edit(state: h.RobotState) -> h.RobotState:
        robot = state.robot
        found = _device_table(state)
        if found is None:
            parsed = [ini.rows(s.config) for s in robot.settings]
            current = devices.infer(robot, parsed)
            table = OpaqueTable(
                devices.table_name(robot.name),
                devices.FIELDS,
                tuple(_device_record(devices.FIELDS, _as_values(d, d.id)) for d in current),
                robot.encoding,
                robot.name,
            )
        else:
            table = found[0]
            try:
                current = devices.parse_table(table)
            except devices.DeviceTableError as e:
                raise EditError(
                    f"robot {robot.name!r}: table {table.name!r} cannot be read ({e}); "
                    "fix it before adding devices"
                ) from None
        taken = {d.id for d in current}
        dev_id = device.id if device.id is not None else max(taken, default=0) + 1
        if dev_id in taken:
            raise EditError(f"robot {robot.name!r} already has a device {dev_id}")
        fields = table.fields
        known = {ini.fold(f.strip(" \t")) for f in fields}
        extra = tuple(f for f in devices.FIELDS if f not in known)
        fields = (*fields, *extra)
        records = tuple((*r, *("" for _ in extra)) for r in table.records)
        record = _device_record(fields, _as_values(device, dev_id))
        new = dataclasses.replace(table, fields=fields, records=(*records, record))
        return _with_device_table(state, new)

    return edit


def remove_device(dev_id: int) -> Edit:
    """Remove device ``dev_id`` from the robot's device table (not one others sit on)."""

    def edit(state: h.RobotState) -> h.RobotState:
        name = state.robot.name
        found = _device_table(state)
        if found is None:
            raise EditError(
                f"robot {name!r} has no device table: its devices are inferred from its "
                "HAD_* modules (remove the module's settings instead)"
            )
        table = found[0]
        try:
            current = devices.parse_table(table)
        except devices.DeviceTableError as e:
            raise EditError(f"robot {name!r}: table {table.name!r} cannot be read ({e})") from None
        ids = [d.id for d in current]
        if dev_id not in ids:
            raise NotFoundError(f"robot {name!r} has no device {dev_id}")
        users = [d.id for d in current if d.base == dev_id]
        if users:
            raise EditError(f"robot {name!r}: device {users[0]} is mounted on device {dev_id}")
        records = tuple(r for r, i in zip(table.records, ids, strict=True) if i != dev_id)
        return _with_device_table(state, dataclasses.replace(table, records=records))

    return edit


def replace_devices(new: Sequence[devices.LogicalDevice]) -> Edit:
    """The robot's device table replaced by one holding exactly ``new`` (``import-urdf``).

    Its fields are :data:`devices.FIELDS` and then the free parameters' names, in
    the order the devices first give them; the table keeps its place.
    """
    extra: dict[str, str] = {}
    for d in new:
        check_text("device type", d.type, empty=False)
        for name, _value in d.params:
            folded = ini.fold(name.strip(" \t"))
            if folded in devices.FIELDS:
                raise EditError(f"device {d.id}: free parameter {name!r} is an RPD field")
            extra.setdefault(folded, name)
    fields = (*devices.FIELDS, *extra.values())

    def record(d: devices.LogicalDevice) -> tuple[str, ...]:
        values = _as_values(d, d.id)
        values.update((ini.fold(k.strip(" \t")), v) for k, v in d.params)
        return _device_record(fields, values)

    def edit(state: h.RobotState) -> h.RobotState:
        robot = state.robot
        table = OpaqueTable(
            devices.table_name(robot.name),
            fields,
            tuple(record(d) for d in new),
            robot.encoding,
            robot.name,
        )
        return _with_device_table(state, table)

    return edit


def compose(*edits: Edit) -> Edit:
    """The edits one after the other, as one edit (one changeset)."""

    def edit(state: h.RobotState) -> h.RobotState:
        for e in edits:
            state = e(state)
        return state

    return edit


def read_config(path: str) -> str:
    """Settings text from a file (``-``: standard input), as UTF-8."""
    try:
        data = sys.stdin.buffer.read() if path == "-" else Path(path).read_bytes()
    except OSError as e:
        raise InputError(Path(path), f"cannot read: {e.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(Path(path), f"is not UTF-8 text (byte {e.start})") from None
