"""A URDF's links and joints read back as logical devices (``import-urdf``), pure.

The URDF is untrusted input: it is parsed by :func:`rpdstore.importers._xml.safe_parser`
(no entities, no DTD, no network, libxml2's size limits on), and refused past
:data:`MAX_SIZE` bytes or :data:`MAX_LINKS` links before it is parsed further.

The links must form one tree (every link but one the child of exactly one
joint).  Its root is the robot frame; every other link becomes a device:

* its joint's ``<origin xyz rpy>`` is the device's pose relative to its base
  (radians turned into degrees), its base the device of the joint's parent link
  (none for the root), and a device that others sit on is a chaining point;
* ``fixed``: no joint; ``revolute``/``continuous`` about +z, +y, +x: a ``yaw``,
  ``pitch``, ``roll`` joint; ``prismatic`` along +x, +y, +z: an ``x``, ``y``,
  ``z`` joint.  Any other type or axis (``floating``, ``planar``, an axis
  ``0 0 -1`` or a tilted one) has no RPD equivalent: the file is refused, naming
  the joint.
* id, type, module, alias and free parameters come from the link's
  ``<rpdstore:device>`` (``export-ros`` writes it), and the pose too, exactly as
  written there, if the joint's origin still says what that pose says (so a
  round trip loses no digit to degrees -> radians -> degrees).  A link without
  one is numbered after the largest id taken, its type its name (less a
  ``_<digits>`` suffix, which gives the id when it is free), and its joint's
  ``<limit>`` its free parameters ``lower``/``upper`` (degrees of a revolute
  joint, metres of a prismatic one), ``effort`` and ``velocity``: what the
  export writes a ``<limit>`` from.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass

from lxml import etree

from rpdstore.devices import MAX_ID, LogicalDevice
from rpdstore.errors import InputError
from rpdstore.importers._xml import safe_parser
from rpdstore.pose import Pose3D
from rpdstore.ros_urdf import NAMESPACE, number

__all__ = ["MAX_LINKS", "MAX_SIZE", "read_urdf"]

#: Bytes a URDF may hold (a robot with thousands of links is well under a megabyte).
MAX_SIZE = 16 * 2**20
#: Links a URDF may hold.
MAX_LINKS = 10_000
_AXES: dict[tuple[str, tuple[float, ...]], str] = {
    ("revolute", (0.0, 0.0, 1.0)): "yaw",
    ("revolute", (0.0, 1.0, 0.0)): "pitch",
    ("revolute", (1.0, 0.0, 0.0)): "roll",
    ("prismatic", (1.0, 0.0, 0.0)): "x",
    ("prismatic", (0.0, 1.0, 0.0)): "y",
    ("prismatic", (0.0, 0.0, 1.0)): "z",
}
_SUFFIX = re.compile(r"(.+)_([0-9]{1,10})")
_DEVICE = f"{{{NAMESPACE}}}device"
_PARAM = f"{{{NAMESPACE}}}param"


@dataclass(frozen=True, slots=True)
class _Joint:
    name: str
    parent: str
    child: str
    kind: str | None
    pose: Pose3D
    origin: tuple[str, str]  # xyz and rpy as written (normalised by number())
    #: From ``<limit>``: lower/upper (degrees of a revolute joint, metres of a prismatic
    #: one), effort, velocity, as the device's free parameters the export reads.
    limits: tuple[tuple[str, str], ...] = ()


def _floats(text: str | None, n: int, what: str) -> tuple[float, ...]:
    parts = (text or "").split() or ["0"] * n
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ValueError(f"{what} {text!r} is not {n} finite numbers")
    return values


def _parse(data: bytes, path: str) -> etree._Element:
    if len(data) > MAX_SIZE:
        raise InputError(path, f"holds {len(data):,} bytes, over the limit of {MAX_SIZE:,}")
    try:
        root = etree.fromstring(data, safe_parser())
    except etree.XMLSyntaxError as e:
        raise InputError(path, f"not well-formed XML: {e.msg}", line=e.lineno) from None
    if root is None or root.tag != "robot":
        raise InputError(path, "not a URDF: its root element is not <robot>")
    return root


def _joint(el: etree._Element) -> _Joint:
    name = el.get("name") or "?"
    kind = el.get("type") or ""
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise ValueError(f"joint {name!r} lacks <parent link> or <child link>")
    at = el.find("origin")
    xyz = _floats(at.get("xyz") if at is not None else None, 3, f"joint {name!r}: origin xyz")
    rpy = _floats(at.get("rpy") if at is not None else None, 3, f"joint {name!r}: origin rpy")
    joint: str | None = None
    if kind != "fixed":
        base = "revolute" if kind in ("revolute", "continuous") else kind
        axis_el = el.find("axis")
        axis = _floats(axis_el.get("xyz") if axis_el is not None else "1 0 0", 3, "axis")
        joint = _AXES.get((base, axis))
        if joint is None:
            raise ValueError(
                f"joint {name!r}: type {kind!r} with axis {' '.join(map(number, axis))} has no"
                " RPD joint (fixed, or revolute/continuous/prismatic along +x, +y or +z)"
            )
    pose = Pose3D(*xyz, *(math.degrees(a) for a in reversed(rpy)))
    written = (" ".join(map(number, xyz)), " ".join(map(number, rpy)))
    limits = _limits(el.find("limit"), kind, name)
    return _Joint(
        name, str(parent.get("link")), str(child.get("link")), joint, pose, written, limits
    )


def _limits(el: etree._Element | None, kind: str, joint: str) -> tuple[tuple[str, str], ...]:
    """A joint's ``<limit>`` as free parameters (see :class:`_Joint`)."""
    if el is None or kind not in ("revolute", "prismatic", "continuous"):
        return ()
    out: list[tuple[str, str]] = []
    for name in ("lower", "upper", "effort", "velocity"):
        text = el.get(name)
        if text is None or (kind == "continuous" and name in ("lower", "upper")):
            continue
        (value,) = _floats(text, 1, f"joint {joint!r}: limit {name}")
        if kind == "revolute" and name in ("lower", "upper"):
            value = math.degrees(value)
        out.append((name, number(value)))
    return tuple(out)


