"""export-ros checked by ROS's own parsers: urdfdom's check_urdf, yourdfpy's forward
kinematics against ``logical_device_pose``, and ROS 2's parameter file rules.

The robots: the bundled samples (``rpdstore/data``), the vectors
(``tests/fixtures/legacy``: inferred inventories, odd names) and a generated
fleet whose device tables chain every joint kind, with angles anywhere
(gimbal lock included).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import pytest
import yaml
import yourdfpy  # type: ignore[import-untyped]
from helpers import ok, rpd_file, usage_error
from roskit import check_urdf, check_urdf_path, matrix, param_file_problems, transform_gap
from typer.testing import CliRunner

from rpdstore.atomic import TEMP_PATTERN
from rpdstore.cli import app
from rpdstore.errors import OutputError
from rpdstore.importers.csimpledb.document import LegacyTable
from rpdstore.ros_export import PARAMS, STATIC
from rpdstore.ros_urdf import link_name
from rpdstore.store import Store, open_store

VECTORS = Path(__file__).parent / "fixtures" / "legacy"
SOURCES = {
    "samples": [
        Path(str(files("rpdstore") / "data" / "sample.db")),
        Path(str(files("rpdstore") / "data" / "devices.db")),
    ],
    "seed_example": [VECTORS / "seed_example.db"],
    "special_chars": [VECTORS / "special_chars.db"],
    "extra_tables": [VECTORS / "extra_tables.db"],
    "fleet_200": [VECTORS / "fleet_200.db"],
}
DEV_FIELDS = ("id", "type", "chaining", "base", "x", "y", "z", "yaw", "pitch", "roll", "joint")
KINDS = ("", "", "yaw", "pitch", "roll", "x", "y", "z")


def _angle(rnd: random.Random) -> str:
    return rnd.choice(["0", "90", "-90", "180", repr(rnd.uniform(-180, 180))])


def generated_fleet(path: Path, n: int = 12, seed: int = 16) -> Path:
    """``n`` robots, each with a device table of 1 to 9 devices chained at random."""
    rnd = random.Random(seed)
    robots = [f"G{i:02d}" for i in range(n)]
    tables = []
    for r in robots:
        records = []
        for dev in range(1, rnd.randint(2, 10)):
            base = rnd.choice(["", *(str(b) for b in range(1, dev))])
            records.append(
                (
                    str(dev),
                    rnd.choice(["laser", "camera", "ptu", "arm link", "sonar"]),
                    "1",
                    base,
                    *(repr(rnd.uniform(-2, 2)) for _ in range(3)),
                    _angle(rnd),
                    _angle(rnd),
                    _angle(rnd),
                    rnd.choice(KINDS),
                )
            )
        tables.append(LegacyTable(f"{r}:RPD_logical_devices", DEV_FIELDS, tuple(records)))
    params = {r: [("shape_2D", "[-0.3 0.4 0.4 -0.3; -0.2 -0.2 0.25 0.25]")] for r in robots}
    settings = {r: {("HAD_LASER", "0"): "[laser]\nCOM port = COM3\nrange = 8.5\n"} for r in robots}
    return rpd_file(path, robots, params=params, settings=settings, extra=tables)


@dataclass(frozen=True)
class Exported:
    db: Path
    folder: Path
    urdf: dict[str, Path]  # robot -> its URDF


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Exported]:
    """Each source's store and its export-ros folder."""
    base = tmp_path_factory.mktemp("ros")
    sources = {**SOURCES, "generated": [generated_fleet(base / "generated.db")]}
    out: dict[str, Exported] = {}
    for name, paths in sources.items():
        db = base / f"{name}.sqlite"
        with open_store(db) as store:
            for p in paths:
                store.import_file(p)
            # fleet_200's robots are alike: 20 of them are enough
            done = store.export_ros(base / name, robots=store.robots()[:20])
        urdf = {r.robot: r.folder / f"{r.folder.name}.urdf" for r in done}
        out[name] = Exported(db, base / name, urdf)
    return out


