"""Derived rows (``settings_entry``, ``logical_device``, ``device_param``) and the views.

They are rewritten with the robot on every write; these tests read them with
plain SQLAlchemy after each kind of write, on every backend of ``conftest.py``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path
from typing import Any

import devices_sample
import pytest
import sqlalchemy as sa
from helpers import rpd_file

from rpdstore import devices, ini
from rpdstore.db import derived, migrate
from rpdstore.db.copy import copy_store
from rpdstore.db.engine import make_engine, resolve_url, write_transaction
from rpdstore.db.schema import ModuleSettings, OpaqueTable, Robot
from rpdstore.devices import LogicalDevice
from rpdstore.errors import NotFoundError
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.writer import write_xml
from rpdstore.model import OpaqueTable as Table
from rpdstore.pose import Pose3D
from rpdstore.store import Store, open_store

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))

Key = tuple[str, str, str]  # robot, module, alias
Rows = list[tuple[Any, ...]]


def sql(url: str, text: str, **params: Any) -> Rows:
    engine = sa.create_engine(resolve_url(url))
    try:
        with engine.connect() as conn:
            return [tuple(r) for r in conn.execute(sa.text(text), params)]
    finally:
        engine.dispose()


def configs(url: str) -> dict[Key, str]:
    rows = sql(
        url,
        "SELECT r.name, s.module, s.alias, s.config FROM module_settings s "
        "JOIN robot r ON r.id = s.robot_id",
    )
    return {(r, m, a): c for r, m, a, c in rows}


def entries(url: str) -> dict[Key, Rows]:
    """settings_entry by settings table, as (line, section, key, value, value_num) in line order."""
    out: dict[Key, Rows] = {}
    for robot, module, alias, *row in sql(
        url,
        "SELECT r.name, s.module, s.alias, e.line, e.section, e.key, e.value, e.value_num "
        "FROM settings_entry e JOIN module_settings s ON s.id = e.settings_id "
        "JOIN robot r ON r.id = s.robot_id ORDER BY e.line",
    ):
        out.setdefault((robot, module, alias), []).append(tuple(row))
    return out


def raw_entries(url: str, robot: str) -> Rows:
    """The robot's settings_entry rows as stored, settings ids included."""
    return sql(
        url,
        "SELECT e.* FROM settings_entry e JOIN module_settings s ON s.id = e.settings_id "
        "JOIN robot r ON r.id = s.robot_id WHERE r.name = :robot "
        "ORDER BY e.settings_id, e.line",
        robot=robot,
    )


def device_rows(url: str, robot: str) -> Rows:
    return sql(
        url,
        "SELECT d.*, p.name, p.value FROM logical_device d JOIN robot r ON r.id = d.robot_id "
        "LEFT JOIN device_param p ON p.robot_id = d.robot_id AND p.device_id = d.device_id "
        "WHERE r.name = :robot ORDER BY d.position, p.name",
        robot=robot,
    )


def as_read(url: str) -> dict[Key, Rows]:
    """What ini.rows reads from every stored config (settings without keys left out)."""
    return {k: sorted(ini.rows(c)) for k, c in configs(url).items() if ini.rows(c)}


def orphans(url: str) -> list[int]:
    return [
        sql(url, f"SELECT count(*) FROM {q}")[0][0]
        for q in (
            "settings_entry WHERE settings_id NOT IN (SELECT id FROM module_settings)",
            "logical_device WHERE robot_id NOT IN (SELECT id FROM robot)",
            "device_param WHERE robot_id NOT IN (SELECT id FROM robot)",
        )
    ]


@pytest.fixture
def sample(store_url: str) -> Iterator[Store]:
    with open_store(store_url) as store:
        store.import_file(SAMPLE)
        yield store


def sample_file(path: Path, tables: list[LegacyTable]) -> Path:
    path.write_bytes(write_xml(LegacyDocument.from_tables(tables)))
    return path


def test_entries_are_what_every_config_reads(store_url: str) -> None:
    with open_store(store_url) as store:
        for path in (LEGACY / "seed_example.db", LEGACY / "fleet_200.db", SAMPLE):
            store.import_file(path)
    found = entries(store_url)
    assert len(found) > 2000
    assert found == as_read(store_url)


