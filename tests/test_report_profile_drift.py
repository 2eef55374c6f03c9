"""The ``profile-drift`` report on SQLite and PostgreSQL: one row per robot-local override
or removal of a value a profile of the robot's chain sets, naming the most specific such
profile; layers are built with the Store API only, and the rows asserted exactly."""

from __future__ import annotations

from typing import Any

import pytest
from helpers import ok
from typer.testing import CliRunner

from rpdstore.cli import app
from rpdstore.store import Store

MODEL, SITE = "model/PatrolBot", "site/lab"
GPS_TEXT = "[gps]\nCOM_port = COM2\nbaud_rate = 4800"
COLUMNS = ("robot", "kind", "what", "change", "value", "profile", "profile_value")


def rows(store: Store) -> list[tuple[Any, ...]]:
    ran = store.report("profile-drift")
    assert ran.table.columns == COLUMNS
    return [tuple(r) for r in ran.table.rows]


@pytest.fixture
def profiled(store: Store) -> Store:
    """model/PatrolBot (fleet, model, zone, the whole HAD_GPS:0 and HAD_IMU:0, a key of it)
    under site/lab (Fleet in another case, the same IMU key spelled otherwise)."""
    store.create_profile(MODEL)
    store.create_profile(SITE)
    store.profile_set_param(MODEL, "fleet", "north")
    store.profile_set_param(MODEL, "model", "PatrolBot")
    store.profile_set_param(MODEL, "zone", "A")
    store.profile_set_param(SITE, "Fleet", "lab")
    store.profile_set_settings(MODEL, "HAD_GPS", "0", GPS_TEXT)
    # Key settings change only a table some layer holds (as settings set-key does).
    store.profile_set_settings(MODEL, "HAD_IMU", "0", "[imu]\nrate = 50")
    store.profile_set_key(MODEL, "HAD_IMU", "0", "rate", "100", section="imu")
    store.profile_set_key(SITE, "HAD_IMU", "0", "RATE", "150", section="IMU")
    return store


def test_no_layered_robot_no_rows(profiled: Store) -> None:
    assert rows(profiled) == []


def test_inheriting_without_own_values_is_no_drift(profiled: Store) -> None:
    # Scout's GPS text and model are the profile's: its own layer keeps only the rest.
    profiled.set_robot_profiles("Scout", [MODEL, SITE])
    assert rows(profiled) == []


def test_overrides_and_removals_name_the_most_specific_profile(profiled: Store) -> None:
    profiled.set_robot_profiles("Scout2", [MODEL, SITE])
    # Scout2's own GPS baud rate over the profile's whole table: a key inside a
    # profile's text, which the report does not cover (its header says so).
    assert rows(profiled) == []
    profiled.set_param("FLEET", "south", robots=["Scout2"])
    profiled.unset_param("zone", robots=["Scout2"])
    profiled.set_key("HAD_IMU", "0", "rate", "200", section="imu", robots=["Scout2"])
    mine = "// mine\n[gps]\nbaud_rate = 9600"
    profiled.set_settings("HAD_GPS", "0", mine, robots=["Scout2"])
    profiled.set_robot_profiles("Scout", [MODEL])
    profiled.remove_settings("HAD_GPS", "0", robots=["Scout"])
    assert rows(profiled) == [
        ("Scout", "table", "HAD_GPS:0", "removes", None, MODEL, GPS_TEXT),
        ("Scout2", "param", "Fleet", "overrides", "south", SITE, "lab"),
        ("Scout2", "param", "zone", "removes", None, MODEL, "A"),
        ("Scout2", "table", "HAD_GPS:0", "overrides", mine, MODEL, GPS_TEXT),
        ("Scout2", "key", "HAD_IMU:0 [imu] rate", "overrides", "200", SITE, "150"),
    ]
    assert profiled.explain("Scout2", param="fleet").line() == (
        "robot Scout2: south  (overrides site/lab: lab; model/PatrolBot: north)"
    )


def test_the_chain_order_decides_the_profile_named(profiled: Store) -> None:
    profiled.set_robot_profiles("Scout2", [SITE, MODEL])  # model/PatrolBot now most specific
    profiled.set_param("fleet", "south", robots=["Scout2"])
    profiled.set_key("HAD_IMU", "0", "rate", "200", section="imu", robots=["Scout2"])
    assert rows(profiled) == [
        ("Scout2", "param", "fleet", "overrides", "south", MODEL, "north"),
        # The key as the robot's text spells it (site/lab's key made the section).
        ("Scout2", "key", "HAD_IMU:0 [imu] rate", "overrides", "200", MODEL, "100"),
    ]


def test_a_profile_edit_to_the_robots_value_ends_the_drift(profiled: Store) -> None:
    profiled.set_robot_profiles("Scout2", [MODEL])
    profiled.set_param("fleet", "south", robots=["Scout2"])
    assert [r[:3] for r in rows(profiled)] == [("Scout2", "param", "fleet")]
    profiled.profile_set_param(MODEL, "fleet", "south")
    # The robot still holds its own value, the same as the profile's: no drift.
    assert rows(profiled) == []


def test_a_profile_key_shadowed_by_a_more_specific_whole_table_is_left_out(
    profiled: Store,
) -> None:
    profiled.set_robot_profiles("Scout2", [MODEL, SITE])
    profiled.set_key("HAD_IMU", "0", "rate", "200", section="imu", robots=["Scout2"])
    profiled.profile_set_settings(SITE, "HAD_IMU", "0", "[imu]\nrate = 150")
    # site/lab's own key is applied on its whole table: still the inherited value.
    assert [r[1:] for r in rows(profiled)] == [
        ("key", "HAD_IMU:0 [imu] rate", "overrides", "200", SITE, "150")
    ]
    # model/PatrolBot's key under site/lab's whole table is no inherited value.
    profiled.profile_unset_key(SITE, "HAD_IMU", "0", "RATE", section="IMU")
    assert rows(profiled) == []


def test_cli_lists_it_and_runs_it_as_csv(profiled: Store) -> None:
    profiled.set_robot_profiles("Scout2", [MODEL])
    profiled.set_param("fleet", "south", robots=["Scout2"])
    runner = CliRunner()
    listed = ok(runner.invoke(app, ["--db", profiled.url, "report", "list"]))
    assert "profile-drift" in listed
    got = ok(runner.invoke(app, ["--db", profiled.url, "report", "run", "profile-drift", "--csv"]))
    assert got.splitlines() == [
        ",".join(COLUMNS),
        "Scout2,param,fleet,overrides,south,model/PatrolBot,north",
    ]
