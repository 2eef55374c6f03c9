"""Logical devices: reading ``<robot>:RPD_logical_devices``, inferring from ``HAD_*``
modules, the bundled sample, the store's device services and their commands.

Store tests run on every backend of ``tests/conftest.py``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path
from typing import Any

import devices_sample
import pytest
from helpers import ok, one_error, rpd_file
from typer.testing import CliRunner, Result

from rpdstore import devices, ini
from rpdstore.cli import app
from rpdstore.devices import DeviceTableError, LogicalDevice
from rpdstore.errors import NotFoundError, RpdstoreError, UsageError
from rpdstore.importers.csimpledb.document import LegacyTable
from rpdstore.model import ModuleSettings, OpaqueTable, Robot
from rpdstore.pose import Pose3D
from rpdstore.store import Store, open_store

SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
RUNNER = CliRunner()
TABLE = "R:RPD_logical_devices"


def table(fields: tuple[str, ...], *records: tuple[str, ...]) -> OpaqueTable:
    return OpaqueTable(TABLE, fields, records, robot="R")


def sample_table(robot: str) -> OpaqueTable:
    t = next(t for t in devices_sample.TABLES if t.name == devices.table_name(robot))
    return OpaqueTable(t.name, t.fields, t.records, robot=robot)


# -- parse_table ------------------------------------------------------------------------

# id type chaining base x y z yaw pitch roll joint module alias label
ALL_FIELDS = devices_sample.DEV_FIELDS


def record(text: str) -> tuple[str, ...]:
    return tuple(text.split("|"))


def test_parse_all_fields() -> None:
    found = devices.parse_table(
        table(
            ALL_FIELDS,
            record("1|ptu|Yes||0.1|-0.2|1.5|10|-5|2.5|YAW|HAD_PTU|3|pan"),
            record("2|Camera|false|1|1e-2|0|0|0|0|0||HAD_CAMERA||"),
        )
    )
    assert found == (
        LogicalDevice(
            id=1,
            type="ptu",
            pose=Pose3D(0.1, -0.2, 1.5, 10.0, -5.0, 2.5),
            base=None,
            chaining=True,
            joint="yaw",
            module="HAD_PTU",
            alias="3",
            params=(("label", "pan"),),
        ),
        LogicalDevice(
            id=2,
            type="Camera",
            pose=Pose3D(x=0.01),
            base=1,
            chaining=False,
            module="HAD_CAMERA",
            alias="0",  # empty alias with a module: "0", as getSettingsForModule
        ),
    )


def test_parse_field_order_and_case_are_free() -> None:
    found = devices.parse_table(
        table((" Module", "TYPE", "X ", "Id", "Alias"), ("HAD_LASER", "laser", "0.5", "2", "1"))
    )
    assert found == (LogicalDevice(2, "laser", Pose3D(x=0.5), module="HAD_LASER", alias="1"),)


def test_parse_defaults_and_free_params() -> None:
    fields = ("id", "type", *ALL_FIELDS[2:], "payload_kg", "Colour")
    empty = ("",) * (len(ALL_FIELDS) - 2)
    found = devices.parse_table(
        table(fields, ("7", "bumper", *empty, "", "red"), ("8", "x", *empty, "5", ""))
    )
    assert found == (
        # Every optional field empty: robot frame, zero pose, no joint, no module or alias.
        LogicalDevice(7, "bumper", Pose3D(), params=(("Colour", "red"),)),
        LogicalDevice(8, "x", Pose3D(), params=(("payload_kg", "5"),)),
    )
    # An alias without a module is kept as given.
    assert devices.parse_table(table(("id", "type", "alias"), ("1", "t", "4")))[0].alias == "4"


@pytest.mark.parametrize(
    ("fields", "records", "problem"),
    [
        (("type", "x"), [("laser", "0")], "no field id"),
        (("ID", "x"), [("1", "0")], "no field type"),
        (("x",), [("0",)], "no field id or type"),
        (("id", "type", "Type"), [("1", "a", "b")], "repeated field names"),
        (("id", "type"), [("1.0", "a")], "record 1: id '1.0' is not a non-negative integer"),
        (("id", "type"), [("-1", "a")], "id '-1' is not a non-negative integer"),
        (("id", "type"), [("", "a")], "id '' is not a non-negative integer"),
        (("id", "type"), [("١", "a")], "id '١' is not a non-negative integer"),
        (("id", "type"), [("2147483648", "a")], "record 1: id 2147483648 is above 2147483647"),
        (("id", "type"), [("1", "a"), ("01", "b")], "record 2: id 1 repeated"),
        (("id", "type"), [("1", " ")], "record 1: empty type"),
        (("id", "type", "x"), [("1", "a", "0.5m")], "record 1: x '0.5m' is not a number"),
        (("id", "type", "yaw"), [("1", "a", "nan")], "yaw 'nan' is not a number"),
        (("id", "type", "chaining"), [("1", "a", "2")], "chaining '2' is not 1/0"),
        (("id", "type", "base"), [("1", "a", "one")], "base 'one' is not a device id"),
        (("id", "type", "joint"), [("1", "a", "twist")], "joint 'twist' is not one of yaw"),
        (("id", "type", "base"), [("1", "a", "9")], "device 1: base 9 is no device of the table"),
        (
            ("id", "type", "base"),
            [("1", "a", ""), ("2", "b", "1")],
            "device 2: base 1 is not a chaining point",
        ),
        (
            ("id", "type", "chaining", "base"),
            [("1", "a", "1", "2"), ("2", "b", "1", "1")],
            "device 1: its chain of bases loops",
        ),
        (
            ("id", "type", "chaining", "base"),
            [("1", "a", "1", ""), ("2", "b", "1", "2")],
            "device 2: its chain of bases loops",
        ),
    ],
)
def test_parse_rejects(
    fields: tuple[str, ...], records: list[tuple[str, ...]], problem: str
) -> None:
    with pytest.raises(DeviceTableError) as caught:
        devices.parse_table(table(fields, *records))
    assert problem in str(caught.value)


# -- inference --------------------------------------------------------------------------

ROBOT = Robot(
    "R",
    settings=(
        ModuleSettings("HAD_FOO", "0", "pose_x = 1"),
        ModuleSettings("HAD_LASER", "0", "[laser]\nPOSE_X = 0.15\npose_yaw_deg = 90\npose_z=2"),
        ModuleSettings("NAV", "0", "pose_x = 9"),
        # The first section holding a pose key wins; later sections' pose keys are ignored.
        ModuleSettings(
            "HAD_SONARS",
            "1",
            "[a]\nk = 1\n[b]\npose_y = -1\npose_roll_rad = 1.5707963267948966\n"
            "[c]\npose_x = 2\n[b]\npose_pitch = 5",
        ),
        ModuleSettings("had_ptu", "0", "[ptu]\npose_x = not a number\n[next]\npose_x = 3"),
        ModuleSettings("HAD_", "0", ""),
    ),
)


def test_infer_from_had_modules() -> None:
    parsed = [ini.rows(s.config) for s in ROBOT.settings]
    found = devices.infer(ROBOT, parsed)
    assert [(d.id, d.type, d.module, d.alias, d.chaining) for d in found] == [
        (1, "foo", "HAD_FOO", "0", False),  # not in MODULE_TYPES: the name after HAD_
        (2, "laser", "HAD_LASER", "0", False),
        (3, "sonar", "HAD_SONARS", "1", False),
        (4, "ptu", "had_ptu", "0", True),  # a ptu is a chaining point
    ]
    assert all(d.inferred and d.base is None and d.joint is None for d in found)
    assert found[0].pose == Pose3D(x=1.0)
    assert found[1].pose == Pose3D(x=0.15, z=2.0, yaw=90.0)
    sonar = found[2].pose
    assert (sonar.x, sonar.y, sonar.pitch) == (0.0, -1.0, 5.0)
    assert sonar.roll == pytest.approx(90.0)  # radians read as degrees
    assert found[3].pose == Pose3D()  # [ptu] claimed the pose, with a value that is no number


def test_robot_devices_prefers_a_readable_table() -> None:
    parsed = [ini.rows(s.config) for s in ROBOT.settings]
    inferred = devices.infer(ROBOT, parsed)
    good = table(("id", "type"), ("5", "lidar"))
    assert devices.robot_devices(ROBOT, [good], parsed) == (
        (LogicalDevice(5, "lidar", Pose3D()),),
        None,
    )
    assert devices.robot_devices(ROBOT, [], parsed) == (inferred, None)
    other = OpaqueTable("Q:RPD_logical_devices", ("id", "type"), (("5", "lidar"),))
    assert devices.robot_devices(ROBOT, [other], parsed) == (inferred, None)
    bad = table(("id", "type"), ("x", "lidar"))
    found, problem = devices.robot_devices(ROBOT, [bad], parsed)
    assert found == inferred
    assert problem == (
        f"table {TABLE!r}: record 1: id 'x' is not a non-negative integer; "
        "inventory inferred from its HAD_* modules"
    )


def test_bundled_sample_is_the_generator_output() -> None:
    assert SAMPLE.read_bytes() == devices_sample.sample_bytes()


# -- the store's services (every backend) -----------------------------------------------


@pytest.fixture
def sample(store_url: str) -> Iterator[Store]:
    with open_store(store_url) as store:
        summary = store.import_file(SAMPLE)
        # Only the unbound NAV_PARAMS table warns: both device tables are readable.
        assert summary.warnings == (
            "table 'NAV_PARAMS' kept verbatim as an opaque table: not an RPD table",
        )
        yield store


def test_all_logical_devices(sample: Store) -> None:
    for robot in ("Guide", "Porter"):
        assert sample.all_logical_devices(robot) == list(devices.parse_table(sample_table(robot)))
    assert sample.all_logical_devices() == sample.all_logical_devices("Guide")  # selected
    porter = sample.all_logical_devices("Porter")
    assert porter[0].params == (("label", "shoulder yaw"), ("payload_kg", "5"))
    # Scout has no device table: one device per HAD_* table, in map (table name) order.
    assert sample.all_logical_devices("Scout") == [
        LogicalDevice(1, "gps", Pose3D(), module="HAD_GPS", alias="0", inferred=True),
        LogicalDevice(
            2, "laser", Pose3D(x=0.15, z=0.2), module="HAD_LASER", alias="0", inferred=True
        ),
        LogicalDevice(
            3, "sonar", Pose3D(0.18, 0.1, yaw=45.0), module="HAD_SONAR", alias="0", inferred=True
        ),
        LogicalDevice(
            4, "sonar", Pose3D(0.18, -0.1, yaw=-45.0), module="HAD_SONAR", alias="1", inferred=True
        ),
    ]


def test_find_by_type(sample: Store) -> None:
    assert [d.id for d in sample.find_logical_devices_by_type("SONAR", "Guide")] == [6, 7]
    assert [d.id for d in sample.find_logical_devices_by_type(" Ptu ")] == [3, 4]
    assert [d.id for d in sample.find_logical_devices_by_type("sonar", "Scout")] == [3, 4]
    assert sample.find_logical_devices_by_type("radar", "Porter") == []


def test_pan_tilt_camera_pose(sample: Store) -> None:
    # Guide: pan 3 (yaw joint) at (0.10, 0, 1.10) on the base 1 at the origin, tilt 4
    # (pitch joint) 0.08 above the pan, camera 5 0.05 ahead of the tilt.
    #   pan frame:  t = (0.10, 0, 1.10), R = Rz(90)
    #   tilt frame: t = (0.10, 0, 1.10) + Rz(90)(0, 0, 0.08) = (0.10, 0, 1.18),
    #               R = Rz(90) Ry(30)
    #   camera:     Ry(30)(0.05, 0, 0) = (0.05 cos 30, 0, -0.05 sin 30) = (0.0433013, 0, -0.025)
    #               Rz(90)(a, b, c) = (-b, a, c)  ->  + (0, 0.0433013, -0.025)
    #               t = (0.10, 0.0433013, 1.155), yaw 90, pitch 30, roll 0
    found = sample.logical_device_pose(5, {3: 90.0, 4: 30.0}, "Guide")
    p = found.pose
    assert (p.x, p.y, p.z) == pytest.approx((0.10, 0.05 * math.cos(math.pi / 6), 1.155))
    assert (p.yaw, p.pitch, p.roll) == pytest.approx((90.0, 30.0, 0.0))
    assert not found.static
    assert found.chain == (1, 3, 4, 5)
    assert found.joints == {3: 90.0, 4: 30.0}
    # A joint not given is at 0: the camera looks ahead of the pan, 0.05 further along y.
    only_pan = sample.logical_device_pose(5, {3: 90.0})
    assert only_pan.joints == {3: 90.0, 4: 0.0}
    assert only_pan.pose.as_tuple() == pytest.approx((0.10, 0.05, 1.18, 90.0, 0.0, 0.0))


def test_static_device_pose(sample: Store) -> None:
    found = sample.logical_device_pose(6, robot="Guide")  # a sonar on the base
    assert found.static
    assert found.chain == (1, 6)
    assert found.joints == {}
    assert found.pose.as_tuple() == pytest.approx((0.30, 0.20, 0.20, 30.0, 0.0, 0.0))
    # A joint of the robot that is not on this chain changes nothing.
    assert sample.logical_device_pose(6, {3: 45.0}, "Guide") == found


Matrix = list[list[float]]


def _mul(a: Matrix, b: Matrix) -> Matrix:
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def _transform(x: float, y: float, z: float, yaw: float, pitch: float, roll: float) -> Matrix:
    """The 4x4 matrix of a CPose3D: translation, then R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cy, sy = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    cp, sp = math.cos(math.radians(pitch)), math.sin(math.radians(pitch))
    cr, sr = math.cos(math.radians(roll)), math.sin(math.radians(roll))
    rz = [[cy, -sy, 0.0, 0.0], [sy, cy, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    ry = [[cp, 0.0, sp, 0.0], [0.0, 1.0, 0.0, 0.0], [-sp, 0.0, cp, 0.0], [0.0, 0.0, 0.0, 1.0]]
    rx = [[1.0, 0.0, 0.0, 0.0], [0.0, cr, -sr, 0.0], [0.0, sr, cr, 0.0], [0.0, 0.0, 0.0, 1.0]]
    t = [[1.0, 0.0, 0.0, x], [0.0, 1.0, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]]
    return _mul(_mul(_mul(t, rz), ry), rx)


def test_arm_chain_pose(sample: Store) -> None:
    # Porter: shoulder yaw 1 -> shoulder pitch 2 -> elbow pitch 3 -> wrist camera 4.
    # Each link: its base's frame, times its fixed pose, times its joint's motion.
    m = _transform(0.20, 0, 0.50, 0, 0, 0)
    m = _mul(m, _transform(0, 0, 0, 30, 0, 0))  # joint 1: yaw 30
    m = _mul(m, _transform(0, 0, 0.10, 0, 0, 0))
    m = _mul(m, _transform(0, 0, 0, 0, -20, 0))  # joint 2: pitch -20
    m = _mul(m, _transform(0.40, 0, 0, 0, 0, 0))
    m = _mul(m, _transform(0, 0, 0, 0, 45, 0))  # joint 3: pitch 45
    m = _mul(m, _transform(0.30, 0, 0, 0, 0, 0))
    found = sample.logical_device_pose(4, {1: 30.0, 2: -20.0, 3: 45.0}, "Porter")
    assert found.chain == (1, 2, 3, 4)
    assert found.joints == {1: 30.0, 2: -20.0, 3: 45.0}
    p = found.pose
    assert [p.x, p.y, p.z] == pytest.approx([m[0][3], m[1][3], m[2][3]], abs=1e-12)
    back = _transform(0, 0, 0, p.yaw, p.pitch, p.roll)
    for i in range(3):
        assert back[i][:3] == pytest.approx(m[i][:3], abs=1e-12)
    # Both pitches turn about the same axis: yaw 30, pitch -20 + 45 = 25.
    assert (p.yaw, p.pitch, p.roll) == pytest.approx((30.0, 25.0, 0.0))


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (
            lambda s: s.logical_device_pose(99, robot="Guide"),
            NotFoundError,
            "robot 'Guide' has no device 99; its devices: 1, 2, 3, 4, 5, 6, 7",
        ),
        (
            lambda s: s.logical_device_pose(5, {5: 10.0}, "Guide"),
            UsageError,
            "robot 'Guide': --joint 5: device 5 (camera) is no joint; its joints: 3, 4",
        ),
        (
            lambda s: s.logical_device_pose(5, {2: 10.0}, "Guide"),
            UsageError,
            "robot 'Guide': --joint 2: device 2 (laser) is no joint; its joints: 3, 4",
        ),
        (
            lambda s: s.logical_device_pose(5, {42: 1.0}),
            UsageError,
            "robot 'Guide': --joint 42: no device; its joints: 3, 4",
        ),
        (lambda s: s.logical_device_pose(1, robot="Nobody"), NotFoundError, "unknown robot"),
        (lambda s: s.all_logical_devices("Nobody"), NotFoundError, "unknown robot 'Nobody'"),
        (lambda s: s.find_logical_devices_by_type("x", "Nobody"), NotFoundError, "unknown robot"),
    ],
)
def test_service_errors_are_one_line(sample: Store, call: Any, error: type, message: str) -> None:
    with pytest.raises(RpdstoreError) as caught:
        call(sample)
    assert type(caught.value) is error
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)