def _rpd(link: etree._Element) -> etree._Element | None:
    return link.find(_DEVICE)


def _kept_pose(rpd: etree._Element | None, joint: _Joint) -> Pose3D:
    """The pose ``<rpdstore:device pose>`` gives, if the joint's origin still agrees."""
    if rpd is None or rpd.get("pose") is None:
        return joint.pose
    try:
        kept = Pose3D(*_floats(rpd.get("pose"), 6, "pose"))
    except ValueError:
        return joint.pose
    xyz = " ".join(number(v) for v in (kept.x, kept.y, kept.z))
    rpy = " ".join(number(math.radians(v)) for v in (kept.roll, kept.pitch, kept.yaw))
    return kept if (xyz, rpy) == joint.origin else joint.pose


def _id(text: str | None) -> int | None:
    if text is None or not text.isascii() or not text.isdigit() or int(text) > MAX_ID:
        return None
    return int(text)


def _devices(root: etree._Element) -> tuple[LogicalDevice, ...]:
    links = {str(el.get("name")): el for el in root.iterfind("link") if el.get("name")}
    if len(links) > MAX_LINKS:
        raise ValueError(f"{len(links):,} links, over the limit of {MAX_LINKS:,}")
    joints: dict[str, _Joint] = {}
    for el in root.iterfind("joint"):
        j = _joint(el)
        for end in (j.parent, j.child):
            if end not in links:
                raise ValueError(f"joint {j.name!r}: no link {end!r}")
        if j.child in joints:
            raise ValueError(f"link {j.child!r} is the child of two joints")
        joints[j.child] = j
    roots = [n for n in links if n not in joints]
    if len(roots) != 1:
        listed = ", ".join(repr(n) for n in roots[:5]) or "none"
        raise ValueError(f"links form no single tree: {len(roots)} roots ({listed})")
    _reach_root(roots[0], joints)
    order = [n for n in links if n != roots[0]]  # as the URDF lists them: table order
    ids = _assign_ids(order, links)
    parents = {joints[n].parent for n in order}
    out: list[LogicalDevice] = []
    for name in order:
        j, rpd = joints[name], _rpd(links[name])
        kind = rpd.get("type") if rpd is not None else None
        if not kind:
            m = _SUFFIX.fullmatch(name)
            kind = m.group(1) if m else name
        module = rpd.get("module") if rpd is not None else None
        alias = rpd.get("alias") if rpd is not None else None
        params = (
            tuple(
                (str(p.get("name")), p.get("value") or "")
                for p in rpd.iterfind(_PARAM)
                if p.get("name")
            )
            if rpd is not None
            else ()
        )
        if rpd is None:  # a URDF from ROS tools: its joint limits as the export reads them
            params = j.limits
        out.append(
            LogicalDevice(
                id=ids[name],
                type=kind,
                pose=_kept_pose(rpd, j),
                base=None if j.parent == roots[0] else ids[j.parent],
                chaining=name in parents or (rpd is not None and rpd.get("chaining") == "1"),
                joint=j.kind,
                module=module or None,
                alias=(alias or "0") if module else (alias or None),
                params=params,
            )
        )
    return tuple(out)


def _reach_root(root: str, joints: dict[str, _Joint]) -> None:
    """Every link's chain of parents ends at ``root``: the joints hold no loop."""
    done = {root}
    for start in joints:
        seen: list[str] = []
        at = start
        while at not in done:
            if at in seen:
                raise ValueError(f"the joints form a loop through link {at!r}")
            seen.append(at)
            at = joints[at].parent
        done.update(seen)


def _assign_ids(order: Sequence[str], links: dict[str, etree._Element]) -> dict[str, int]:
    ids: dict[str, int] = {}
    taken: set[int] = set()
    for name in order:  # ids <rpdstore:device> gives
        rpd = _rpd(links[name])
        i = _id(rpd.get("id")) if rpd is not None else None
        if i is not None and i not in taken:
            ids[name] = i
            taken.add(i)
    for name in order:  # then a free _<digits> suffix
        m = _SUFFIX.fullmatch(name)
        i = _id(m.group(2)) if m else None
        if name not in ids and i is not None and i not in taken:
            ids[name] = i
            taken.add(i)
    for name in order:  # then the next ids
        if name not in ids:
            ids[name] = i = max(taken, default=0) + 1
            if i > MAX_ID:
                raise ValueError(f"link {name!r}: no device id left below {MAX_ID}")
            taken.add(i)
    return ids


def read_urdf(data: bytes, path: str | os.PathLike[str] = "<urdf>") -> tuple[LogicalDevice, ...]:
    """The devices a URDF describes (module doc); an :class:`InputError` for a bad one."""
    shown = os.fspath(path)
    root = _parse(data, shown)
    try:
        devices = _devices(root)
    except ValueError as e:
        raise InputError(shown, str(e)) from None
    return devices
