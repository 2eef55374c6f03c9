"""6-DoF poses in MRPT's ``CPose3D`` convention, and chains of jointed devices.

MRPT documents ``CPose3D`` as a translation ``(x, y, z)`` plus "yaw, pitch,
roll" angles with rotation matrix ``R = Rz(yaw) · Ry(pitch) · Rx(roll)``: yaw
about Z, pitch about Y, roll about X, each about the already-turned axes.  A
positive pitch therefore lowers the x axis (its z component is
``-sin(pitch)``).  RPD descriptors give the angles in degrees, and so do we.

Composition is MRPT's ``a + b`` (``a ⊕ b``): ``b`` expressed in ``a``'s frame.

Everything is composed in plain floats with ``math.sin``/``math.cos`` and
turned back into angles once, at the end: a device chain must cost a few
microseconds, less than numpy's fixed overhead for one small-array call.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

__all__ = [
    "JOINTS",
    "Pose3D",
    "chain_pose",
    "compose",
    "compose_steps",
    "heading",
    "joint_motion",
    "motion_step",
]

_RAD = math.pi / 180.0

# A pose as a plain (x, y, z, yaw, pitch, roll) tuple, the unit of _compose_all.
_Step = tuple[float, float, float, float, float, float]

# The variable part of each joint kind, in the six fields' order: revolute joints
# turn by the value in degrees, prismatic ones move by it in metres.
_MOTIONS: dict[str, Callable[[float], _Step]] = {
    "x": lambda v: (v, 0.0, 0.0, 0.0, 0.0, 0.0),
    "y": lambda v: (0.0, v, 0.0, 0.0, 0.0, 0.0),
    "z": lambda v: (0.0, 0.0, v, 0.0, 0.0, 0.0),
    "yaw": lambda v: (0.0, 0.0, 0.0, v, 0.0, 0.0),
    "pitch": lambda v: (0.0, 0.0, 0.0, 0.0, v, 0.0),
    "roll": lambda v: (0.0, 0.0, 0.0, 0.0, 0.0, v),
}

#: The joint kinds :func:`joint_motion` and :func:`chain_pose` accept.
JOINTS = frozenset(_MOTIONS)

# Below this cos(pitch) a rotation counts as gimbal-locked (|pitch| within
# ~6e-9 degrees of 90).  MRPT tests |r21| + |r22| < 10·eps, which a pose composed
# to exactly 90 degrees can miss through round-off; this bound keeps such poses
# in the documented branch and moves the rebuilt matrix by at most ~1e-10.
_GIMBAL_COS = 1e-10


@dataclass(frozen=True, slots=True)
class Pose3D:
    """A pose as MRPT's ``CPose3D``: metres, and yaw/pitch/roll in DEGREES.

    The rotation is ``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (MRPT ``CPose3D``
    docs).  Angles are stored as given; :func:`compose` and :func:`chain_pose`
    return them in (-180, 180], pitch in [-90, 90].
    """

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        """``(x, y, z, yaw, pitch, roll)``, MRPT's order."""
        return (self.x, self.y, self.z, self.yaw, self.pitch, self.roll)

    def to_json(self) -> dict[str, float]:
        """The six fields as a JSON-ready dict."""
        return {
            "x": self.x,
            "y": self.y,
            "z": self.z,
            "yaw": self.yaw,
            "pitch": self.pitch,
            "roll": self.roll,
        }


def joint_motion(joint: str, value: float) -> Pose3D:
    """The variable part of a joint: ``value`` degrees about, or metres along, an axis.

    ``joint`` is ``"yaw"``, ``"pitch"``, ``"roll"`` (revolute) or ``"x"``, ``"y"``,
    ``"z"`` (prismatic); anything else raises :class:`ValueError`.
    """
    return Pose3D(*_motion(joint)(float(value)))


def compose(a: Pose3D, b: Pose3D) -> Pose3D:
    """``a ⊕ b`` (MRPT's ``CPose3D`` ``operator+``): ``b`` given in ``a``'s frame.

    Translation ``t_a + R_a t_b``, rotation ``R_a R_b``.
    """
    return _compose_all((a.as_tuple(), b.as_tuple()))


def chain_pose(links: Iterable[tuple[Pose3D, str | None, float]]) -> Pose3D:
    """The pose, in the robot frame, of the last link of a chain of devices.

    ``links`` run from the robot frame outwards, each ``(fixed pose relative to its
    base, joint kind or None, joint value)``; a device's frame is
    ``base ⊕ fixed ⊕ joint_motion(joint, value)``.  Without a joint the value is
    ignored.  An unknown joint kind raises :class:`ValueError`.
    """
    steps: list[_Step] = []
    for fixed, joint, value in links:
        steps.append(fixed.as_tuple())
        if joint is not None:
            steps.append(_motion(joint)(value))
    return _compose_all(steps)


