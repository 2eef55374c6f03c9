"""Legacy files and layered robots, on SQLite and PostgreSQL: a file's change synced into a
layered robot becomes the robot's own value over its profiles (the profiles unchanged,
sync says so), and ``import --replace`` of a layered robot keeps its profiles, with the
file's values as its own."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import ok, rpd_file
from typer.testing import CliRunner, Result

from rpdstore.cli import app
from rpdstore.importers.csimpledb.files import read_fleet
from rpdstore.store import Store, open_store

MODEL = "model/PatrolBot"
GPS = "[gps]\nbaud = 4800\n"
RUNNER = CliRunner()


def fleet_file(path: Path, speed2: str = "0.5", gps2: str = GPS) -> Path:
    """Scout and Scout2 as the profile has them, but for Scout2's speed and GPS table."""
    return rpd_file(
        path,
        ["Scout", "Scout2"],
        params={
            "Scout": [("model", "PatrolBot"), ("max_speed", "0.5")],
            "Scout2": [("model", "PatrolBot"), ("max_speed", speed2)],
        },
        settings={"Scout": {("HAD_GPS", "0"): GPS}, "Scout2": {("HAD_GPS", "0"): gps2}},
    )


def cli(store: Store, *args: object) -> Result:
    return RUNNER.invoke(app, ["--db", store.url, *(str(a) for a in args)])


@pytest.fixture
def linked(store_url: str, tmp_path: Path) -> Iterator[tuple[Store, Path]]:
    """A store holding one linked file whose two robots inherit model/PatrolBot, which
    holds every value they have: their own layers are empty."""
    path = fleet_file(tmp_path / "deploy" / "fleet.db")
    with open_store(store_url) as store:
        store.import_file(path)
        store.create_profile(MODEL)
        store.profile_set_param(MODEL, "model", "PatrolBot")
        store.profile_set_param(MODEL, "max_speed", "0.5")
        store.profile_set_settings(MODEL, "HAD_GPS", "0", GPS)
        for robot in ("Scout", "Scout2"):
            store.set_robot_profiles(robot, [MODEL])
        yield store, path


def own_layer_is_empty(store: Store, robot: str) -> bool:
    return all(
        not e.setters or e.setters[0].layer != f"robot {robot}"
        for e in (
            store.explain(robot, param="max_speed"),
            store.explain(robot, module="HAD_GPS", alias="0", key="baud"),
        )
    )


def test_layering_alone_leaves_the_file_unchanged(linked: tuple[Store, Path]) -> None:
    store, path = linked
    assert own_layer_is_empty(store, "Scout") and own_layer_is_empty(store, "Scout2")
    assert "1 unchanged" in ok(cli(store, "sync", path))


def test_a_file_change_becomes_the_robots_own_value_and_sync_says_so(
    linked: tuple[Store, Path],
) -> None:
    store, path = linked
    profile_before = store.profile(MODEL).layer
    fleet_file(path, speed2="0.9", gps2="[gps]\nbaud = 9600\n")
    planned = ok(cli(store, "sync", path, "--dry-run"))
    assert (
        "note: Scout2: 2 changes would be kept as the robot's own values over model/PatrolBot"
        in planned
    )
    out = ok(cli(store, "sync", path))
    assert "file changed: store updated" in out
    assert "note: Scout2: 2 changes kept as the robot's own values over model/PatrolBot" in out
    assert "Scout:" not in out  # Scout did not change
    # The profile is as it was; Scout2's own layer holds the file's values.
    assert store.profile(MODEL).layer == profile_before
    assert store.robot_profiles("Scout2") == (MODEL,)
    assert store.explain("Scout2", param="max_speed").line() == (
        "robot Scout2: 0.9  (overrides model/PatrolBot: 0.5)"
    )
    key = store.explain("Scout2", module="HAD_GPS", alias="0", key="baud")
    assert key.value == "9600" and key.setters[0].layer == "robot Scout2"
    assert own_layer_is_empty(store, "Scout")
    drift = [tuple(r) for r in store.report("profile-drift").table.rows]
    assert drift == [("Scout2", "param", "max_speed", "overrides", "0.9", MODEL, "0.5")]
    # A profile edit then reaches Scout (and the file), not Scout2's own value.
    store.profile_set_param(MODEL, "max_speed", "0.6")
    assert "store changed: file rewritten" in ok(cli(store, "sync", path))
    _src, fleet = read_fleet(path)
    speeds = {r.name: dict(r.params)["max_speed"] for r in fleet.robots}
    assert speeds == {"Scout": "0.6", "Scout2": "0.9"}


def test_the_note_is_in_the_json_too(linked: tuple[Store, Path]) -> None:
    store, path = linked
    fleet_file(path, speed2="0.9")
    got = json.loads(ok(cli(store, "sync", path, "--json")))
    (f,) = got
    assert f["notes"] == ["Scout2: 1 change kept as the robot's own value over model/PatrolBot"]


def test_a_flat_robot_gets_no_note(store_url: str, tmp_path: Path) -> None:
    path = fleet_file(tmp_path / "fleet.db")
    with open_store(store_url) as store:
        store.import_file(path)
        fleet_file(path, speed2="0.9")
        out = ok(cli(store, "sync", path))
        assert "file changed: store updated" in out and "note:" not in out


def test_import_replace_keeps_a_layered_robots_profiles(
    linked: tuple[Store, Path], tmp_path: Path
) -> None:
    store, _path = linked
    other = fleet_file(tmp_path / "other.db", speed2="0.9")
    before = len(store.history())
    out = RUNNER.invoke(app, ["--db", store.url, "import", str(other), "--replace"])
    ok(out)
    assert "keep their profiles" in out.stdout + out.stderr
    assert len(store.history()) == before + 1
    for robot in ("Scout", "Scout2"):
        assert store.robot_profiles(robot) == (MODEL,)
    assert own_layer_is_empty(store, "Scout")
    assert store.explain("Scout2", param="max_speed").line() == (
        "robot Scout2: 0.9  (overrides model/PatrolBot: 0.5)"
    )
    # The profile still reaches both robots where they do not hold their own value.
    store.profile_set_param(MODEL, "model", "PatrolBot2")
    assert store.get_param("model", "Scout2") == store.get_param("model", "Scout") == "PatrolBot2"
    assert store.get_param("max_speed", "Scout2") == "0.9"


def test_import_replace_of_one_layered_robot_names_it_and_revert_restores_it(
    linked: tuple[Store, Path], tmp_path: Path
) -> None:
    store, _path = linked
    one = rpd_file(
        tmp_path / "one.db",
        ["Scout2"],
        params={"Scout2": [("model", "PatrolBot"), ("max_speed", "0.8")]},
        settings={"Scout2": {("HAD_GPS", "0"): GPS}},
    )
    done = store.import_file(one, replace=True)
    assert "Scout2 keeps inheriting model/PatrolBot: the file's values are its own over them" in (
        done.warnings
    )
    assert store.get_param("max_speed", "Scout2") == "0.8"
    assert store.robot_profiles("Scout2") == (MODEL,)
    (cs, *_rest) = store.history()
    store.revert(cs.id)
    assert store.get_param("max_speed", "Scout2") == "0.5"
    assert store.robot_profiles("Scout2") == (MODEL,) and own_layer_is_empty(store, "Scout2")