def test_every_robot_gets_its_folder(exported: dict[str, Exported]) -> None:
    folder = exported["samples"].folder
    with open_store(exported["samples"].db) as store:
        robots = store.robots()
    assert sorted(p.name for p in folder.iterdir()) == sorted(robots)
    guide = folder / "Guide"
    assert sorted(p.name for p in guide.iterdir()) == sorted(["Guide.urdf", PARAMS, STATIC])
    assert sorted(p.name for p in (guide / PARAMS).iterdir()) == [
        "HAD_BASE_0.yaml",
        "HAD_CAMERA_0.yaml",
        "HAD_GPS_0.yaml",
        "HAD_LASER_0.yaml",
        "HAD_PTU_0.yaml",
        "HAD_SONAR_0.yaml",
        "HAD_SONAR_1.yaml",
    ]


def test_check_urdf_accepts_every_urdf(exported: dict[str, Exported]) -> None:
    tool = check_urdf_path()
    checked = 0
    for ex in exported.values():
        found = sorted(ex.urdf.values())
        for path in found:
            check_urdf(tool, path)
            checked += 1
    assert checked > 40
    tree = check_urdf(tool, exported["samples"].urdf["Guide"])
    assert "root Link: base_link" in tree and "child(1):  camera_5" in tree


def _fk_gaps(store: Store, robot: str, urdf: Path, rnd: random.Random) -> tuple[float, float, int]:
    model = yourdfpy.URDF.load(str(urdf), build_scene_graph=True, load_meshes=False)
    devices = store.all_logical_devices(robot)
    joints = {d.id: rnd.uniform(-1, 1) if d.joint in ("x", "y", "z") else rnd.uniform(-200, 200)
              for d in devices if d.joint is not None}  # fmt: skip
    cfg = {
        f"{link_name(d)}_joint": (
            joints[d.id] if d.joint in ("x", "y", "z") else math.radians(joints[d.id])
        )
        for d in devices
        if d.joint is not None
    }
    if cfg:
        model.update_cfg(cfg)
    worst_m = worst_rad = 0.0
    for d in devices:
        want = store.logical_device_pose(d.id, joints, robot).pose
        got = model.get_transform(frame_to=link_name(d), frame_from="base_link")
        m, rad = transform_gap(got, matrix(want))
        worst_m, worst_rad = max(worst_m, m), max(worst_rad, rad)
    return worst_m, worst_rad, len(devices)


def test_forward_kinematics_equal_the_store_poses(
    exported: dict[str, Exported],
) -> None:
    rnd = random.Random(7)
    devices = 0
    jointed = 0
    for ex in exported.values():
        with open_store(ex.db) as store:
            for robot in list(ex.urdf):
                m, rad, n = _fk_gaps(store, robot, ex.urdf[robot], rnd)
                assert m <= 1e-9 and rad <= 1e-9, (robot, m, rad)
                devices += n
                jointed += sum(1 for d in store.all_logical_devices(robot) if d.joint)
    assert devices > 250 and jointed > 10


def test_every_yaml_is_a_ros2_parameter_file(exported: dict[str, Exported]) -> None:
    count = 0
    for ex in exported.values():
        for path in sorted(ex.folder.glob(f"*/{PARAMS}/*.yaml")):
            text = path.read_text("utf-8")
            assert param_file_problems(text) == [], path
            count += 1
        for path in sorted(ex.folder.glob(f"*/{STATIC}")):
            data = yaml.safe_load(path.read_text("utf-8"))
            assert isinstance(data["static_transforms"], list)
    assert count > 200


def test_parameter_values_are_typed(exported: dict[str, Exported]) -> None:
    folder = exported["generated"].folder
    data = yaml.safe_load((folder / "G00" / PARAMS / "HAD_LASER_0.yaml").read_text("utf-8"))
    assert data == {
        "HAD_LASER_0": {"ros__parameters": {"laser": {"COM_port": "COM3", "range": 8.5}}}
    }
    text = (folder / "G00" / PARAMS / "HAD_LASER_0.yaml").read_text("utf-8")
    assert 'COM_port: "COM3"  # RPD: "COM port"' in text


def test_static_transforms_leave_out_what_moves(exported: dict[str, Exported]) -> None:
    folder = exported["samples"].folder
    data = yaml.safe_load((folder / "Guide" / STATIC).read_text("utf-8"))
    children = [t["child_frame_id"] for t in data["static_transforms"]]
    # the pan and tilt joints move, and the camera on them
    assert children == ["mobile_base_1", "laser_2", "sonar_6", "sonar_7"]
    sonar = data["static_transforms"][2]
    assert sonar["frame_id"] == "mobile_base_1"
    assert sonar["yaw"] == pytest.approx(math.radians(30))


