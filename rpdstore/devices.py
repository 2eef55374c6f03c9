"""Logical devices: what a robot carries, where it sits, and which module drives it.

After BABEL's RPD_Server, a *logical device* has a numeric id, a type (sonar,
laser, camera, ptu, …), whether other devices may be mounted on it (a
*chaining point*), the id of the device it is mounted on (none: the robot
frame), a 6-DoF pose relative to that base in MRPT's ``CPose3D`` convention,
the module and alias that implement it (the *physical device*: its driver
settings are that module's config), optional joint, and free parameters.

Source of truth, in this order:

1. The robot's table ``<robot>:RPD_logical_devices``, one record per device.
   Fields (names compare ASCII-case-insensitively, in any order):

   ========== ===========================================================
   id         required; an integer from 0 to 2^31 - 1, unique in the table
   type       required; free text, compared case-insensitively
   chaining   1/0, true/false, yes/no (empty: 0): devices may sit on it
   base       id of the device it is mounted on; empty: the robot frame
   x y z      metres, relative to the base (empty: 0)
   yaw pitch roll  degrees, relative to the base (empty: 0)
   joint      empty (fixed), or the variable part given at query time:
              yaw / pitch / roll (revolute, degrees), x / y / z (prismatic,
              metres), applied after the fixed pose
   module     the module implementing it, e.g. HAD_LASER
   alias      that module's alias (empty: "0", as getSettingsForModule)
   ========== ===========================================================

   Every other field is a free parameter of the device (an empty value: not
   set).  The table itself is kept verbatim like any other table, so it
   round-trips byte for byte; the ``logical_device`` rows are derived from it.
   A table this module cannot read (a missing field, a bad number, a repeated
   id, a base that is not a chaining point, a cycle…) stays as it is, the
   import warns, and the inventory is inferred as if it were absent.

2. Otherwise the robot's ``HAD_*`` module tables: one device per table,
   typed by :data:`MODULE_TYPES` (``HAD_FOO`` not listed: type ``foo``),
   mounted on the robot frame, numbered 1, 2, … in table order, posed by the
   ``pose_x``/``pose_y``/``pose_z`` (metres) and ``pose_yaw``/``pose_pitch``/
   ``pose_roll`` keys of the first section that has any (degrees as MRPT
   sensors read them; a ``_deg`` or ``_rad`` suffix says the unit), and marked
   ``inferred``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from rpdstore import ini
from rpdstore.model import OpaqueTable, Robot
from rpdstore.pose import Pose3D

#: Table suffix of a robot's device list: ``<robot>:RPD_logical_devices``.
TABLE = "RPD_logical_devices"

#: ``HAD_*`` module (upper case) -> device type, for inferred inventories.
MODULE_TYPES: dict[str, str] = {
    "HAD_SONAR": "sonar",
    "HAD_SONARS": "sonar",
    "HAD_IR": "infrared",
    "HAD_INFRARED": "infrared",
    "HAD_LASER": "laser",
    "HAD_CAMERA": "camera",
    "HAD_STEREO_CAMERA": "camera",
    "HAD_PTU": "ptu",
    "HAD_ARM": "arm",
    "HAD_BASE": "mobile_base",
    "HAD_MOBILE_BASE": "mobile_base",
    "HAD_GPS": "gps",
    "HAD_IMU": "imu",
    "HAD_ODOMETRY": "odometry",
    "HAD_BATTERY": "battery",
    "HAD_BUMPER": "bumper",
    "HAD_BUMPERS": "bumper",
    "HAD_JOYSTICK": "joystick",
}
#: Inferred devices of these types are chaining points (things get mounted on them).
CHAINING_TYPES = frozenset({"ptu", "arm", "mobile_base"})
JOINTS = ("yaw", "pitch", "roll", "x", "y", "z")
#: The largest device id: ``logical_device.device_id`` is a 32-bit INTEGER, and
#: PostgreSQL would refuse a larger one, failing the whole import with it.
MAX_ID = 2**31 - 1

_KNOWN = ("id", "type", "chaining", "base", "x", "y", "z", "yaw", "pitch", "roll")
_TEXT = ("joint", "module", "alias")
#: The fields a device table rpdstore writes has, in this order.
FIELDS = _KNOWN + _TEXT
_TRUE = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False, "": False}


@dataclass(frozen=True, slots=True)
class LogicalDevice:
    id: int
    type: str
    pose: Pose3D  # relative to the base (or the robot frame)
    base: int | None = None
    chaining: bool = False
    joint: str | None = None
    module: str | None = None
    alias: str | None = None
    params: tuple[tuple[str, str], ...] = ()
    inferred: bool = False

    def to_json(self) -> dict[str, object]:
        return {
            "id": self.id,
            "type": self.type,
            "base": self.base,
            "chaining": self.chaining,
            "pose": self.pose.to_json(),
            "joint": self.joint,
            "module": self.module,
            "alias": self.alias,
            "params": dict(self.params),
            "inferred": self.inferred,
        }


class DeviceTableError(ValueError):
    """A device table this module cannot read: the reason, in a few words."""


def table_name(robot: str) -> str:
    return f"{robot}:{TABLE}"


def device_table(robot: str, tables: Iterable[OpaqueTable]) -> OpaqueTable | None:
    """The robot's device table among its tables, if it has one."""
    want = table_name(robot)
    return next((t for t in tables if t.name == want), None)