def test_an_edit_rewrites_only_its_robots_entries(sample: Store) -> None:
    url = sample.url
    others = {r: (raw_entries(url, r), device_rows(url, r)) for r in ("Porter", "Scout", "Scout2")}
    guide_devices = device_rows(url, "Guide")
    new = "[gps]\nbaud_rate = 19200 // faster\n[extra]\nfix = 3"
    sample.set_settings("HAD_GPS", "0", new, robots=["Guide"])
    assert entries(url)[("Guide", "HAD_GPS", "0")] == [
        (2, "gps", "baud_rate", "19200", 19200.0),
        (4, "extra", "fix", "3", 3.0),
    ]
    assert entries(url) == as_read(url)
    for robot, before in others.items():
        assert (raw_entries(url, robot), device_rows(url, robot)) == before
    assert device_rows(url, "Guide") == guide_devices  # written again, from the same table

    guide = raw_entries(url, "Guide")
    sample.set_key("HAD_LASER", "0", "BAUD_RATE", "9600", robots=["Scout"])
    assert entries(url)[("Scout", "HAD_LASER", "0")][1] == (3, "laser", "baud_rate", "9600", 9600.0)
    assert entries(url) == as_read(url)
    assert raw_entries(url, "Guide") == guide
    assert raw_entries(url, "Porter") == others["Porter"][0]


def test_removals_take_entries_and_devices_with_them(sample: Store) -> None:
    url = sample.url
    sample.remove_settings("HAD_SONAR", "1", robots=["Scout"])
    assert ("Scout", "HAD_SONAR", "1") not in entries(url)
    assert entries(url) == as_read(url)
    # Scout's inventory is inferred: one sonar fewer.
    assert [(d.id, d.type, d.alias) for d in sample.all_logical_devices("Scout")] == [
        (1, "gps", "0"),
        (2, "laser", "0"),
        (3, "sonar", "0"),
    ]
    sample.remove_robots(["Porter"])
    assert not any(k[0] == "Porter" for k in entries(url))
    assert device_rows(url, "Porter") == []
    assert orphans(url) == [0, 0, 0]
    assert sql(url, "SELECT count(*) FROM device_param")[0][0] == 7  # Guide's labels
    with pytest.raises(NotFoundError):
        sample.all_logical_devices("Porter")


def test_revert_brings_entries_and_devices_back(sample: Store) -> None:
    url = sample.url
    before = (entries(url), device_rows(url, "Scout"))
    done = sample.remove_settings("HAD_SONAR", "1", robots=["Scout"])
    assert done.changeset is not None
    assert len(sample.all_logical_devices("Scout")) == 3
    sample.revert(done.changeset)
    assert (entries(url), device_rows(url, "Scout")) == before
    assert len(sample.all_logical_devices("Scout")) == 4


def modified_sample() -> list[LegacyTable]:
    """The sample with Guide's device table changed: no sonar 7, camera 5 retyped."""
    out = []
    for t in devices_sample.TABLES:
        if t.name == "Guide:RPD_logical_devices":
            recs = tuple(
                (r[0], "stereo", *r[2:]) if r[0] == "5" else r for r in t.records if r[0] != "7"
            )
            t = LegacyTable(t.name, t.fields, recs)
        out.append(t)
    return out


def test_reimport_with_replace_refreshes_devices(sample: Store, tmp_path: Path) -> None:
    url = sample.url
    porter = device_rows(url, "Porter")
    tables = modified_sample()
    sample.import_file(sample_file(tmp_path / "changed.db", tables), replace=True)
    changed = next(t for t in tables if t.name == "Guide:RPD_logical_devices")
    expected = devices.parse_table(Table(changed.name, changed.fields, changed.records))
    assert sample.all_logical_devices("Guide") == list(expected)
    assert [d.type for d in sample.find_logical_devices_by_type("stereo")] == ["stereo"]
    assert device_rows(url, "Porter") == porter
    # force: the sample's content is what was last imported from its path.
    assert sample.import_file(SAMPLE, replace=True, force=True).status == "imported"
    assert [d.id for d in sample.all_logical_devices("Guide")] == [1, 2, 3, 4, 5, 6, 7]


DEVICES_X = LegacyTable("X:RPD_logical_devices", ("id", "type"), (("1", "lidar"),))
RADAR_X = LegacyTable("X:RPD_logical_devices", ("id", "type"), (("1", "radar"),))
LASER_X = {"X": {("HAD_LASER", "0"): "[laser]\npose_x = 0.2"}}


