"""Layered profiles in a real store, on SQLite and PostgreSQL: a profile edit reaches every
robot inheriting it in one changeset, a robot's own value keeps priority, writes to a
layered robot become its own values, explain names the layers, revert undoes a profile
edit whole, and bad input is one line with the store unchanged."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest
from helpers import ok, one_error, store_content
from typer.testing import CliRunner

from rpdstore.cli import app
from rpdstore.model import GlobalParam
from rpdstore.store import Store, open_store

RUNNER = CliRunner()
GPS = "HAD_GPS"
NewStore = Callable[[str], str]


def cli(store: Store, *args: str) -> str:
    return ok(RUNNER.invoke(app, ["--db", store.url, *args]))


def fail(store: Store, *args: str, code: int = 1) -> str:
    return one_error(RUNNER.invoke(app, ["--db", store.url, *args]), code)


@pytest.fixture
def layered(store: Store) -> Store:
    """The device sample with Scout and Scout2 inheriting model/PatrolBot, which sets
    the GPS baud rate key and a fleet parameter."""
    store.create_profile("model/PatrolBot")
    store.profile_set_param("model/PatrolBot", "fleet", "north")
    for r in ("Scout", "Scout2"):
        store.set_robot_profiles(r, ["model/PatrolBot"])
    return store


def test_profile_edit_reaches_every_inheriting_robot_in_one_changeset(layered: Store) -> None:
    before = len(layered.history())
    done = layered.profile_set_param("model/PatrolBot", "fleet", "east")
    assert done.changeset is not None and len(layered.history()) == before + 1
    assert sorted(done.done.robots) == ["Scout", "Scout2"] and done.done.users == 2
    assert layered.get_param("fleet", "Scout") == layered.get_param("fleet", "Scout2") == "east"
    assert "fleet" not in {p.name for p in _params(layered, "Guide")}  # not inheriting
    assert "2 robots inherit it; changed 2 robots" in str(done)


def test_robot_value_keeps_priority_and_writes_become_own_values(layered: Store) -> None:
    layered.set_param("fleet", "south", robots=["Scout"])  # an ordinary edit of a layered robot
    layered.profile_set_param("model/PatrolBot", "fleet", "west")
    assert layered.get_param("fleet", "Scout") == "south"
    assert layered.get_param("fleet", "Scout2") == "west"
    e = layered.explain("Scout", param="fleet")
    assert e.value == "south"
    assert e.line() == "robot Scout: south  (overrides model/PatrolBot: west)"
    assert layered.explain("Scout2", param="fleet").line() == "model/PatrolBot: west"


def test_key_setting_lands_on_the_line_mrpt_reads_and_a_whole_table_shadows_it(
    layered: Store,
) -> None:
    text = layered.settings_for_module(GPS, "0", "Scout")
    assert "baud_rate = 4800" in text
    # The robot's whole HAD_GPS table is its own: the profile's key is shadowed by it.
    layered.profile_set_key("model/PatrolBot", GPS, "0", "baud_rate", "19200", section="gps")
    assert layered.settings_for_module(GPS, "0", "Scout") == text
    e = layered.explain("Scout", module=GPS, alias="0", key="baud_rate")
    assert e.value == "4800" and e.setters[0].how == "table" and e.setters[1].how == "shadowed"
    # A profile holding the whole table: then its key applies on top, other lines kept.
    layered.profile_set_settings("model/PatrolBot", GPS, "0", text)
    layered.set_robot_profiles("Scout", [])
    layered.set_robot_profiles("Scout", ["model/PatrolBot"], adopt=True)
    got = layered.settings_for_module(GPS, "0", "Scout")
    assert got == text.replace("baud_rate = 4800", "baud_rate = 19200")
    line = layered.explain("Scout", module=GPS, alias="0", key="baud_rate", section="gps").line()
    assert line.startswith("model/PatrolBot: 19200  (overrides model/PatrolBot: 4800, line ")


def test_adding_brings_what_the_robot_lacks_removing_keeps_what_it_reads(
    layered: Store, tmp_path: Path
) -> None:
    scout, guide = _params(layered, "Scout"), _params(layered, "Guide")
    scout_gps = layered.settings_for_module(GPS, "0", "Scout")
    layered.set_robot_profiles("Scout", [])
    assert _params(layered, "Scout") == scout  # fleet=north stays, as its own now
    assert layered.settings_for_module(GPS, "0", "Scout") == scout_gps
    assert layered.robot_profiles("Scout") == ()
    layered.profile_set_param("model/PatrolBot", "fleet", "east")
    assert layered.get_param("fleet", "Scout") == "north"  # no longer inherits
    # Guide had no fleet parameter: adding the profile brings it, its own values stay.
    done = layered.set_robot_profiles("Guide", ["model/PatrolBot"])
    assert done.done.robots == ("Guide",)
    assert _params(layered, "Guide") == [("fleet", "east"), *guide]  # inherited ones first
    assert layered.robot_profiles("Guide") == ("model/PatrolBot",)


def test_revert_undoes_a_profile_edit_whole(layered: Store, tmp_path: Path) -> None:
    out1, out2 = tmp_path / "a.db", tmp_path / "b.db"
    layered.export_file(out1)
    cs = layered.profile_set_param("model/PatrolBot", "fleet", "east").changeset
    assert cs is not None
    layered.revert(cs)
    layered.export_file(out2)
    assert out1.read_bytes() == out2.read_bytes()
    assert layered.profile("model/PatrolBot").layer.params[0].value == "north"
    # ...and the profile still reaches its robots afterwards.
    layered.profile_set_param("model/PatrolBot", "fleet", "up")
    assert layered.get_param("fleet", "Scout2") == "up"


def rows(store: Store) -> dict[str, object]:
    # A rolled-back insert still advances a PostgreSQL sequence: not the store's content.
    return {k: v for k, v in store_content(store.url).items() if k != "sequences"}


def test_dry_run_writes_nothing_and_shows_the_diff(layered: Store) -> None:
    before = rows(layered)
    out = cli(layered, "profile", "param", "set", "model/PatrolBot", "fleet", "east", "--dry-run")
    assert out.startswith("dry run: model/PatrolBot: 2 robots inherit it; would change 2 robots")
    assert "north" in out and "east" in out
    assert rows(layered) == before


def test_cli_round(layered: Store) -> None:
    assert "model/PatrolBot: 2 robots; 1 params" in cli(layered, "profile", "list")
    shown = json.loads(cli(layered, "profile", "show", "model/PatrolBot", "--json"))
    assert shown["robots"] == ["Scout", "Scout2"] and shown["params"] == [["fleet", "north"]]
    assert cli(layered, "robot", "profiles", "Scout").strip() == "Scout: model/PatrolBot"
    cli(layered, "profile", "create", "site/lab-3")
    cli(layered, "robot", "profiles", "Scout", "--add", "site/lab-3", "--before", "model/PatrolBot")
    assert layered.robot_profiles("Scout") == ("site/lab-3", "model/PatrolBot")
    cli(layered, "profile", "settings", "set-key", "site/lab-3", GPS, "0", "COM_port", "ttyUSB1",
        "-s", "gps")  # fmt: skip
    data = json.loads(cli(layered, "explain", "Scout", GPS, "0", "COM_port", "--json"))
    assert data["value"] == "COM2" and data["layers"][0]["layer"] == "robot Scout"
    assert cli(layered, "explain", "Scout", "--param", "fleet").splitlines()[1].strip() == (
        "model/PatrolBot: north"
    )
    scout = layered.settings_for_module(GPS, "0", "Scout")
    ok(RUNNER.invoke(
        app, ["--db", layered.url, "profile", "settings", "set", "model/PatrolBot", GPS, "0", "-"],
        input=scout,
    ))  # fmt: skip
    assert layered.profile("model/PatrolBot").layer.tables[0].config == scout
    out = cli(layered, "profile", "settings", "remove", "model/PatrolBot", GPS, "0")
    assert "model/PatrolBot" in out and not layered.profile("model/PatrolBot").layer.tables
    assert layered.settings_for_module(GPS, "0", "Scout") == scout  # what it reads stays


def test_bad_input_is_one_line_and_changes_nothing(layered: Store) -> None:
    before = rows(layered)
    assert "no profile 'nope'" in fail(layered, "profile", "param", "set", "nope", "a", "1")
    assert "inherited by 2 robots" in fail(layered, "profile", "remove", "model/PatrolBot")
    assert "exists already" in fail(layered, "profile", "create", "model/PatrolBot")
    assert "control character" in fail(layered, "profile", "create", "bad\nname", code=2)
    assert "does not inherit" in fail(
        layered, "robot", "profiles", "Guide", "--remove", "model/PatrolBot", code=2
    )
    assert "spans lines" in fail(
        layered, "profile", "settings", "set-key", "model/PatrolBot", GPS, "0", "k", "a\nb"
    )
    assert "unknown robot" in fail(layered, "explain", "Nobody", "--param", "x")
    for flag in (["--before", "model/PatrolBot"], ["--adopt"]):
        line = fail(layered, "robot", "profiles", "Scout", *flag, code=2)
        assert line == f"error: {flag[0]} goes with --add"
    assert "holds no table" in fail(
        layered, "profile", "settings", "remove", "model/PatrolBot", GPS, "0"
    )
    assert rows(layered) == before


def _params(store: Store, robot: str) -> list[GlobalParam]:
    from rpdstore.db.engine import read_connection
    from rpdstore.db.load import load_fleet

    with read_connection(store.engine()) as conn:
        return list(load_fleet(conn, [robot]).robots[0].params)


def test_reverting_a_profile_edit_reaches_robots_that_joined_since(layered: Store) -> None:
    cs = layered.profile_set_param("model/PatrolBot", "fleet", "east").changeset
    assert cs is not None
    layered.set_robot_profiles("Guide", ["model/PatrolBot"])  # joins after the edit
    assert layered.get_param("fleet", "Guide") == "east"
    layered.revert(cs, force=True)
    for r in ("Guide", "Scout", "Scout2"):
        assert layered.get_param("fleet", r) == "north", r
        assert layered.explain(r, param="fleet").value == "north"


def test_reverting_a_profiles_creation_while_robots_inherit_it_is_one_line(layered: Store) -> None:
    first = min(c.id for c in layered.history() if "profile create" in c.message)
    before = rows(layered)
    assert "cannot be removed: 2 robots inherit it" in fail(
        layered, "revert", str(first), "--force"
    )
    assert rows(layered) == before


def test_remove_or_rename_then_revert_keeps_the_robots_profiles(layered: Store) -> None:
    gone = layered.remove_robots(["Scout2"]).changeset
    assert gone is not None
    layered.revert(gone)
    assert layered.robot_profiles("Scout2") == ("model/PatrolBot",)
    moved = layered.rename_robot("Scout", "Scout9").changeset
    assert moved is not None and layered.robot_profiles("Scout9") == ("model/PatrolBot",)
    layered.revert(moved)
    assert layered.robot_profiles("Scout") == ("model/PatrolBot",)
    layered.profile_set_param("model/PatrolBot", "fleet", "east")  # still reaches both
    assert layered.get_param("fleet", "Scout") == layered.get_param("fleet", "Scout2") == "east"


def test_key_settings_alone_are_no_table_to_reset_to_and_names_routes_misread(
    layered: Store,
) -> None:
    from rpdstore.errors import UsageError

    layered.profile_set_key("model/PatrolBot", GPS, "0", "baud_rate", "19200", section="gps")
    text = layered.settings_for_module(GPS, "0", "Scout")
    with pytest.raises(UsageError):
        layered.reset_to_profile("Scout", table=(GPS, "0"))
    assert layered.settings_for_module(GPS, "0", "Scout") == text
    assert "HTTP API" in fail(layered, "profile", "create", "site/params/x", code=2)


def test_inferred_devices_follow_a_profile_key_as_a_fresh_import_derives_them(
    layered: Store, new_store: NewStore, tmp_path: Path
) -> None:
    """A profile key edit rewrites settings texts in place (``db/settings_texts.py``) and
    derives devices again only where a pose key moved one: the devices must be those a
    fresh import of the exported fleet derives, for a pose key and for any other key."""
    laser = "HAD_LASER"
    layered.profile_set_settings(
        "model/PatrolBot", laser, "0", layered.settings_for_module(laser, "0", "Scout")
    )
    for r in ("Scout", "Scout2"):
        layered.set_robot_profiles(r, [])
        layered.set_robot_profiles(r, ["model/PatrolBot"], adopt=True)

    def derived(store: Store) -> dict[str, object]:
        """Every robot's devices and settings entries (what a write derives)."""
        q = (
            "SELECT r.name, s.module, s.alias, e.line, e.section, e.key, e.value, e.value_num"
            " FROM settings_entry e JOIN module_settings s ON s.id = e.settings_id"
            " JOIN robot r ON r.id = s.robot_id"
        )
        with store.engine().connect() as conn:
            entries = sorted(tuple(row) for row in conn.exec_driver_sql(q))
        return {"entries": entries, **{r: store.all_logical_devices(r) for r in store.robots()}}

    def devices_now() -> dict[str, object]:
        return derived(layered)

    def devices_afresh(name: str) -> dict[str, object]:
        out = tmp_path / f"{name}.db"
        layered.export_file(out)
        with open_store(new_store(name)) as fresh:
            fresh.import_file(out)
            return derived(fresh)

    edits = [("pose_x", "0.5"), ("COM_port", "ttyUSB9"), ("pose_yaw_deg", "-0"), ("new_key", "1")]
    for i, (key, value) in enumerate(edits):
        layered.profile_set_key("model/PatrolBot", laser, "0", key, value, section="laser")
        assert devices_now() == devices_afresh(f"fresh{i}"), key
    lasers = [d for d in layered.all_logical_devices("Scout2") if d.module == laser]
    assert [d.pose.x for d in lasers] == [0.5]


def test_a_copy_of_a_layered_robot_inherits_its_profiles_and_revert_removes_it(
    layered: Store,
) -> None:
    layered.set_param("fleet", "south", robots=["Scout"])  # its own value
    done = layered.copy_robot("Scout", "Scout3")
    assert layered.robot_profiles("Scout3") == ("model/PatrolBot",)
    assert layered.get_param("fleet", "Scout3") == "south"  # its own value, copied
    assert _params(layered, "Scout3") == _params(layered, "Scout")
    layered.profile_set_param("model/PatrolBot", "gps_lock", "1")
    assert layered.get_param("gps_lock", "Scout3") == "1"  # the profile reaches the copy
    assert done.changeset is not None
    layered.revert(done.changeset, force=True)
    assert "Scout3" not in layered.robots()
