"""Poses in MRPT's CPose3D convention, checked by hand and against 4x4 matrices."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rpdstore.pose import JOINTS, Pose3D, chain_pose, compose, heading, joint_motion

# --- an independent reference: explicit 4x4 homogeneous matrices ----------------------

Matrix = list[list[float]]

S30 = 0.5
C30 = math.sqrt(3) / 2


def rot(axis: str, deg: float) -> Matrix:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    if axis == "x":
        return [[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]]
    if axis == "y":
        return [[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]]
    return [[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


def trans(x: float, y: float, z: float) -> Matrix:
    return [[1, 0, 0, x], [0, 1, 0, y], [0, 0, 1, z], [0, 0, 0, 1]]


def mul(*ms: Matrix) -> Matrix:
    out = trans(0, 0, 0)
    for m in ms:
        out = [[sum(out[i][k] * m[k][j] for k in range(4)) for j in range(4)] for i in range(4)]
    return out


def matrix(p: Pose3D) -> Matrix:
    """CPose3D's homogeneous matrix: T(x, y, z) · Rz(yaw) · Ry(pitch) · Rx(roll)."""
    return mul(trans(p.x, p.y, p.z), rot("z", p.yaw), rot("y", p.pitch), rot("x", p.roll))


def assert_same_matrix(a: Matrix, b: Matrix) -> None:
    flat_a = [v for row in a for v in row]
    flat_b = [v for row in b for v in row]
    assert flat_a == pytest.approx(flat_b, abs=1e-9)


def assert_same_angle(a: float, b: float) -> None:
    assert (a - b + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9), (a, b)


def assert_pose(p: Pose3D, *expected: float) -> None:
    assert p.as_tuple() == pytest.approx(expected, abs=1e-9)


# --- single poses and compose ------------------------------------------------------


def test_identity() -> None:
    assert compose(Pose3D(), Pose3D()) == Pose3D()
    assert chain_pose([]) == Pose3D()
    assert heading(Pose3D()) == (1.0, 0.0, 0.0)
    p = Pose3D(1.0, -2.0, 3.0, 10.0, 20.0, 30.0)
    assert_pose(compose(p, Pose3D()), *p.as_tuple())
    assert_pose(compose(Pose3D(), p), *p.as_tuple())


def test_pure_translations_add() -> None:
    assert_pose(compose(Pose3D(1, 2, 3), Pose3D(0.5, -1, 2)), 1.5, 1, 5, 0, 0, 0)


def test_yaw_90_turns_x_into_y() -> None:
    # Rz(90) (1, 0, 0) = (cos 90, sin 90, 0) = (0, 1, 0); the yaw carries over.
    assert_pose(compose(Pose3D(yaw=90), Pose3D(1, 0, 0)), 0, 1, 0, 90, 0, 0)
    assert heading(Pose3D(yaw=90)) == pytest.approx((0, 1, 0), abs=1e-9)


def test_positive_pitch_lowers_the_x_axis() -> None:
    # Ry(30) (1, 0, 0) = (cos 30, 0, -sin 30).
    assert_pose(compose(Pose3D(pitch=30), Pose3D(1, 0, 0)), C30, 0, -S30, 0, 30, 0)
    assert heading(Pose3D(pitch=30)) == pytest.approx((C30, 0, -S30), abs=1e-9)


def test_roll_turns_y_into_z_and_keeps_the_heading() -> None:
    # Rx(90) (0, 1, 0) = (0, cos 90, sin 90) = (0, 0, 1).
    assert_pose(compose(Pose3D(roll=90), Pose3D(0, 1, 0)), 0, 0, 1, 0, 0, 90)
    assert heading(Pose3D(roll=45)) == pytest.approx((1, 0, 0), abs=1e-9)


def test_angles_wrap_into_the_half_open_range() -> None:
    assert_pose(compose(Pose3D(yaw=170), Pose3D(yaw=20)), 0, 0, 0, -170, 0, 0)
    # sin(pi) is +1.2e-16, so atan2 lands on +180, the included end.
    assert compose(Pose3D(yaw=180), Pose3D()).yaw == pytest.approx(180.0, abs=1e-9)
    assert compose(Pose3D(yaw=-30), Pose3D(yaw=-30)).yaw == pytest.approx(-60.0, abs=1e-9)