def test_urdf_keeps_the_rpd_fields(exported: dict[str, Exported]) -> None:
    folder = exported["samples"].folder
    text = (folder / "Porter" / "Porter.urdf").read_text("utf-8")
    assert 'module="HAD_ARM"' in text and '<rpdstore:param name="payload_kg"' in text
    guide = (folder / "Guide" / "Guide.urdf").read_text("utf-8")
    assert '<box size="0.6499999999999999 0.5 0.01"/>' in guide  # 0.35 - -0.30
    assert '<joint name="ptu_3_joint" type="continuous">' in guide
    assert '<axis xyz="0 1 0"/>' in guide


def test_a_rerun_writes_nothing_and_a_failure_changes_nothing(tmp_path: Path) -> None:
    db = tmp_path / "s.sqlite"
    with open_store(db) as store:
        store.import_file(SOURCES["samples"][1])
        out = tmp_path / "ros"
        first = store.export_ros(out)
        assert sum(r.written for r in first) == sum(r.files for r in first) > 0
        assert sum(r.written for r in store.export_ros(out)) == 0
        store.set_param("model", "Other", robots=["Guide"])
        (out / "Scout" / STATIC).unlink()
        (out / "Scout" / STATIC).mkdir()  # a folder where a file must go
        before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
        with pytest.raises(OutputError, match=r"is not a regular file.*; no file changed$"):
            store.export_ros(out)
        after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
        assert after == before
        assert not [p for p in out.rglob("*") if TEMP_PATTERN.fullmatch(p.name)]


def test_cli(tmp_path: Path) -> None:
    db = str(tmp_path / "s.sqlite")
    runner = CliRunner()
    ok(runner.invoke(app, ["--db", db, "import", str(SOURCES["samples"][1])]))
    out = tmp_path / "ros"
    said = ok(runner.invoke(app, ["--db", db, "export-ros", "Guide", "Porter", "-o", str(out)]))
    assert (
        said.strip()
        == f"{out}: 2 robot folders, 15 files, 15 written (all or nothing), 0 unchanged"
    )
    said = ok(runner.invoke(app, ["--db", db, "export-ros", "--all", "-o", str(out)]))
    assert "4 robot folders" in said and "15 unchanged" in said
    assert "--all" in usage_error(runner.invoke(app, ["--db", db, "export-ros", "-o", str(out)]))
    assert "-o DIR" in usage_error(runner.invoke(app, ["--db", db, "export-ros", "Guide"]))


def test_links_are_refused_not_followed(tmp_path: Path) -> None:
    from rpdstore.errors import ExportError

    db = tmp_path / "s.sqlite"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    with open_store(db) as store:
        store.import_file(SOURCES["samples"][1])
        out = tmp_path / "ros"
        out.mkdir()
        (out / "Guide").symlink_to(elsewhere)
        with pytest.raises(ExportError, match=r"is a symbolic link; .*; no file changed$"):
            store.export_ros(out, robots=["Guide"])
        (out / "Guide").unlink()
        store.export_ros(out, robots=["Guide"])
        urdf = out / "Guide" / "Guide.urdf"
        urdf.unlink()
        urdf.symlink_to(elsewhere / "x.urdf")
        with pytest.raises(OutputError, match="is not a regular file"):
            store.export_ros(out, robots=["Guide"])
    assert list(elsewhere.iterdir()) == []


def test_without_syncfs_every_file_is_fsynced(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where there is no syncfs(2) (not Linux), the run fsyncs file by file: same files."""
    import rpdstore.atomic

    db = tmp_path / "s.sqlite"
    with open_store(db) as store:
        store.import_file(SOURCES["samples"][1])
        store.export_ros(tmp_path / "a")
        monkeypatch.setattr(rpdstore.atomic, "_syncfs", lambda: None)
        store.export_ros(tmp_path / "b")
    a = {p.relative_to(tmp_path / "a"): p.read_bytes() for p in (tmp_path / "a").rglob("*.*")}
    b = {p.relative_to(tmp_path / "b"): p.read_bytes() for p in (tmp_path / "b").rglob("*.*")}
    assert a == b and len(a) == 25