def _float(value: str, field: str, n: int) -> float:
    text = value.strip(" \t")
    if not text:
        return 0.0
    x = ini.number(text)
    if x is None:
        raise DeviceTableError(f"record {n}: {field} {value!r} is not a number")
    return x


def parse_table(table: OpaqueTable) -> tuple[LogicalDevice, ...]:
    """The devices of a ``<robot>:RPD_logical_devices`` table, or DeviceTableError."""
    lowered = [ini.fold(f.strip(" \t")) for f in table.fields]
    if len(set(lowered)) != len(lowered):
        raise DeviceTableError("repeated field names")
    missing = [f for f in ("id", "type") if f not in lowered]
    if missing:
        raise DeviceTableError(f"no field {' or '.join(missing)}")
    index = {f: i for i, f in enumerate(lowered)}
    free = [(table.fields[i], i) for i, f in enumerate(lowered) if f not in _KNOWN + _TEXT]
    devices: list[LogicalDevice] = []
    seen: set[int] = set()
    for n, rec in enumerate(table.records, 1):

        def get(field: str, rec: tuple[str, ...] = rec) -> str:
            i = index.get(field)
            return rec[i] if i is not None else ""

        raw_id = get("id").strip(" \t")
        if not raw_id.isascii() or not raw_id.isdigit():
            raise DeviceTableError(f"record {n}: id {raw_id!r} is not a non-negative integer")
        dev_id = int(raw_id)
        if dev_id > MAX_ID:
            raise DeviceTableError(f"record {n}: id {dev_id} is above {MAX_ID}")
        if dev_id in seen:
            raise DeviceTableError(f"record {n}: id {dev_id} repeated")
        seen.add(dev_id)
        kind = get("type").strip(" \t")
        if not kind:
            raise DeviceTableError(f"record {n}: empty type")
        chaining = _TRUE.get(ini.fold(get("chaining").strip(" \t")))
        if chaining is None:
            raise DeviceTableError(f"record {n}: chaining {get('chaining')!r} is not 1/0")
        raw_base = get("base").strip(" \t")
        if raw_base and not (raw_base.isascii() and raw_base.isdigit()):
            raise DeviceTableError(f"record {n}: base {raw_base!r} is not a device id")
        joint = ini.fold(get("joint").strip(" \t")) or None
        if joint is not None and joint not in JOINTS:
            raise DeviceTableError(
                f"record {n}: joint {get('joint')!r} is not one of {', '.join(JOINTS)}"
            )
        x, y, z, yaw, pitch, roll = (
            _float(get(f), f, n) for f in ("x", "y", "z", "yaw", "pitch", "roll")
        )
        module = get("module").strip(" \t") or None
        alias = get("alias").strip(" \t")
        devices.append(
            LogicalDevice(
                id=dev_id,
                type=kind,
                pose=Pose3D(x, y, z, yaw, pitch, roll),
                base=int(raw_base) if raw_base else None,
                chaining=chaining,
                joint=joint,
                module=module,
                alias=(alias or "0") if module is not None else (alias or None),
                params=tuple((name, rec[i]) for name, i in free if rec[i] != ""),
            )
        )
    _check_chains(devices)
    return tuple(devices)


