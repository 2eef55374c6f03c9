"""A robot's logical devices as a URDF (and its static transforms), pure.

What a ROS 2 ``robot_state_publisher`` needs of an RPD robot:

* ``base_link``: the robot frame.  Its visual and collision geometry is the
  bounding box of the ``shape_2D`` footprint, :data:`FOOTPRINT_HEIGHT` thick,
  standing on z = 0 (a box every URDF tool draws and collides with; the
  footprint's exact polygon travels in ``<rpdstore:footprint x="…" y="…"/>``).
  A robot without a readable footprint gets a ``base_link`` without geometry.
* one link per logical device, named :func:`link_name` (``<type>_<id>``:
  ``laser_3``), and one joint per device (``<link>_joint``) from the link of its
  base (or ``base_link``) to it, with ``<origin xyz rpy>`` the device's pose
  relative to its base: metres, and the angles in radians (MRPT's CPose3D
  R = Rz(yaw)·Ry(pitch)·Rx(roll) is URDF's rpy).
* the joint's type from the device's: ``fixed`` without a joint; ``yaw``,
  ``pitch``, ``roll`` turn about the device frame's z, y, x axis: ``continuous``,
  or ``revolute`` when the device's free parameters ``lower`` and ``upper``
  (degrees) bound it; ``x``, ``y``, ``z`` slide along that axis: ``prismatic``
  with ``lower``/``upper`` (metres) or ±:data:`PRISMATIC_RANGE`.  URDF moves a
  joint after its origin, as ``logical_device_pose`` does: a joint value of v
  degrees is v·π/180 rad of the URDF joint, of v metres v metres.
* each device's RPD fields (id, type, chaining, joint, module, alias, its pose
  in degrees as written) and free parameters in ``<rpdstore:device>`` inside
  its link, a namespaced element URDF parsers ignore; ``import-urdf`` reads it
  back, so a round trip keeps every field exactly.

Text that XML 1.0 cannot hold (control characters, lone surrogates) is written
as ``\\uXXXX`` in attribute values.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

from rpdstore.devices import LogicalDevice
from rpdstore.model import Shape2D
from rpdstore.ros_params import typed, yaml_string

__all__ = [
    "FOOTPRINT_HEIGHT",
    "NAMESPACE",
    "PRISMATIC_RANGE",
    "link_name",
    "number",
    "static_transforms",
    "urdf",
]

#: The namespace of the RPD fields kept in a URDF (an identifier, never fetched).
NAMESPACE = "urn:rpdstore:urdf:1"
#: Metres: the thickness of base_link's footprint box.
FOOTPRINT_HEIGHT = 0.01
#: Metres: how far a prismatic joint without ``lower``/``upper`` may slide either way.
PRISMATIC_RANGE = 1000.0
BASE_LINK = "base_link"
#: Joint kind -> (URDF axis, rotary).
AXES = {
    "yaw": ("0 0 1", True),
    "pitch": ("0 1 0", True),
    "roll": ("1 0 0", True),
    "x": ("1 0 0", False),
    "y": ("0 1 0", False),
    "z": ("0 0 1", False),
}
_LINK_CHARS = re.compile(r"[^A-Za-z0-9_]")
# XML 1.0's Char, less what an attribute value must escape.
_XML_OK = re.compile(r'[^\t\n\r -\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]|[&<>"\t\n\r]')
_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}
_ENTITIES.update({c: f"&#{ord(c)};" for c in "\t\n\r"})


def link_name(device: LogicalDevice) -> str:
    """``<type>_<id>``, the type's characters other than ``[A-Za-z0-9_]`` as ``_``.

    Distinct for distinct ids: the part after the last ``_`` is the id.
    """
    return f"{_LINK_CHARS.sub('_', device.type)}_{device.id}"


def attr(text: str) -> str:
    """``text`` as an XML attribute value (quotes included)."""

    def escape(m: re.Match[str]) -> str:
        c = m.group()
        return _ENTITIES.get(c) or f"\\u{ord(c):04x}"

    return f'"{_XML_OK.sub(escape, text)}"'


def number(x: float) -> str:
    """A float as URDF text: exact (``repr``), ``0`` for zero, ``1`` for one."""
    if x == 0:
        return "0"
    return str(int(x)) if x == int(x) and abs(x) < 1e15 else repr(x)


def origin(device: LogicalDevice) -> str:
    p = device.pose
    xyz = " ".join(number(v) for v in (p.x, p.y, p.z))
    rpy = " ".join(number(math.radians(v)) for v in (p.roll, p.pitch, p.yaw))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _param(device: LogicalDevice, name: str) -> float | None:
    for k, v in device.params:
        if k.strip(" \t").lower() == name:
            try:
                x = float(v)
            except ValueError:
                return None
            return x if math.isfinite(x) else None
    return None


def _joint(device: LogicalDevice, parent: str, child: str) -> list[str]:
    kind = device.joint
    head = f"  <joint name={attr(child + '_joint')} type="
    body = [
        f"    <parent link={attr(parent)}/>",
        f"    <child link={attr(child)}/>",
        f"    {origin(device)}",
    ]
    if kind is None:
        return [head + '"fixed">', *body, "  </joint>"]
    axis, rotary = AXES[kind]
    lower, upper = _param(device, "lower"), _param(device, "upper")
    bounded = lower is not None and upper is not None and lower <= upper
    body.append(f'    <axis xyz="{axis}"/>')
    if rotary and not bounded:
        return [head + '"continuous">', *body, "  </joint>"]
    if bounded:
        assert lower is not None and upper is not None
        lo, hi = (math.radians(lower), math.radians(upper)) if rotary else (lower, upper)
    else:
        lo, hi = -PRISMATIC_RANGE, PRISMATIC_RANGE
    effort = _param(device, "effort") or 0.0
    velocity = _param(device, "velocity") or 0.0
    body.append(
        f'    <limit lower="{number(lo)}" upper="{number(hi)}"'
        f' effort="{number(effort)}" velocity="{number(velocity)}"/>'
    )
    return [head + ('"revolute">' if rotary else '"prismatic">'), *body, "  </joint>"]


def _device(device: LogicalDevice) -> list[str]:
    p = device.pose
    fields = [
        f"id={attr(str(device.id))}",
        f"type={attr(device.type)}",
        f'chaining="{int(device.chaining)}"',
        f"pose={attr(' '.join(repr(v) for v in p.as_tuple()))}",
    ]
    for name, value in (
        ("joint", device.joint),
        ("module", device.module),
        ("alias", device.alias),
    ):
        if value is not None:
            fields.append(f"{name}={attr(value)}")
    if device.inferred:
        fields.append('inferred="1"')
    head = f"    <rpdstore:device {' '.join(fields)}"
    if not device.params:
        return [head + "/>"]
    params = [f"      <rpdstore:param name={attr(k)} value={attr(v)}/>" for k, v in device.params]
    return [head + ">", *params, "    </rpdstore:device>"]


def _footprint(shape: Shape2D) -> list[str]:
    xs, ys = shape.x, shape.y
    points = [
        f"    <rpdstore:footprint x={attr(' '.join(map(repr, xs)))}"
        f" y={attr(' '.join(map(repr, ys)))}/>"
    ]
    sx, sy = max(xs) - min(xs), max(ys) - min(ys)
    if not (sx > 0 and sy > 0 and math.isfinite(sx) and math.isfinite(sy)):
        return points
    cx, cy = (max(xs) + min(xs)) / 2, (max(ys) + min(ys)) / 2
    at = f'<origin xyz="{number(cx)} {number(cy)} {number(FOOTPRINT_HEIGHT / 2)}" rpy="0 0 0"/>'
    box = f'<geometry><box size="{number(sx)} {number(sy)} {number(FOOTPRINT_HEIGHT)}"/></geometry>'
    return [
        f"    <visual>{at}{box}</visual>",
        f"    <collision>{at}{box}</collision>",
        *points,
    ]


def urdf(robot: str, devices: Sequence[LogicalDevice], shape: Shape2D | None) -> str:
    """The robot's URDF (module doc).  ``devices`` must form a valid chain (as stored)."""
    by_id = {d.id: d for d in devices}
    lines = [
        '<?xml version="1.0" encoding="utf-8"?>',
        "<!-- Written by rpdstore (export-ros) from the robot's RPD logical devices. -->",
        f'<robot name={attr(robot)} xmlns:rpdstore="{NAMESPACE}">',
    ]
    base = [f"  <link name={attr(BASE_LINK)}>"]
    if shape is not None:
        base += _footprint(shape)
    lines += [*base, "  </link>"] if len(base) > 1 else [f"  <link name={attr(BASE_LINK)}/>"]
    for d in devices:
        lines += [f"  <link name={attr(link_name(d))}>", *_device(d), "  </link>"]
    for d in devices:
        parent = BASE_LINK if d.base is None else link_name(by_id[d.base])
        lines += _joint(d, parent, link_name(d))
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def static_transforms(robot: str, devices: Sequence[LogicalDevice]) -> str:
    """The fixed devices' transforms as YAML, for robots without robot_state_publisher.

    One entry per device without a joint whose chain of bases holds no joint either
    (a device on a moving joint moves), each relative to its parent frame, in the
    arguments ``static_transform_publisher`` takes: ``--x --y --z --roll --pitch
    --yaw`` (radians) ``--frame-id --child-frame-id``.
    """
    by_id = {d.id: d for d in devices}

    def moves(d: LogicalDevice) -> bool:
        step: LogicalDevice | None = d
        while step is not None:
            if step.joint is not None:
                return True
            step = by_id.get(step.base) if step.base is not None else None
        return False

    lines = [
        f"# rpdstore: robot {yaml_string(robot)}: the transforms of its static devices,",
        "# each as: ros2 run tf2_ros static_transform_publisher --x X --y Y --z Z",
        "#   --roll R --pitch P --yaw Y --frame-id PARENT --child-frame-id CHILD",
    ]
    static = [d for d in devices if not moves(d)]
    if not static:
        return "\n".join([*lines, "static_transforms: []"]) + "\n"
    lines.append("static_transforms:")
    for d in static:
        p = d.pose
        parent = BASE_LINK if d.base is None else link_name(by_id[d.base])
        lines += [
            f"  - frame_id: {yaml_string(parent)}",
            f"    child_frame_id: {yaml_string(link_name(d))}",
            f"    device: {d.id}",
            *(
                f"    {k}: {_yaml_float(v)}"
                for k, v in (
                    ("x", p.x),
                    ("y", p.y),
                    ("z", p.z),
                    ("roll", math.radians(p.roll)),
                    ("pitch", math.radians(p.pitch)),
                    ("yaw", math.radians(p.yaw)),
                )
            ),
        ]
    return "\n".join(lines) + "\n"


def _yaml_float(x: float) -> str:
    return typed("", x)  # not an integer's text: always a double