def test_round_off_is_left_alone_but_tiny() -> None:
    # cos(90°) is 6e-17 in floating point: compose does not round it away.
    p = compose(Pose3D(yaw=90), Pose3D(1, 0, 0))
    assert abs(p.x) < 1e-15
    assert math.copysign(1.0, compose(Pose3D(yaw=-0.0), Pose3D()).yaw) == 1.0  # no -0.0


def test_as_tuple_and_json() -> None:
    p = Pose3D(1, 2, 3, 4, 5, 6)
    assert p.as_tuple() == (1, 2, 3, 4, 5, 6)
    doc = p.to_json()
    assert doc == {"x": 1, "y": 2, "z": 3, "yaw": 4, "pitch": 5, "roll": 6}
    assert Pose3D(**json.loads(json.dumps(doc))) == p


# --- joints and chains ------------------------------------------------------------


def test_joint_motion_per_kind() -> None:
    assert joint_motion("yaw", 30) == Pose3D(yaw=30)
    assert joint_motion("pitch", -5) == Pose3D(pitch=-5)
    assert joint_motion("roll", 2.5) == Pose3D(roll=2.5)
    assert joint_motion("x", 0.1) == Pose3D(x=0.1)
    assert joint_motion("y", 0.2) == Pose3D(y=0.2)
    assert joint_motion("z", -0.3) == Pose3D(z=-0.3)
    assert {"x", "y", "z", "yaw", "pitch", "roll"} == JOINTS


@pytest.mark.parametrize("kind", ["spin", "Yaw", ""])
def test_unknown_joint_is_rejected(kind: str) -> None:
    with pytest.raises(ValueError, match=f"unknown joint kind {kind!r}: expected one of"):
        joint_motion(kind, 1.0)
    with pytest.raises(ValueError, match="unknown joint kind"):
        chain_pose([(Pose3D(), "yaw", 1.0), (Pose3D(), kind, 1.0)])


def ptu_camera(pan: float, tilt: float) -> list[tuple[Pose3D, str | None, float]]:
    """PTU base at (0.2, 0, 0.5) with a pan (yaw) joint, a tilt (pitch) joint on the
    same point, and a camera 0.05 m forward of the tilt axis."""
    return [(Pose3D(0.2, 0, 0.5), "yaw", pan), (Pose3D(), "pitch", tilt), (Pose3D(0.05), None, 0)]


def test_ptu_at_rest_points_forward() -> None:
    cam = chain_pose(ptu_camera(0, 0))
    # (0.2, 0, 0.5) + (0.05, 0, 0)
    assert_pose(cam, 0.25, 0, 0.5, 0, 0, 0)
    assert heading(cam) == pytest.approx((1, 0, 0), abs=1e-9)


def test_ptu_pan_90_looks_left() -> None:
    cam = chain_pose(ptu_camera(90, 0))
    # Rz(90) (0.05, 0, 0) = (0, 0.05, 0), added to the base (0.2, 0, 0.5).
    assert_pose(cam, 0.2, 0.05, 0.5, 90, 0, 0)
    assert heading(cam) == pytest.approx((0, 1, 0), abs=1e-9)


def test_ptu_tilt_30_looks_down() -> None:
    cam = chain_pose(ptu_camera(0, 30))
    # Ry(30) (0.05, 0, 0) = (0.05 cos 30, 0, -0.05 sin 30) = (0.0433013, 0, -0.025).
    assert_pose(cam, 0.2 + 0.05 * C30, 0, 0.5 - 0.05 * S30, 0, 30, 0)
    assert heading(cam) == pytest.approx((C30, 0, -S30), abs=1e-9)


def test_ptu_pan_then_tilt() -> None:
    cam = chain_pose(ptu_camera(90, 30))
    # Rz(90) Ry(30) (0.05, 0, 0) = Rz(90) (0.0433, 0, -0.025) = (0, 0.0433, -0.025).
    assert_pose(cam, 0.2, 0.05 * C30, 0.5 - 0.05 * S30, 90, 30, 0)
    assert heading(cam) == pytest.approx((0, C30, -S30), abs=1e-9)


THREE_LINKS: list[tuple[Pose3D, str | None, float]] = [
    (Pose3D(0.3, -0.1, 0.8, 15, -10, 5), "yaw", 40),
    (Pose3D(0.02, 0.04, 0.1, -30, 25, 60), "roll", -70),
    (Pose3D(0.1, 0, -0.05, 100, 12, -135), "z", 0.25),
]