LASER_R = {"R": {("HAD_LASER", "0"): "[laser]\npose_x = 0.3"}}


@pytest.mark.parametrize(
    ("records", "problem"),
    [
        ((("1", "laser", "7"),), "device 1: base 7 is no device of the table"),
        # Beyond logical_device's INTEGER: refused before PostgreSQL refuses the import.
        ((("2147483648", "laser", ""),), "record 1: id 2147483648 is above 2147483647"),
    ],
)
def test_broken_device_table_is_imported_and_inferred(
    tmp_path: Path, store_url: str, records: tuple[tuple[str, ...], ...], problem: str
) -> None:
    broken = LegacyTable(TABLE, ("id", "type", "base"), records)
    path = rpd_file(tmp_path / "broken.db", ["R"], settings=LASER_R, extra=[broken])
    with open_store(store_url) as store:
        summary = store.import_file(path)
        assert summary.warnings == (
            f"table {TABLE!r}: {problem}; its devices are inferred from the HAD_* modules",
        )
        assert store.all_logical_devices("R") == [
            LogicalDevice(1, "laser", Pose3D(x=0.3), module="HAD_LASER", alias="0", inferred=True)
        ]


def test_largest_device_id_is_stored(tmp_path: Path, store_url: str) -> None:
    table = LegacyTable(TABLE, ("id", "type"), (("2147483647", "laser"),))
    path = rpd_file(tmp_path / "big.db", ["R"], settings=LASER_R, extra=[table])
    with open_store(store_url) as store:
        assert store.import_file(path).warnings == ()
        assert [d.id for d in store.all_logical_devices("R")] == [2147483647]
        assert store.logical_device_pose(2147483647, robot="R").static


