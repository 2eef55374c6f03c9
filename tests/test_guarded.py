"""Guarded edits (robot and store revisions) and device editing, on both backends."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import pytest

from rpdstore.db.timeline import Expect
from rpdstore.edit import NewDevice
from rpdstore.errors import ConflictError, EditError, NotFoundError, StaleError
from rpdstore.store import Store, open_store

SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))


def test_a_robot_revision_moves_only_when_that_robot_changes(store: Store) -> None:
    guide, porter = store.robot_revision("Guide"), store.robot_revision("Porter")
    assert guide == porter == store.revision() == 1  # the import touched both
    done = store.set_param("max_speed", "0.8", robots=["Guide"])
    assert store.robot_revision("Guide") == done.changeset == store.revision() == 2
    assert store.robot_revision("Porter") == porter
    with pytest.raises(NotFoundError, match="unknown robot 'Nobody'"):
        store.robot_revision("Nobody")


def test_a_stale_robot_revision_is_refused_and_changes_nothing(store: Store) -> None:
    seen = store.robot_revision("Guide")
    store.set_param("max_speed", "0.8", robots=["Guide"], expect=Expect({"Guide": seen}))
    before = store.robot_view("Guide")
    with pytest.raises(StaleError) as e:
        store.set_param("max_speed", "0.5", robots=["Guide"], expect=Expect({"Guide": seen}))
    assert (e.value.robot, e.value.expected, e.value.current) == ("Guide", seen, seen + 1)
    assert "robot 'Guide' changed since revision 1 (now 2)" in str(e.value)
    assert store.robot_view("Guide") == before and store.revision() == seen + 1
    # Another robot's revision does not stand in the way.
    store.set_param("max_speed", "0.5", robots=["Porter"], expect=Expect({"Porter": seen}))


def test_a_stale_store_revision_guards_bulk_edits_and_reverts(store: Store) -> None:
    rev = store.revision()
    done = store.set_param("site", "lab", all_robots=True, expect=Expect(store=rev))
    with pytest.raises(StaleError, match="the store changed since revision 1"):
        store.set_param("site", "yard", all_robots=True, expect=Expect(store=rev))
    with pytest.raises(StaleError):
        store.revert(done.changeset or 0, expect=Expect(store=rev))
    assert store.get_param("site", "Scout") == "lab"
    store.revert(done.changeset or 0, expect=Expect(store=store.revision()))
    with pytest.raises(NotFoundError):
        store.get_param("site", "Scout")


def test_removing_a_robot_someone_removed_first_is_stale(store: Store) -> None:
    seen = store.robot_revision("Scout2")
    store.remove_robots(["Scout2"], expect=Expect({"Scout2": seen}))
    with pytest.raises((StaleError, NotFoundError)):
        store.remove_robots(["Scout2"], expect=Expect({"Scout2": seen}))


def test_adding_a_device_to_an_inferred_robot_keeps_its_inferred_devices(store: Store) -> None:
    inferred = store.all_logical_devices("Scout")
    assert all(d.inferred for d in inferred)
    done = store.add_device(
        "Scout",
        NewDevice("camera", x=0.2, y=-0.1, z=0.5, yaw=90, module="HAD_CAMERA", alias="0"),
        settings=("HAD_CAMERA", "0", "[camera]\nfps = 30\n"),
    )
    now = store.all_logical_devices("Scout")
    assert [(d.id, d.type, d.module, d.alias) for d in now[:-1]] == [
        (d.id, d.type, d.module, d.alias) for d in inferred
    ]
    assert [d.pose for d in now[:-1]] == [d.pose for d in inferred]
    assert not any(d.inferred for d in now)
    cam = now[-1]
    assert (cam.id, cam.type, cam.module, cam.alias) == (
        len(inferred) + 1,
        "camera",
        "HAD_CAMERA",
        "0",
    )
    assert cam.pose.as_tuple() == (0.2, -0.1, 0.5, 90.0, 0.0, 0.0)
    assert store.settings_for_module("HAD_CAMERA", "0", "Scout") == "[camera]\nfps = 30\n"
    assert store.history("Scout")[0].id == done.changeset  # one changeset for both
    store.revert(done.changeset or 0)
    assert store.all_logical_devices("Scout") == inferred


def test_a_device_mounted_on_a_chaining_point_is_posed_through_it(store: Store) -> None:
    store.add_device("Guide", NewDevice("imu", x=0.1, base=3, id=42))
    view = store.robot_view("Guide")
    imu = next(d for d in view.devices if d.id == 42)
    assert imu.base == 3
    pose = store.logical_device_pose(42, {}, "Guide").pose
    assert view.placed[42].as_tuple() == pytest.approx(pose.as_tuple(), abs=1e-9)


def test_bad_devices_are_refused_with_one_line(store: Store) -> None:
    before = store.revision()
    with pytest.raises(EditError, match="base 2 is not a chaining point"):
        store.add_device("Guide", NewDevice("imu", base=2))  # 2 is the laser
    with pytest.raises(EditError, match="already has a device 5"):
        store.add_device("Guide", NewDevice("imu", id=5))
    with pytest.raises(EditError, match="not one of yaw"):
        store.add_device("Guide", NewDevice("imu", joint="twist"))
    with pytest.raises(EditError, match="not a finite number"):
        store.add_device("Guide", NewDevice("imu", x=float("nan")))
    with pytest.raises(EditError, match="device 4 is mounted on device 3"):
        store.remove_device("Guide", 3)
    with pytest.raises(EditError, match="inferred"):
        store.remove_device("Scout", 1)
    with pytest.raises(NotFoundError, match="no device 99"):
        store.remove_device("Guide", 99)
    assert store.revision() == before


def test_removing_a_device_removes_its_record_only(store: Store) -> None:
    store.remove_device("Guide", 7)
    assert [d.id for d in store.all_logical_devices("Guide")] == [1, 2, 3, 4, 5, 6]
    with pytest.raises(ConflictError):  # StaleError is a ConflictError too
        store.remove_device("Guide", 6, expect=Expect({"Guide": 1}))


def test_a_changeset_id_past_64_bits_is_unknown_not_a_crash(store: Store) -> None:
    """Found by schemathesis: the drivers refuse to bind such an int (OverflowError)."""
    for cs in (2**63, 2**70, -1):
        with pytest.raises(NotFoundError, match=f"no changeset {cs} "):
            store.show(cs)
        with pytest.raises(NotFoundError):
            store.revert(cs)
        with pytest.raises(NotFoundError):
            store.fleet_at(cs)


def test_of_two_writers_on_one_revision_exactly_one_wins(store_url: str) -> None:
    """Two stores (as two processes would), the same revision, at the same moment."""
    import threading

    with open_store(store_url) as first:
        first.import_file(SAMPLE)
        seen = first.robot_revision("Guide")
    outcomes: list[str] = []
    barrier = threading.Barrier(2)

    def write(value: str) -> None:
        with open_store(store_url) as s:
            s.robots()
            barrier.wait()
            try:
                s.set_param("max_speed", value, robots=["Guide"], expect=Expect({"Guide": seen}))
                outcomes.append("ok")
            except StaleError:
                outcomes.append("stale")

    threads = [threading.Thread(target=write, args=(v,)) for v in ("0.5", "0.9")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert sorted(outcomes) == ["ok", "stale"]
    with open_store(store_url) as s:
        assert s.robot_revision("Guide") == seen + 1