def test_three_link_chain_matches_homogeneous_matrices() -> None:
    # Reference: T·Rz·Ry·Rx per fixed pose, then the joint's own rotation or translation.
    joint_matrix = {
        "yaw": lambda v: rot("z", v),
        "roll": lambda v: rot("x", v),
        "z": lambda v: trans(0, 0, v),
    }
    reference = trans(0, 0, 0)
    for fixed, joint, value in THREE_LINKS:
        assert joint is not None
        reference = mul(reference, matrix(fixed), joint_matrix[joint](value))
    assert_same_matrix(matrix(chain_pose(THREE_LINKS)), reference)


def test_chain_pose_agrees_with_compose() -> None:
    # The fast path of chain_pose against the definition: base ⊕ fixed ⊕ joint_motion.
    expected = Pose3D()
    for fixed, joint, value in THREE_LINKS:
        assert joint is not None
        expected = compose(compose(expected, fixed), joint_motion(joint, value))
    assert_pose(chain_pose(THREE_LINKS), *expected.as_tuple())


def test_a_link_without_joint_ignores_its_value() -> None:
    assert chain_pose([(Pose3D(1, 2, 3, 4, 5, 6), None, 99.0)]) == chain_pose(
        [(Pose3D(1, 2, 3, 4, 5, 6), None, 0.0)]
    )


# --- properties -------------------------------------------------------------------

lengths = st.floats(-10, 10, allow_nan=False)
angles = st.floats(-180, 180, allow_nan=False)
poses = st.builds(Pose3D, lengths, lengths, lengths, angles, angles.map(lambda a: a / 2), angles)


@given(poses, poses)
def test_compose_is_matrix_product(a: Pose3D, b: Pose3D) -> None:
    assert_same_matrix(matrix(compose(a, b)), mul(matrix(a), matrix(b)))


@given(poses, poses, poses)
def test_compose_is_associative(a: Pose3D, b: Pose3D, c: Pose3D) -> None:
    # Angles may split differently near gimbal lock; the frames must agree.
    assert_same_matrix(matrix(compose(compose(a, b), c)), matrix(compose(a, compose(b, c))))


@given(angles, st.floats(-89, 89), angles)
def test_angles_round_trip_away_from_gimbal_lock(yaw: float, pitch: float, roll: float) -> None:
    p = compose(Pose3D(yaw=yaw, pitch=pitch, roll=roll), Pose3D())
    assert -180 < p.yaw <= 180 and -90 <= p.pitch <= 90 and -180 < p.roll <= 180
    assert_same_angle(p.yaw, yaw)
    assert p.pitch == pytest.approx(pitch, abs=1e-9)
    assert_same_angle(p.roll, roll)
    assert_same_matrix(matrix(p), matrix(Pose3D(yaw=yaw, pitch=pitch, roll=roll)))


# --- gimbal lock --------------------------------------------------------------------


def test_gimbal_lock_puts_roll_into_yaw() -> None:
    # pitch +90: R depends only on yaw - roll = 30 - 10; pitch -90: on yaw + roll = 40.
    up = compose(Pose3D(yaw=30, pitch=90, roll=10), Pose3D())
    assert_pose(up, 0, 0, 0, 20, 90, 0)
    assert_same_matrix(matrix(up), matrix(Pose3D(yaw=30, pitch=90, roll=10)))
    down = compose(Pose3D(yaw=30, pitch=-90, roll=10), Pose3D())
    assert_pose(down, 0, 0, 0, 40, -90, 0)
    assert_same_matrix(matrix(down), matrix(Pose3D(yaw=30, pitch=-90, roll=10)))


def test_gimbal_lock_reached_by_composition() -> None:
    a, b = Pose3D(1, 2, 3, 50, 45, 0), Pose3D(0.5, 0, 0, 0, 45, 20)
    p = compose(a, b)
    assert p.pitch == pytest.approx(90, abs=1e-9)
    assert p.roll == 0
    assert_same_matrix(matrix(p), mul(matrix(a), matrix(b)))


@given(angles, st.sampled_from([90.0, -90.0]), st.floats(-1e-6, 1e-6), angles)
def test_near_gimbal_lock_rebuilds_the_matrix(
    yaw: float, lock: float, offset: float, roll: float
) -> None:
    # Either side of the lock threshold, the angles must still give back the same frame.
    q = Pose3D(yaw=yaw, pitch=lock + offset, roll=roll)
    assert_same_matrix(matrix(compose(q, Pose3D())), matrix(q))