# -- the commands -----------------------------------------------------------------------


@pytest.fixture(autouse=True)
def _no_ambient_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def db(sample: Store) -> str:
    """The sample's store, closed for the commands to open."""
    url = sample.url
    sample.close()
    return url


def invoke(*args: str) -> Result:
    return RUNNER.invoke(app, list(args))


def test_cli_devices(db: str) -> None:
    listed = json.loads(ok(invoke("--db", db, "devices", "--json")))
    assert listed == {
        "robot": "Guide",
        "devices": [d.to_json() for d in devices.parse_table(sample_table("Guide"))],
    }
    text = ok(invoke("--db", db, "devices", "--type", "SONAR"))
    assert "Guide: 2 devices" in text
    assert "HAD_SONAR:0" in text and "HAD_SONAR:1" in text
    assert "camera" not in text
    inferred = ok(invoke("--db", db, "devices", "-r", "Scout2"))
    assert "Scout2: 2 devices (inferred from HAD_* modules)" in inferred


def test_cli_pose(db: str) -> None:
    shown = json.loads(ok(invoke("--db", db, "pose", "5", "--joint", "3=90", "--json")))
    pose = shown.pop("pose")
    assert shown == {
        "robot": "Guide",
        "device": 5,
        "static": False,
        "chain": [1, 3, 4, 5],
        "joints": {"3": 90.0, "4": 0.0},
    }
    assert [pose[k] for k in ("x", "y", "z", "yaw", "pitch", "roll")] == pytest.approx(
        [0.10, 0.05, 1.18, 90.0, 0.0, 0.0]
    )
    assert "static" in ok(invoke("--db", db, "pose", "2"))