def test_a_robots_device_table_takes_over_an_unbound_one(store_url: str, tmp_path: Path) -> None:
    with open_store(store_url) as store:
        # X is no robot of this file: its device table is kept unbound.
        store.import_file(rpd_file(tmp_path / "a.db", ["Other"], extra=[DEVICES_X]))
        b = rpd_file(tmp_path / "b.db", ["X"], settings=LASER_X, extra=[RADAR_X])
        store.import_file(b, replace=True)
        assert store.all_logical_devices("X") == [LogicalDevice(1, "radar", Pose3D())]


def test_a_replaced_device_table_stays_the_robots(sample: Store, tmp_path: Path) -> None:
    small = LegacyTable("Guide:RPD_logical_devices", ("id", "type"), (("1", "lidar"),))
    sample.import_file(rpd_file(tmp_path / "o.db", ["Other"], extra=[small]), replace=True)
    assert sample.all_logical_devices("Guide") == [LogicalDevice(1, "lidar", Pose3D())]


def test_an_unbound_device_table_is_read_for_its_robot(store_url: str, tmp_path: Path) -> None:
    with open_store(store_url) as store:
        store.import_file(rpd_file(tmp_path / "a.db", ["Other"], extra=[DEVICES_X]))
        store.import_file(rpd_file(tmp_path / "c.db", ["X"], settings=LASER_X))
        assert store.all_logical_devices("X") == [LogicalDevice(1, "lidar", Pose3D())]


def test_copy_keeps_derived_rows(tmp_path: Path, store_url: str) -> None:
    source = str(tmp_path / "source.sqlite")
    with open_store(source) as store:
        store.import_file(SAMPLE)
    copy_store(source, store_url)
    assert entries(store_url) == entries(source)
    with open_store(source) as a, open_store(store_url) as b:
        for robot in a.robots():
            assert b.all_logical_devices(robot) == a.all_logical_devices(robot)
            assert device_rows(store_url, robot) == device_rows(source, robot)
        assert b.logical_device_pose(5, {3: 45.0}, "Guide") == a.logical_device_pose(
            5, {3: 45.0}, "Guide"
        )


def test_views(sample: Store) -> None:
    url = sample.url
    assert set(sql(url, "SELECT robot, type, count, inferred FROM v_device_inventory")) == {
        ("Guide", "mobile_base", 1, 0),
        ("Guide", "laser", 1, 0),
        ("Guide", "ptu", 2, 0),
        ("Guide", "camera", 1, 0),
        ("Guide", "sonar", 2, 0),
        ("Porter", "arm", 3, 0),
        ("Porter", "camera", 1, 0),
        ("Porter", "laser", 1, 0),
        ("Scout", "gps", 1, 1),
        ("Scout", "laser", 1, 1),
        ("Scout", "sonar", 2, 1),
        ("Scout2", "gps", 1, 1),
        ("Scout2", "laser", 1, 1),
    }
    assert sql(
        url,
        "SELECT robot, module, alias, section, key, value, value_num, line FROM v_settings "
        "WHERE robot = 'Guide' AND module = 'HAD_GPS' ORDER BY line",
    ) == [
        ("Guide", "HAD_GPS", "0", "gps", "COM_port", "COM2", None, 2),
        ("Guide", "HAD_GPS", "0", "gps", "baud_rate", "4800", 4800.0, 3),
    ]
    assert sql(url, "SELECT * FROM v_params WHERE robot = 'Scout' ORDER BY position") == [
        ("Scout", 0, "shape_2D", "[ -0.20 -0.20 0.20 0.20; -0.15 0.15 0.15 -0.15 ]"),
        ("Scout", 1, "model", "PatrolBot"),
    ]
    assert sql(url, "SELECT * FROM v_devices WHERE robot = 'Guide' AND device_id = 4") == [
        ("Guide", 4, "ptu", 3, 1, 0.0, 0.0, 0.08, 0.0, 0.0, 0.0, "pitch", "HAD_PTU", "0", 0)
    ]