def compose_steps(steps: Iterable[tuple[float, float, float, float, float, float]]) -> Pose3D:
    """``s1 ⊕ s2 ⊕ ...`` for poses given as ``(x, y, z, yaw, pitch, roll)`` tuples."""
    return _compose_all(steps)


def motion_step(joint: str, value: float) -> tuple[float, float, float, float, float, float]:
    """:func:`joint_motion` as a plain tuple, for :func:`compose_steps`."""
    return _motion(joint)(float(value))


def heading(p: Pose3D) -> tuple[float, float, float]:
    """The unit x axis of ``p`` in its parent frame: where a camera on ``p`` points."""
    yaw, pitch = p.yaw * _RAD, p.pitch * _RAD
    cos_pitch = math.cos(pitch)
    return (math.cos(yaw) * cos_pitch, math.sin(yaw) * cos_pitch, -math.sin(pitch))


def _motion(joint: str) -> Callable[[float], _Step]:
    try:
        return _MOTIONS[joint]
    except KeyError:
        kinds = ", ".join(sorted(JOINTS))
        raise ValueError(f"unknown joint kind {joint!r}: expected one of {kinds}") from None


def _compose_all(steps: Iterable[_Step]) -> Pose3D:
    """``s1 ⊕ s2 ⊕ ...`` as one pose.

    The frame is kept as R (r<row><col>) and t.  Each step moves t by ``R (x, y, z)``
    and right-multiplies R by Rz(yaw), Ry(pitch), Rx(roll) in turn.  Right-multiplying
    by a rotation about one axis only mixes R's other two columns, so each turn is
    six lines, and zero fields (most of a descriptor's) cost nothing.
    """
    r00 = r11 = r22 = 1.0
    r01 = r02 = r10 = r12 = r20 = r21 = 0.0
    tx = ty = tz = 0.0
    for x, y, z, yaw, pitch, roll in steps:
        if x or y or z:
            tx += r00 * x + r01 * y + r02 * z
            ty += r10 * x + r11 * y + r12 * z
            tz += r20 * x + r21 * y + r22 * z
        if yaw:  # col0' = c col0 + s col1, col1' = c col1 - s col0
            c, s = math.cos(yaw * _RAD), math.sin(yaw * _RAD)
            r00, r01 = c * r00 + s * r01, c * r01 - s * r00
            r10, r11 = c * r10 + s * r11, c * r11 - s * r10
            r20, r21 = c * r20 + s * r21, c * r21 - s * r20
        if pitch:  # col0' = c col0 - s col2, col2' = c col2 + s col0
            c, s = math.cos(pitch * _RAD), math.sin(pitch * _RAD)
            r00, r02 = c * r00 - s * r02, c * r02 + s * r00
            r10, r12 = c * r10 - s * r12, c * r12 + s * r10
            r20, r22 = c * r20 - s * r22, c * r22 + s * r20
        if roll:  # col1' = c col1 + s col2, col2' = c col2 - s col1
            c, s = math.cos(roll * _RAD), math.sin(roll * _RAD)
            r01, r02 = c * r01 + s * r02, c * r02 - s * r01
            r11, r12 = c * r11 + s * r12, c * r12 - s * r11
            r21, r22 = c * r21 + s * r22, c * r22 - s * r21

    # Angles as CPose3D::getYawPitchRoll defines them; pitch is in [-90, 90].
    cos_pitch = math.hypot(r00, r10)
    pitch = math.atan2(-r20, cos_pitch)
    if cos_pitch < _GIMBAL_COS:
        # Gimbal lock: only yaw - roll (pitch +90) or yaw + roll (pitch -90) is
        # defined.  As in MRPT, roll is forced to 0 and yaw takes it all, read from
        # R's third column, which is then (±cos, ±sin, 0) of that angle.
        roll = 0.0
        yaw = math.atan2(r12, r02) if pitch > 0 else math.atan2(-r12, -r02)
    else:
        yaw = math.atan2(r10, r00)
        # MRPT takes roll = atan2(r21, r22); near the lock both are ~cos(pitch)
        # small and round-off swamps them.  Undoing the yaw first (Rz(yaw)ᵀ R =
        # Ry(pitch) Rx(roll), whose middle row is (0, cos roll, -sin roll)) gives
        # the same angle from unit-sized entries.
        cy, sy = math.cos(yaw), math.sin(yaw)
        roll = math.atan2(sy * r02 - cy * r12, cy * r11 - sy * r01)
    # + 0.0 turns -0.0 into 0.0.
    return Pose3D(tx + 0.0, ty + 0.0, tz + 0.0, _degrees(yaw), _degrees(pitch), _degrees(roll))


def _degrees(rad: float) -> float:
    """Degrees in (-180, 180] (atan2 returns [-pi, pi]), never -0.0."""
    deg = math.degrees(rad) + 0.0
    return 180.0 if deg <= -180.0 else deg
