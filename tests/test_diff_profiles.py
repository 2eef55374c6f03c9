"""``rpdstore diff`` with a ``profile:NAME`` side, on SQLite and PostgreSQL: against
``store:ROBOT`` it is the robot's chain merged up to that profile without the robot's own
values, so the diff is exactly what the robot overrides or adds; otherwise the profile
alone; unknown profiles are one-line errors."""

from __future__ import annotations

from typing import Any

import pytest
from helpers import ok, one_error
from typer.testing import CliRunner, Result

from rpdstore.cli import app
from rpdstore.store import Store

MODEL, SITE = "model/PatrolBot", "site/lab"
GPS_TEXT = "[gps]\nCOM_port = COM2\nbaud_rate = 4800"
RUNNER = CliRunner()


def cli(store: Store, *args: str) -> Result:
    return RUNNER.invoke(app, ["--db", store.url, *args])


def changes(store: Store, a: str, b: str) -> list[dict[str, Any]]:
    got = store.diff(a, b).to_json()
    assert [r["kind"] for r in got["robots"]] in ([], ["changed"])
    return [c for r in got["robots"] for c in r["changes"]]


@pytest.fixture
def layered(store: Store) -> Store:
    """Scout2 inherits model/PatrolBot (fleet, model, the whole HAD_GPS:0) then site/lab
    (fleet), and holds its own fleet over both."""
    store.create_profile(MODEL)
    store.create_profile(SITE)
    store.profile_set_param(MODEL, "fleet", "north")
    store.profile_set_param(MODEL, "model", "PatrolBot")
    store.profile_set_settings(MODEL, "HAD_GPS", "0", GPS_TEXT)
    store.profile_set_param(SITE, "fleet", "lab")
    store.set_robot_profiles("Scout2", [MODEL, SITE])
    store.set_param("fleet", "south", robots=["Scout2"])
    return store


def test_robot_against_a_profile_is_what_it_overrides_or_adds(layered: Store) -> None:
    shape = layered.get_param("shape_2D", "Scout2")
    assert changes(layered, "store:Scout2", f"profile:{MODEL}") == [
        {"kind": "changed", "item": "param fleet", "before": "south", "after": "north"},
        {"kind": "removed", "item": "param shape_2D", "before": shape},
        {
            "kind": "changed",
            "item": "settings HAD_GPS:0",
            "before": "[gps]\nCOM_port = COM2\nbaud_rate = 9600",
            "after": GPS_TEXT,
            "diff": (
                "--- a/Scout2:HAD_GPS:0\n+++ b/Scout2:HAD_GPS:0\n@@ -1,3 +1,3 @@\n"
                " [gps]\n COM_port = COM2\n-baud_rate = 9600\n+baud_rate = 4800"
            ),
        },
        {
            "kind": "removed",
            "item": "settings HAD_LASER:0",
            "before": layered.settings_for_module("HAD_LASER", "0", "Scout2"),
        },
    ]


def test_the_chain_counts_up_to_and_including_the_profile(layered: Store) -> None:
    # Up to site/lab: its fleet; model/PatrolBot's model and GPS table are inherited.
    items = {c["item"]: c for c in changes(layered, f"profile:{SITE}", "store:Scout2")}
    assert items["param fleet"] == {
        "kind": "changed",
        "item": "param fleet",
        "before": "lab",
        "after": "south",
    }
    assert "param model" not in items
    assert items["param shape_2D"]["kind"] == "added"


def test_a_robot_with_no_own_values_equals_its_most_specific_profile(store: Store) -> None:
    store.create_profile(MODEL)
    for name in ("shape_2D", "model"):
        store.profile_set_param(MODEL, name, store.get_param(name, "Scout"))
    for module, alias in (("HAD_GPS", "0"), ("HAD_LASER", "0"), ("HAD_SONAR", "0")):
        text = store.settings_for_module(module, alias, "Scout")
        store.profile_set_settings(MODEL, module, alias, text)
    store.profile_set_settings(
        MODEL, "HAD_SONAR", "1", store.settings_for_module("HAD_SONAR", "1", "Scout")
    )
    store.set_robot_profiles("Scout", [MODEL])
    out = ok(cli(store, "diff", "store:Scout", f"profile:{MODEL}"))
    assert out.strip() == f"store:Scout and profile:{MODEL} hold the same robots and tables"


def test_the_robots_own_opaque_tables_travel_with_the_profile_side(store: Store) -> None:
    store.create_profile(MODEL)
    store.profile_set_param(MODEL, "fleet", "north")
    store.set_robot_profiles("Guide", [MODEL])  # Guide keeps Guide:RPD_logical_devices
    got = changes(store, "store:Guide", f"profile:{MODEL}")
    assert not [c for c in got if c["item"].startswith("table ")]
    assert {c["item"] for c in got} >= {"param shape_2D", "param model", "settings HAD_GPS:0"}
    assert "param fleet" not in {c["item"] for c in got}


def test_a_profile_the_robot_does_not_inherit_is_that_profile_alone(layered: Store) -> None:
    got = {c["item"]: c["kind"] for c in changes(layered, "store:Guide", f"profile:{SITE}")}
    assert got["param fleet"] == "added"
    assert got["param model"] == got["settings HAD_GPS:0"] == "removed"


def test_two_profiles_compare_as_one_robot(layered: Store) -> None:
    d = layered.diff(f"profile:{MODEL}", f"profile:{SITE}")
    assert [(r.robot, r.kind) for r in d.robots] == [(MODEL, "changed")]
    assert [(c.kind, c.item) for c in d.robots[0].changes] == [
        ("changed", "param fleet"),
        ("removed", "param model"),
        ("removed", "settings HAD_GPS:0"),
    ]


def test_cli_exit_codes_and_unknown_profile(layered: Store) -> None:
    r = cli(layered, "diff", "store:Scout2", f"profile:{MODEL}")
    assert r.exit_code == 3 and "~ param fleet: 'south' -> 'north'" in r.stdout
    err = one_error(cli(layered, "diff", "store:Scout2", "profile:model/Nope"))
    assert "no profile 'model/Nope'" in err and MODEL in err
    err = one_error(cli(layered, "diff", "store:Nobody", f"profile:{MODEL}"))
    assert "Nobody" in err