def test_upgrade_from_0002_derives_the_rows(store_url: str) -> None:
    laser = "[laser]\npose_x = 0.5\nbaud_rate = 38400 // bps"
    engine = make_engine(resolve_url(store_url), create=True)
    migrate.upgrade(engine, "0002")
    with write_transaction(engine) as conn:
        conn.execute(
            sa.insert(Robot),
            [{"id": 1, "name": "R", "position": 0}, {"id": 2, "name": "S", "position": 1}],
        )
        settings = [(1, 1, "HAD_LASER", laser), (2, 2, "HAD_SONAR", "pose_yaw=9")]
        conn.execute(
            sa.insert(ModuleSettings),
            [
                {"id": i, "robot_id": r, "module": m, "alias": "0", "config": c}
                for i, r, m, c in settings
            ],
        )
        conn.execute(
            sa.insert(OpaqueTable).values(
                id=1,
                name="R:RPD_logical_devices",
                position=0,
                fields=["id", "type", "module", "label"],
                records=[["3", "lidar", "HAD_LASER", "front"]],
                robot_id=1,
            )
        )
    migrate.upgrade(engine)
    engine.dispose()
    assert entries(store_url) == {
        ("R", "HAD_LASER", "0"): [
            (2, "laser", "pose_x", "0.5", 0.5),
            (3, "laser", "baud_rate", "38400", 38400.0),
        ],
        ("S", "HAD_SONAR", "0"): [(1, "", "pose_yaw", "9", 9.0)],
    }
    with open_store(store_url) as store:
        assert store.all_logical_devices("R") == [
            LogicalDevice(
                3, "lidar", Pose3D(), module="HAD_LASER", alias="0", params=(("label", "front"),)
            )
        ]
        assert store.all_logical_devices("S") == [
            LogicalDevice(1, "sonar", Pose3D(yaw=9.0), module="HAD_SONAR", alias="0", inferred=True)
        ]


def test_a_rename_takes_up_the_device_table_of_the_new_name(store_url: str, tmp_path: Path) -> None:
    # NEW:RPD_logical_devices came from a file that did not list NEW: once OLD is
    # renamed NEW it is NEW's device table, on every path (rename, edit, rebuild).
    with open_store(store_url) as store:
        new_table = LegacyTable("NEW:RPD_logical_devices", ("id", "type"), (("1", "lidar"),))
        store.import_file(rpd_file(tmp_path / "a.db", ["Other"], extra=[new_table]))
        store.import_file(rpd_file(tmp_path / "b.db", ["OLD"], settings={"OLD": LASER_X["X"]}))
        assert [d.type for d in store.all_logical_devices("OLD")] == ["laser"]
        store.rename_robot("OLD", "NEW")
        assert store.all_logical_devices("NEW") == [LogicalDevice(1, "lidar", Pose3D())]
        store.set_param("foo", "1", robots=["NEW"])
        assert store.all_logical_devices("NEW") == [LogicalDevice(1, "lidar", Pose3D())]


def test_an_in_memory_store_answers_poses_after_its_own_writes(tmp_path: Path) -> None:
    # One connection reads and writes: its data_version never moves, so no cache.
    with open_store("sqlite://") as store:
        for x in ("1", "2"):
            table = LegacyTable("R:RPD_logical_devices", ("id", "type", "x"), (("1", "laser", x),))
            store.import_file(rpd_file(tmp_path / f"{x}.db", ["R"], extra=[table]), replace=True)
            assert store.logical_device_pose(1, robot="R").pose.x == float(x)


def _all_device_rows(url: str) -> list[tuple[Any, ...]]:
    return sorted(sql(url, "SELECT * FROM logical_device"))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the forked deriver is for Linux")
def test_a_large_import_derives_in_a_forked_process_the_same_rows(
    store_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The fork path starts at PARALLEL_FROM settings tables: lowered, fleet_200
    # (2,000 tables) takes it; the rows must be those of the in-process path.
    alone = str(tmp_path / "alone.sqlite")
    with open_store(alone) as store:
        store.import_file(LEGACY / "fleet_200.db")
    monkeypatch.setattr(derived, "PARALLEL_FROM", 1)
    forks: list[int] = []
    real_fork = os.fork

    def counting_fork() -> int:
        pid = real_fork()
        if pid:
            forks.append(pid)
        return pid

    monkeypatch.setattr(os, "fork", counting_fork)
    with open_store(store_url) as store:
        store.import_file(LEGACY / "fleet_200.db")
    assert forks, "the forked path ran"
    assert entries(store_url) == entries(alone) == as_read(store_url)
    assert _all_device_rows(store_url) == _all_device_rows(alone)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the forked deriver is for Linux")
def test_a_failing_forked_deriver_fails_the_import_whole(
    store_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(derived, "PARALLEL_FROM", 1)

    def broken(*args: object) -> None:
        raise MemoryError("as if the child ran out of memory")

    monkeypatch.setattr(derived.Derived, "add", broken)  # the child inherits it
    with open_store(store_url) as store:
        store.engine(write=True)
        with pytest.raises(RuntimeError, match="deriving settings entries failed"):
            store.import_file(LEGACY / "fleet_200.db")
        assert store.robots() == []
