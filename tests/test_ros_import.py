"""import-urdf: a URDF's links and joints as a robot's logical devices, and back.

A round trip device table -> URDF -> device table is the identity on poses
(hypothesis); a URDF written by other tools (no ``<rpdstore:device>``) gives
the same frames; a bad or hostile URDF is one line, and the store is unchanged.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from helpers import ok, one_error
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from rpdstore.cli import app
from rpdstore.devices import LogicalDevice
from rpdstore.errors import InputError, NotFoundError
from rpdstore.pose import Pose3D
from rpdstore.ros_urdf import urdf
from rpdstore.ros_urdf_read import MAX_SIZE, read_urdf
from rpdstore.store import Store

_JOINTS = st.sampled_from([None, None, "yaw", "pitch", "roll", "x", "y", "z"])
_LENGTH = st.floats(-100, 100, allow_nan=False)
_ANGLE = st.one_of(st.floats(-180, 180, allow_nan=False), st.sampled_from([90.0, -90.0, 180.0]))


@st.composite
def device_tables(draw: st.DrawFn) -> tuple[LogicalDevice, ...]:
    """1 to 8 devices with distinct ids, each on the robot frame or an earlier device."""
    n = draw(st.integers(1, 8))
    ids = draw(st.lists(st.integers(0, 2**31 - 1), min_size=n, max_size=n, unique=True))
    bases = [draw(st.sampled_from([None, *ids[:i]])) for i in range(n)]
    out = []
    for i, dev in enumerate(ids):
        pose = Pose3D(*(draw(_LENGTH) for _ in range(3)), *(draw(_ANGLE) for _ in range(3)))
        module = draw(st.sampled_from([None, "HAD_LASER", "HAD_PTU"]))
        out.append(
            LogicalDevice(
                id=dev,
                type=draw(st.sampled_from(["laser", "ptu", "arm link", "cam-1"])),
                pose=pose,
                base=bases[i],
                chaining=dev in bases,
                joint=draw(_JOINTS),
                module=module,
                alias=draw(st.sampled_from(["0", "1"])) if module else None,
                params=tuple(draw(st.sampled_from([(), (("label", 'a <b> & "c"'),)]))),
            )
        )
    return tuple(out)


@settings(max_examples=150, deadline=None)
@given(device_tables())
def test_round_trip_is_the_identity(devices: tuple[LogicalDevice, ...]) -> None:
    back = read_urdf(urdf("R", devices, None).encode())
    assert back == devices


# Attribute values escape '>': a tag ends at the first one.
_RPD = re.compile(r"\s*<rpdstore:device[^>]*(/>|[^/]>.*?</rpdstore:device>)", re.S)


@settings(max_examples=100, deadline=None)
@given(device_tables())
def test_a_plain_urdf_gives_the_same_frames(devices: tuple[LogicalDevice, ...]) -> None:
    """Without the RPD fields (another tool's URDF): poses from the origins, to rounding."""
    plain = _RPD.sub("", urdf("R", devices, None))
    assert "rpdstore:device" not in plain
    back = read_urdf(plain.encode())
    assert [(d.base is None, d.joint) for d in back] == [(d.base is None, d.joint) for d in devices]
    for a, b in zip(back, devices, strict=True):
        assert a.type == re.sub(r"[^A-Za-z0-9_]", "_", b.type)
        for x, y in zip(a.pose.as_tuple(), b.pose.as_tuple(), strict=True):
            assert math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-12)


URDF_HEAD = '<?xml version="1.0"?>\n<robot name="r">'


def _joint(name: str, parent: str, child: str, kind: str = "fixed", extra: str = "") -> str:
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
        f'<child link="{child}"/>{extra}</joint>'
    )