def test_cli_settings_get(db: str) -> None:
    # "4800 // NMEA": readString cuts the comment.
    assert ok(
        invoke("--db", db, "settings", "get", "HAD_GPS", "0", "baud_rate", "-r", "Guide")
    ) == ("4800\n")
    with open_store(db) as store:
        store.set_settings(
            "HAD_GPS", "0", "[gps]\nbaud_rate = 4800\n[GPS2]\nBAUD_RATE = 9600", robots=["Guide"]
        )
    line = one_error(invoke("--db", db, "settings", "get", "HAD_GPS", "0", "baud_rate"), 2)
    assert line == (
        "error: settings Guide:HAD_GPS:0: key 'baud_rate' is in sections [gps], [GPS2]; "
        "pass --section to pick one"
    )
    got = invoke("--db", db, "settings", "get", "HAD_GPS", "0", "baud_rate", "--section", "gps2")
    assert ok(got) == "9600\n"


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (("pose", "99"), 1, "robot 'Guide' has no device 99"),
        (("devices", "-r", "Nobody"), 1, "unknown robot 'Nobody'"),
        (("settings", "get", "HAD_GPS", "0", "nope", "-r", "Guide"), 1, "have no key 'nope'"),
        # Asked wrongly (UsageError): exit 2, like a bad option.
        (("pose", "5", "--joint", "5=1"), 2, "device 5 (camera) is no joint"),
        (("pose", "5", "--joint", "3:90"), 2, "--joint '3:90': expected DEVICE_ID=VALUE"),
    ],
)
def test_cli_errors_are_one_line(db: str, args: tuple[str, ...], code: int, message: str) -> None:
    assert message in one_error(invoke("--db", db, *args), code)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_a_joint_value_must_be_finite(sample: Store, bad: float) -> None:
    with pytest.raises(UsageError, match="not a finite number"):
        sample.logical_device_pose(5, {3: bad}, "Guide")


def test_the_services_take_the_issue_s_keywords(sample: Store) -> None:
    # all_logical_devices(robot=None), find_logical_devices_by_type(type, robot=None),
    # logical_device_pose(device_id, joints={...}, robot=None), as RPD_Server named them.
    assert [d.id for d in sample.find_logical_devices_by_type(type="CAMERA", robot="Guide")] == [5]
    turned = sample.logical_device_pose(device_id=5, joints={3: 90.0}, robot="Guide")
    assert turned.pose.yaw == pytest.approx(90.0) and not turned.static
    assert len(sample.all_logical_devices(robot=None)) == 7  # Guide is selected