def _check_chains(devices: Sequence[LogicalDevice]) -> None:
    by_id = {d.id: d for d in devices}
    for d in devices:
        if d.base is None:
            continue
        base = by_id.get(d.base)
        if base is None:
            raise DeviceTableError(f"device {d.id}: base {d.base} is no device of the table")
        if not base.chaining:
            raise DeviceTableError(f"device {d.id}: base {d.base} is not a chaining point")
        seen = {d.id}
        step: LogicalDevice | None = base
        while step is not None:
            if step.id in seen:
                raise DeviceTableError(f"device {d.id}: its chain of bases loops")
            seen.add(step.id)
            step = by_id.get(step.base) if step.base is not None else None


def module_type(module: str) -> str | None:
    """The device type of a ``HAD_*`` module, or None for other modules."""
    upper = module.upper()
    if not upper.startswith("HAD_") or len(upper) == 4:
        return None
    return MODULE_TYPES.get(upper, upper[4:].lower())


_POSE_KEYS = {
    "pose_x": (0, 1.0),
    "pose_y": (1, 1.0),
    "pose_z": (2, 1.0),
    "pose_yaw": (3, 1.0),
    "pose_pitch": (4, 1.0),
    "pose_roll": (5, 1.0),
}
for _axis in ("yaw", "pitch", "roll"):
    _POSE_KEYS[f"pose_{_axis}_deg"] = (_POSE_KEYS[f"pose_{_axis}"][0], 1.0)
    _POSE_KEYS[f"pose_{_axis}_rad"] = (_POSE_KEYS[f"pose_{_axis}"][0], 180.0 / math.pi)


def pose_from_entries(rows: Iterable[ini.Row]) -> Pose3D:
    """The pose given by ``pose_*`` keys of the first section holding any."""
    values = [0.0] * 6
    section: str | None = None
    for _line, sect, key, _value, num in rows:
        # Most keys are not pose keys: a cheap look at the shape first (hot at import).
        if len(key) < 6 or key[4] != "_":
            continue
        slot = _POSE_KEYS.get(key.lower())
        if slot is None:
            continue
        if section is None:
            section = ini.fold(sect)
        elif ini.fold(sect) != section:
            continue
        if num is not None:
            values[slot[0]] = num * slot[1]
    return Pose3D(*values)


def infer(robot: Robot, parsed: Sequence[Sequence[ini.Row]]) -> tuple[LogicalDevice, ...]:
    """Devices from the robot's ``HAD_*`` tables; ``parsed[i]``: rows of settings ``i``."""
    out: list[LogicalDevice] = []
    for s, rows in zip(robot.settings, parsed, strict=True):
        kind = module_type(s.module)
        if kind is None:
            continue
        out.append(
            LogicalDevice(
                id=len(out) + 1,
                type=kind,
                pose=pose_from_entries(rows),
                chaining=kind in CHAINING_TYPES,
                module=s.module,
                alias=s.alias,
                inferred=True,
            )
        )
    return tuple(out)


def robot_devices(
    robot: Robot, tables: Iterable[OpaqueTable], parsed: Sequence[Sequence[ini.Row]]
) -> tuple[tuple[LogicalDevice, ...], str | None]:
    """The robot's devices, and why its device table was not used (None: fine or absent)."""
    table = device_table(robot.name, tables)
    if table is not None:
        try:
            return parse_table(table), None
        except DeviceTableError as e:
            problem = f"table {table.name!r}: {e}; inventory inferred from its HAD_* modules"
            return infer(robot, parsed), problem
    return infer(robot, parsed), None