BAD = {
    "not XML": ("<robot", "not well-formed XML"),
    "not a robot": ("<model/>", "its root element is not <robot>"),
    "external entity": (
        '<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot name="&x;"/>',
        "external entity",
    ),
    "two roots": (f'{URDF_HEAD}<link name="a"/><link name="b"/></robot>', "2 roots"),
    "a loop": (
        f'{URDF_HEAD}<link name="base"/><link name="a"/><link name="b"/>'
        f"{_joint('j1', 'a', 'b')}{_joint('j2', 'b', 'a')}</robot>",
        "the joints form a loop",
    ),
    "two parents": (
        f'{URDF_HEAD}<link name="base"/><link name="a"/>'
        f"{_joint('j1', 'base', 'a')}{_joint('j2', 'base', 'a')}</robot>",
        "child of two joints",
    ),
    "an unknown link": (
        f'{URDF_HEAD}<link name="base"/>{_joint("j", "base", "ghost")}</robot>',
        "no link 'ghost'",
    ),
    "a floating joint": (
        f'{URDF_HEAD}<link name="base"/><link name="a"/>'
        f"{_joint('j', 'base', 'a', 'floating')}</robot>",
        "has no RPD joint",
    ),
    "a reversed axis": (
        f'{URDF_HEAD}<link name="base"/><link name="a"/>'
        + _joint("j", "base", "a", "continuous", '<axis xyz="0 0 -1"/>')
        + "</robot>",
        "axis 0 0 -1 has no RPD joint",
    ),
    "a bad origin": (
        f'{URDF_HEAD}<link name="base"/><link name="a"/>'
        + _joint("j", "base", "a", extra='<origin xyz="1 2"/>')
        + "</robot>",
        "origin xyz '1 2' is not 3 finite numbers",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_urdf_is_one_line(case: str) -> None:
    text, problem = BAD[case]
    with pytest.raises(InputError) as e:
        read_urdf(text.encode(), "bad.urdf")
    assert str(e.value).startswith("bad.urdf") and problem in str(e.value)
    assert "\n" not in str(e.value)


def test_a_urdf_past_the_size_limit_is_refused_unread(store: Store, tmp_path: Path) -> None:
    path = tmp_path / "big.urdf"
    path.write_bytes(b"<robot>" + b" " * MAX_SIZE + b"</robot>")
    with pytest.raises(InputError, match="more than 16,777,216 bytes"):
        store.import_urdf(path, robot="Scout")


def test_import_replaces_the_devices_and_reverts(store: Store, tmp_path: Path) -> None:
    path = tmp_path / "guide.urdf"
    path.write_text(store.urdf("Guide"), "utf-8")
    scout_before = store.all_logical_devices("Scout")
    done = store.import_urdf(path, robot="Scout", message="from ROS")
    assert done.robots == ("Scout",)
    strip = [(d.id, d.type, d.pose, d.base, d.joint, d.module, d.alias, d.params) for d in
             store.all_logical_devices("Guide")]  # fmt: skip
    assert [
        (d.id, d.type, d.pose, d.base, d.joint, d.module, d.alias, d.params)
        for d in store.all_logical_devices("Scout")
    ] == strip
    assert not any(d.inferred for d in store.all_logical_devices("Scout"))
    pose = store.logical_device_pose(5, {3: 30.0, 4: -10.0}, "Scout").pose
    assert pose == store.logical_device_pose(5, {3: 30.0, 4: -10.0}, "Guide").pose
    assert store.import_urdf(path, robot="Scout").changeset is None  # nothing to change
    assert done.changeset is not None
    store.revert(done.changeset)
    assert store.all_logical_devices("Scout") == scout_before


def test_import_into_a_new_robot(store: Store, tmp_path: Path) -> None:
    path = tmp_path / "porter.urdf"
    path.write_text(store.urdf("Porter"), "utf-8")
    with pytest.raises(NotFoundError, match="unknown robot 'Arm2'"):
        store.import_urdf(path, robot="Arm2")
    store.import_urdf(path, robot="Arm2", create=True)
    assert "Arm2" in store.robots()
    assert len(store.all_logical_devices("Arm2")) == len(store.all_logical_devices("Porter"))


def test_cli(tmp_path: Path) -> None:
    from importlib.resources import files

    db = str(tmp_path / "s.sqlite")
    runner = CliRunner()
    ok(runner.invoke(app, ["--db", db, "import", str(files("rpdstore") / "data" / "devices.db")]))
    out = tmp_path / "ros"
    ok(runner.invoke(app, ["--db", db, "export-ros", "Guide", "-o", str(out)]))
    said = ok(
        runner.invoke(
            app, ["--db", db, "import-urdf", str(out / "Guide" / "Guide.urdf"), "-r", "Scout"]
        )
    )
    assert re.fullmatch(r"changeset \d+: 1 robot changed\n", said)
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot", "utf-8")
    line = one_error(runner.invoke(app, ["--db", db, "import-urdf", str(bad), "-r", "Scout"]))
    assert "bad.urdf:1: not well-formed XML" in line


def test_the_urdf_over_http(store: Store) -> None:
    from fastapi.testclient import TestClient

    from rpdstore.server import asgi

    base = "http://127.0.0.1:8642"
    with TestClient(asgi(store, "127.0.0.1", 8642), base_url=base) as http:
        got = http.get("/api/v1/robots/Guide/urdf", headers={"Accept-Encoding": "identity"})
        assert got.status_code == 200
        assert got.headers["content-type"].startswith("application/xml")
        assert got.text == store.urdf("Guide")
        etag = got.headers["etag"]
        assert etag == http.get("/api/v1/robots/Guide").headers["etag"]  # the robot's revision
        again = http.get("/api/v1/robots/Guide/urdf", headers={"If-None-Match": etag})
        assert again.status_code == 304
        store.set_param("model", "Other", robots=["Porter"])  # another robot: still current
        again = http.get("/api/v1/robots/Guide/urdf", headers={"If-None-Match": etag})
        assert again.status_code == 304
        missing = http.get("/api/v1/robots/Nobody/urdf")
        assert missing.status_code == 404 and "unknown robot 'Nobody'" in missing.json()["error"]


def test_the_limits_of_a_urdf_from_ros_tools_come_back_as_they_were() -> None:
    """A revolute joint's <limit> (radians) becomes lower/upper in degrees, so the export
    writes it revolute with those limits again, not continuous."""
    plain = (
        '<robot name="R"><link name="base_link"/><link name="ptu_1"/>'
        '<joint name="j" type="revolute"><parent link="base_link"/><child link="ptu_1"/>'
        '<axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="2" velocity="3"/></joint>'
        "</robot>"
    )
    (device,) = read_urdf(plain.encode())
    params = dict(device.params)
    assert float(params["lower"]) == pytest.approx(math.degrees(-1.5))
    assert (params["effort"], params["velocity"]) == ("2", "3")
    again = urdf("R", (device,), None)
    assert 'type="revolute"' in again
    assert re.search(r'<limit lower="-1\.5(0*\d*)?" upper="1\.5', again), again
