"""History: every write is a changeset; ``history``, ``show``, ``revert``, the store in the past.

Each test runs on real stores from ``tests/conftest.py`` (a SQLite file, and a
PostgreSQL schema with ``$RPDSTORE_TEST_PG_URL``), through the CLI (Typer's
``CliRunner``) and the Python API.  "The store as it was" is judged by a full
export, byte for byte, which covers robot order, tables and the selection.
"""

from __future__ import annotations

import getpass
import json
import re
from collections.abc import Callable
from datetime import UTC
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from helpers import ok, one_error, row_counts, rpd_file
from typer.testing import CliRunner, Result

import rpdstore
from rpdstore import ConflictError, NotFoundError
from rpdstore.cli import app
from rpdstore.data import sample_path
from rpdstore.db import migrate
from rpdstore.db.engine import make_engine, resolve_url, write_transaction
from rpdstore.db.schema import GlobalParam, ModuleSettings, OpaqueTable, Robot, Selection
from rpdstore.importers.csimpledb.document import LegacyTable
from rpdstore.model import Fleet

SAMPLE = sample_path()
LEGACY = Path(__file__).parent / "fixtures" / "legacy"
EXTRA = LEGACY / "extra_tables.db"
RUNNER = CliRunner()
#: conftest's ``new_store`` fixture: a fresh store location from a short name.
NewStore = Callable[[str], str]

GPS = "// This is a configuration block for HAD_GPS\n[gps]\nCOM_port = COM1\nbaud_rate = 9600"
INFO_KEYS = {
    "id",
    "time",
    "actor",
    "message",
    "command",
    "source",
    "reverts",
    "robots",
    "tables",
    "selection",
}


@pytest.fixture(autouse=True)
def _no_ambient_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # A store named by the developer's environment or cwd must not leak in.
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    monkeypatch.chdir(tmp_path)


def invoke(*args: str | Path) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args])


def cli(store: str, *args: str | Path) -> str:
    """Run one command on ``store``; it must succeed. Returns stdout."""
    return ok(invoke("--db", store, *args))


def history_cli(store: str, *args: str) -> list[dict[str, Any]]:
    """``rpdstore history --json``."""
    found: list[dict[str, Any]] = json.loads(cli(store, "history", "--json", *args))
    return found


def show_cli(store: str, cs: int) -> dict[str, Any]:
    """``rpdstore show CS --json``."""
    data: dict[str, Any] = json.loads(cli(store, "show", str(cs), "--json"))
    return data


# The same through the Python API (cheaper: no command line to build); the tests of
# ``history`` and ``show`` themselves check that both give the same.


def history(store: str) -> list[dict[str, Any]]:
    with rpdstore.open_store(store) as s:
        return [c.to_json() for c in s.history()]


def shown(store: str, cs: int) -> dict[str, Any]:
    with rpdstore.open_store(store) as s:
        got = s.show(cs)
    return {**got.info.to_json(), "changes": got.diff.to_json()}


def export(store: str, out: Path, *args: str) -> bytes:
    """The store exported (``args`` e.g. ``--at 2``); the file's bytes."""
    cli(store, "export", out, *args)
    data = out.read_bytes()
    out.unlink()
    return data


def snapshot(store: str, out: Path, at: int | None = None, fmt: str = "xml") -> bytes:
    """The store (``at``: right after that changeset) exported through the Python API."""
    with rpdstore.open_store(store) as s:
        s.export_file(out, fmt=fmt, at=at)
    data = out.read_bytes()
    out.unlink()
    return data


def content(store: str, scratch: Path) -> tuple[bytes, dict[str, int]]:
    """What the store holds (a binary export) and how many rows each table has."""
    return snapshot(store, scratch / "content.bin", fmt="binary"), row_counts(store)


@pytest.fixture
def sample(store_url: str) -> str:
    """A store with the bundled sample imported (changeset 1), on each backend."""
    with rpdstore.open_store(store_url) as store:
        store.import_file(SAMPLE)
    return store_url


def small_file(path: Path, speed: str = "1", baud: str = "9600", note: str = "v1") -> Path:
    """Robots A (selected, with a verbatim table A:notes) and B, plus a verbatim table log."""
    return rpd_file(
        path,
        ["A", "B"],
        selected="A",
        params={"A": [("speed", speed), ("n", "2")], "B": [("k", "v")]},
        settings={"A": {("HAD_GPS", "0"): f"[gps]\nbaud = {baud}\n"}},
        extra=[
            LegacyTable("A:notes", ("text",), ((note,),)),
            LegacyTable("log", ("k", "v"), (("1", note),)),
        ],
    )


# -- every write is a changeset --------------------------------------------------------


def test_import_records_actor_message_and_source(store_url: str, tmp_path: Path) -> None:
    cli(store_url, "import", SAMPLE)
    (first,) = history_cli(store_url)
    assert first == {
        "id": 1,
        "time": first["time"],
        "actor": getpass.getuser(),
        "message": f"import {SAMPLE}",
        "command": "import",
        "source": str(SAMPLE.resolve()),
        "reverts": None,
        "robots": 4,
        "tables": 0,
        "selection": True,
    }
    more = rpd_file(tmp_path / "more.db", ["Extra"], params={"Extra": [("k", "v")]})
    cli(store_url, "import", more, "--actor", "alice", "-m", "adding Extra")
    second = history(store_url)[0]
    assert (second["id"], second["actor"], second["message"]) == (2, "alice", "adding Extra")
    assert (second["source"], second["robots"], second["selection"]) == (
        str(more.resolve()),
        1,
        False,
    )
    lines = cli(store_url, "show", "2").splitlines()
    assert lines[0].startswith("changeset 2  ")
    assert lines[0].endswith("  by alice  (import)")
    assert lines[1:3] == ["    adding Extra", f"    from {more.resolve()}"]

    # Unchanged re-imports write nothing, whoever asks.
    assert cli(store_url, "import", SAMPLE, "--actor", "bob") == (
        f"{SAMPLE}: unchanged since it was last imported\n"
    )
    assert [c["id"] for c in history(store_url)] == [2, 1]

    # The Python API records the same.
    third = rpd_file(tmp_path / "third.db", ["Third"])
    with rpdstore.open_store(store_url) as store:
        store.import_file(third, actor="carol", message="third robot")
        assert store.import_file(third).status == "unchanged"
        latest = store.history()
    assert [c.id for c in latest] == [3, 2, 1]
    assert (latest[0].actor, latest[0].message, latest[0].command) == (
        "carol",
        "third robot",
        "import",
    )
    assert latest[0].source == str(third.resolve())
    assert latest[0].created_at.tzinfo is UTC
    assert latest[0].created_at >= latest[1].created_at >= latest[2].created_at


def test_failed_import_writes_no_changeset_and_changes_nothing(sample: str, tmp_path: Path) -> None:
    before = content(sample, tmp_path)
    clash = rpd_file(tmp_path / "clash.db", ["New", "Sancho"], params={"New": [("k", "v")]})
    line = one_error(invoke("--db", sample, "import", clash, "--actor", "x"))
    assert "robot 'Sancho'" in line and "already in the store" in line
    broken = LEGACY / "quirks" / "empty_file.db"
    assert one_error(invoke("--db", sample, "import", broken)) == f"error: {broken}: No XML data"
    with rpdstore.open_store(sample) as store, pytest.raises(ConflictError):
        store.import_file(clash, actor="y", message="never")
    assert content(sample, tmp_path) == before
    assert [c["id"] for c in history(sample)] == [1]


def test_edit_select_and_revert_are_changesets(sample: str) -> None:
    assert cli(sample, "param", "set", "max_linear_speed", "0.9", "-r", "Picasso") == (
        "changeset 2: 1 robot changed\n"
    )
    assert cli(sample, "select", "Sancho", "--actor", "dan", "-m", "demo day") == (
        "selected Sancho (changeset 3)\n"
    )
    assert cli(sample, "revert", "2", "--actor", "erin") == (
        "changeset 4 reverts changeset 2 (1 robot)\n"
    )
    # Selecting the robot already selected changes nothing: no changeset.
    assert cli(sample, "select", "Sancho") == "selected Sancho\n"
    found = history_cli(sample)
    assert [c["id"] for c in found] == [4, 3, 2, 1]
    assert all(set(c) == INFO_KEYS for c in found)
    four, three, two, _one = found
    assert (two["command"], two["message"], two["robots"], two["selection"]) == (
        "edit",
        "param set max_linear_speed=0.9",
        1,
        False,
    )
    assert (three["command"], three["actor"], three["message"]) == ("select", "dan", "demo day")
    assert (three["robots"], three["tables"], three["selection"]) == (0, 0, True)
    assert (four["command"], four["actor"], four["reverts"]) == ("revert", "erin", 2)
    assert four["message"] == "revert 2: param set max_linear_speed=0.9"
    assert two["source"] is None and three["source"] is None and four["source"] is None
    lines = cli(sample, "show", "4").splitlines()
    assert lines[1:3] == [
        "    revert 2: param set max_linear_speed=0.9",
        "    reverts changeset 2",
    ]


# -- show ------------------------------------------------------------------------------


def test_show_gives_exact_before_and_after(store_url: str, tmp_path: Path) -> None:
    cli(store_url, "import", small_file(tmp_path / "f.db"))
    cli(
        store_url,
        "import",
        small_file(tmp_path / "f.db", speed="2", baud="4800", note="v2"),
        "--replace",
    )
    data = show_cli(store_url, 2)
    assert {k: data[k] for k in ("id", "command", "robots", "tables", "selection")} == {
        "id": 2,
        "command": "import",
        "robots": 2,  # both replaced, though only A changed
        "tables": 1,
        "selection": False,
    }
    assert data["changes"] == {
        "a": "before 2",
        "b": "after 2",
        "equal": False,
        "robots": [
            {
                "robot": "A",
                "kind": "changed",
                "changes": [
                    {"kind": "changed", "item": "param speed", "before": "1", "after": "2"},
                    {
                        "kind": "changed",
                        "item": "settings HAD_GPS:0",
                        "before": "[gps]\nbaud = 9600\n",
                        "after": "[gps]\nbaud = 4800\n",
                        "diff": "--- a/A:HAD_GPS:0\n+++ b/A:HAD_GPS:0\n@@ -1,2 +1,2 @@\n"
                        " [gps]\n-baud = 9600\n+baud = 4800",
                    },
                    {
                        "kind": "changed",
                        "item": "table A:notes",
                        "before": {"fields": ["text"], "records": [["v1"]]},
                        "after": {"fields": ["text"], "records": [["v2"]]},
                    },
                ],
            }
        ],
        "tables": [
            {
                "kind": "changed",
                "item": "table log",
                "before": {"fields": ["k", "v"], "records": [["1", "v1"]]},
                "after": {"fields": ["k", "v"], "records": [["1", "v2"]]},
            }
        ],
        "selected": None,
    }
    lines = cli(store_url, "show", "2").splitlines()
    assert lines[3:] == [
        "--- before 2",
        "+++ after 2",
        "~ robot 'A' changed",
        "    ~ param speed: '1' -> '2'",
        "    ~ settings HAD_GPS:0",
        "        --- a/A:HAD_GPS:0",
        "        +++ b/A:HAD_GPS:0",
        "        @@ -1,2 +1,2 @@",
        "         [gps]",
        "        -baud = 9600",
        "        +baud = 4800",
        "    ~ table A:notes",
        "        ~ row 1: text 'v1' -> 'v2'",
        "  ~ table log",
        "      ~ row 1: v 'v1' -> 'v2'",
    ]


def test_show_selection_removal_and_settings_edits(sample: str) -> None:
    cli(sample, "select", "Sancho")
    assert show_cli(sample, 2)["changes"] == {
        "a": "before 2",
        "b": "after 2",
        "equal": False,
        "robots": [],
        "tables": [],
        "selected": {"before": "Picasso", "after": "Sancho"},
    }
    assert cli(sample, "show", "2").splitlines()[-1] == "~ selected: 'Picasso' -> 'Sancho'"

    cli(sample, "robot", "remove", "SENA", "SimRobot")
    changes = shown(sample, 3)["changes"]
    assert changes["robots"] == [
        {"robot": "SENA", "kind": "removed", "changes": []},
        {"robot": "SimRobot", "kind": "removed", "changes": []},
    ]
    assert changes["selected"] is None

    cli(sample, "settings", "set-key", "HAD_GPS", "0", "baud_rate", "4800", "-r", "Picasso")
    (picasso,) = shown(sample, 4)["changes"]["robots"]
    assert picasso["changes"] == [
        {
            "kind": "changed",
            "item": "settings HAD_GPS:0",
            "before": GPS,
            "after": GPS.replace("9600", "4800"),
            "diff": "--- a/Picasso:HAD_GPS:0\n+++ b/Picasso:HAD_GPS:0\n@@ -1,4 +1,4 @@\n"
            " // This is a configuration block for HAD_GPS\n [gps]\n COM_port = COM1\n"
            "-baud_rate = 9600\n+baud_rate = 4800",
        }
    ]

    cli(sample, "param", "unset", "robot_description", "-r", "Sancho")
    (sancho,) = shown(sample, 5)["changes"]["robots"]
    assert sancho == {
        "robot": "Sancho",
        "kind": "changed",
        "changes": [
            {
                "kind": "removed",
                "item": "param robot_description",
                "before": "Sancho, a fair-host robot",
            }
        ],
    }

    cli(sample, "robot", "add", "Fresh")
    cli(sample, "param", "set", "wheels", "4", "-r", "Fresh")
    assert shown(sample, 6)["changes"]["robots"] == [
        {"robot": "Fresh", "kind": "added", "changes": []}
    ]
    assert shown(sample, 7)["changes"]["robots"] == [
        {
            "robot": "Fresh",
            "kind": "changed",
            "changes": [{"kind": "added", "item": "param wheels", "after": "4"}],
        }
    ]
    # The Python API gives the same diff.
    with rpdstore.open_store(sample) as store:
        got = store.show(7)
    assert got.info.id == 7 and got.info.command == "edit"
    assert got.diff.to_json() == show_cli(sample, 7)["changes"]


def test_show_unknown_changeset_is_one_line_error(sample: str, new_store: NewStore) -> None:
    assert one_error(invoke("--db", sample, "show", "9")) == (
        "error: no changeset 9 (changesets are 1..1)"
    )
    assert one_error(invoke("--db", sample, "revert", "9")) == (
        "error: no changeset 9 (changesets are 1..1)"
    )
    empty = new_store("empty")
    cli(empty, "db", "upgrade")
    assert history_cli(empty) == []
    assert one_error(invoke("--db", empty, "show", "1")) == (
        "error: no changeset 1 (the store has no history yet)"
    )
    with rpdstore.open_store(empty) as store, pytest.raises(NotFoundError):
        store.show(1)


# -- revert ----------------------------------------------------------------------------


def test_revert_an_edit(sample: str, tmp_path: Path) -> None:
    right_after = snapshot(sample, tmp_path / "a.db")
    cli(sample, "param", "set", "max_linear_speed", "0.9", "-r", "Picasso", "-r", "Sancho")
    cli(sample, "revert", "2", "-m", "too fast")
    assert snapshot(sample, tmp_path / "b.db") == right_after
    assert history(sample)[0]["message"] == "too fast"
    with rpdstore.open_store(sample) as store:
        assert store.get_param("max_linear_speed", "Picasso") == "0.45"
        assert store.get_param("max_linear_speed", "Sancho") == "0.60"
    # Show of the revert is the edit backwards.
    (sancho, picasso) = shown(sample, 3)["changes"]["robots"]  # in store order
    assert picasso["changes"] == [
        {"kind": "changed", "item": "param max_linear_speed", "before": "0.9", "after": "0.45"}
    ]
    assert sancho["changes"][0]["after"] == "0.60"


def test_revert_an_import_removes_its_robots(sample: str, tmp_path: Path) -> None:
    right_after = snapshot(sample, tmp_path / "a.db")
    more = rpd_file(
        tmp_path / "more.db",
        ["Extra"],
        params={"Extra": [("k", "v")]},
        extra=[LegacyTable("loose", ("a",), (("1",),))],
    )
    cli(sample, "import", more)
    assert cli(sample, "revert", "2") == "changeset 3 reverts changeset 2 (1 robot)\n"
    assert snapshot(sample, tmp_path / "b.db") == right_after  # the loose table went too
    # And the first import: nothing left.
    cli(sample, "revert", "1")
    with rpdstore.open_store(sample) as store:
        assert store.robots() == []
        with pytest.raises(NotFoundError):
            store.robot_name()
        assert store.fleet_at(4) == Fleet()
        assert store.fleet_at(1) == store.fleet_at(3)
    assert shown(sample, 4)["changes"]["selected"] == {"before": "Picasso", "after": None}


def test_revert_a_robot_removal_restores_it_in_place(store_url: str, tmp_path: Path) -> None:
    cli(store_url, "import", EXTRA)  # Picasso (with Picasso:notes), Sancho selected
    before = snapshot(store_url, tmp_path / "a.db")
    cli(store_url, "robot", "remove", "Sancho")
    assert one_error(invoke("--db", store_url, "selected")).startswith("error: ")
    cli(store_url, "revert", "2")
    assert snapshot(store_url, tmp_path / "b.db") == before  # selection, order, tables
    cli(store_url, "robot", "remove", "Picasso")
    cli(store_url, "revert", "4")
    assert snapshot(store_url, tmp_path / "c.db") == before
    with rpdstore.open_store(store_url) as store:
        store.remove_robots([], all_robots=True)
        assert store.robots() == []
        store.revert(6)
        assert store.robots() == ["Picasso", "Sancho"]
        assert store.robot_name() == "Sancho"
    assert snapshot(store_url, tmp_path / "d.db") == before


def test_revert_a_removal_puts_the_robot_back_at_its_place(sample: str, tmp_path: Path) -> None:
    cli(sample, "robot", "remove", "Sancho")
    cli(sample, "robot", "add", "Newcomer")
    cli(sample, "revert", "2")
    with rpdstore.open_store(sample) as store:
        assert store.robots() == ["SENA", "Sancho", "Picasso", "SimRobot", "Newcomer"]
        assert store.aliases("HAD_SONAR", "Sancho") == ["0", "1", "2"]
        assert store.get_param("robot_description", "Sancho") == "Sancho, a fair-host robot"


def test_a_robot_back_where_another_took_its_place_goes_at_the_end(
    sample: str, tmp_path: Path
) -> None:
    with rpdstore.open_store(sample) as store:
        store.remove_robots(["SimRobot"])  # the last one: its position is free again
        store.add_robot("New")
        store.import_file(rpd_file(tmp_path / "n.db", ["Newer"]))
        store.revert(2)
        assert store.robots() == ["SENA", "Sancho", "Picasso", "New", "Newer", "SimRobot"]
        assert [r.name for r in store.fleet_at(1).robots] == [
            "SENA",
            "Sancho",
            "Picasso",
            "SimRobot",
        ]
    engine = sa.create_engine(resolve_url(sample))
    try:
        with engine.connect() as conn:
            positions = conn.execute(sa.text("SELECT position FROM robot")).scalars().all()
    finally:
        engine.dispose()
    assert len(set(positions)) == len(positions) == 6  # RPD_list order is not left to chance


def test_revert_a_rename(store_url: str, tmp_path: Path) -> None:
    cli(store_url, "import", EXTRA)
    before = snapshot(store_url, tmp_path / "a.db")
    cli(store_url, "robot", "rename", "Picasso", "Pablo")
    cli(store_url, "robot", "rename", "Sancho", "Sancho-2")  # the selected one
    with rpdstore.open_store(store_url) as store:
        assert store.robots() == ["Pablo", "Sancho-2"]
        assert store.robot_name() == "Sancho-2"
    cli(store_url, "revert", "3")
    cli(store_url, "revert", "2")
    assert snapshot(store_url, tmp_path / "b.db") == before
    assert [c["robots"] for c in history(store_url)[:2]] == [2, 2]  # old and new names


def test_revert_a_select(sample: str, tmp_path: Path) -> None:
    right_after = snapshot(sample, tmp_path / "a.db")
    cli(sample, "select", "SENA")
    assert cli(sample, "revert", "2") == "changeset 3 reverts changeset 2 (0 robots)\n"
    assert cli(sample, "selected") == "Picasso\n"
    assert snapshot(sample, tmp_path / "b.db") == right_after


def test_revert_refused_when_a_later_change_touched_the_same_item(
    sample: str, tmp_path: Path
) -> None:
    with rpdstore.open_store(sample) as store:
        store.set_param("max_linear_speed", "0.9", robots=["Picasso"])
        store.set_param("max_linear_speed", "1.0", robots=["Picasso"])
    before = content(sample, tmp_path)
    assert one_error(invoke("--db", sample, "revert", "2")) == (
        "error: changeset 2 cannot be reverted: later changes touched the same rows: "
        "robot 'Picasso' param max_linear_speed: after it '0.9', now '1.0', before it '0.45'; "
        "pass --force to revert it anyway"
    )
    with rpdstore.open_store(sample) as store, pytest.raises(ConflictError):
        store.revert(2)
    assert content(sample, tmp_path) == before

    # Two conflicting items: the first is named, the rest counted.
    with rpdstore.open_store(sample) as store:
        store.set_key("HAD_GPS", "0", "baud_rate", "1", robots=["Picasso"])  # 4
        store.set_param("shape_2D", "[0 1; 0 1]", robots=["Picasso"])
        store.set_key("HAD_GPS", "0", "baud_rate", "2", robots=["Picasso"])
        store.set_param("shape_2D", "[0 2; 0 2]", robots=["Picasso"])
    line = one_error(invoke("--db", sample, "revert", "4"))
    assert "robot 'Picasso' settings HAD_GPS:0: after it " in line
    assert "(and" not in line
    # A changeset of two items, both changed since:
    with rpdstore.open_store(sample) as store:
        store.set_param("a", "1", robots=["Picasso", "Sancho"])
        store.set_param("a", "2", robots=["Picasso", "Sancho"])
        top = store.history()[0].id
    line = one_error(invoke("--db", sample, "revert", str(top - 1)))
    assert re.search(
        r"robot '(Picasso|Sancho)' param a: after it '1', now '2', before it None", line
    )
    assert line.endswith("(and 1 more); pass --force to revert it anyway")


def test_revert_of_an_import_refused_when_its_robot_changed_since(
    sample: str, tmp_path: Path
) -> None:
    with rpdstore.open_store(sample) as store:
        store.set_param("max_linear_speed", "0.9", robots=["Picasso"])
    before = content(sample, tmp_path)
    line = one_error(invoke("--db", sample, "revert", "1"))
    assert line == (
        "error: changeset 1 cannot be reverted: later changes touched the same rows: "
        "robot 'Picasso' robot: after it 'present', now 'present', before it 'absent'; "
        "pass --force to revert it anyway"
    )
    assert content(sample, tmp_path) == before


def test_revert_of_a_select_refused_when_the_robot_is_gone(sample: str, tmp_path: Path) -> None:
    with rpdstore.open_store(sample) as store:
        store.select("Sancho")  # 2: was Picasso
        store.remove_robots(["Picasso"])  # 3
    before = content(sample, tmp_path)
    line = one_error(invoke("--db", sample, "revert", "2"))
    assert "'Picasso'" in line, line
    assert content(sample, tmp_path) == before


def test_revert_merges_item_by_item(sample: str, tmp_path: Path) -> None:
    with rpdstore.open_store(sample) as store:
        store.set_param("max_linear_speed", "0.9", robots=["Picasso"])  # 2
        store.set_key("HAD_GPS", "0", "baud_rate", "4800", all_robots=True)  # 3
        store.set_param("max_angular_speed_deg", "90", robots=["Picasso"])  # 4
        store.set_param("max_linear_speed", "0.7", robots=["Sancho"])  # 5
    # Later changes touched Picasso, but other items of it: the revert goes through.
    assert cli(sample, "revert", "2") == "changeset 6 reverts changeset 2 (1 robot)\n"
    with rpdstore.open_store(sample) as store:
        assert store.get_param("max_linear_speed", "Picasso") == "0.45"
        assert store.get_param("max_angular_speed_deg", "Picasso") == "90"
        assert store.settings_for_module("HAD_GPS", robot="Picasso") == GPS.replace("9600", "4800")
        assert store.get_param("max_linear_speed", "Sancho") == "0.7"
        store.revert(3)
        assert store.settings_for_module("HAD_GPS", robot="Picasso") == GPS
        assert store.get_param("max_angular_speed_deg", "Picasso") == "90"
        store.revert(4)
        store.revert(5)
    assert snapshot(sample, tmp_path / "now.db") == snapshot(sample, tmp_path / "at1.db", at=1)


def test_revert_force(sample: str) -> None:
    with rpdstore.open_store(sample) as store:
        store.set_param("max_linear_speed", "0.9", robots=["Picasso", "Sancho"])  # 2
        store.set_param("max_linear_speed", "1.0", robots=["Picasso"])  # 3
        store.set_param("max_angular_speed_deg", "90", robots=["Picasso"])  # 4
    one_error(invoke("--db", sample, "revert", "2"))
    assert cli(sample, "revert", "2", "--force") == "changeset 5 reverts changeset 2 (2 robots)\n"
    with rpdstore.open_store(sample) as store:
        assert store.get_param("max_linear_speed", "Picasso") == "0.45"  # 2's before won
        assert store.get_param("max_linear_speed", "Sancho") == "0.60"
        assert store.get_param("max_angular_speed_deg", "Picasso") == "90"  # kept


def test_forced_revert_does_not_revive_a_removed_robot(sample: str) -> None:
    with rpdstore.open_store(sample) as store:
        store.set_param("k", "v", robots=["SENA"])  # 2
        store.remove_robots(["SENA"])  # 3
    line = one_error(invoke("--db", sample, "revert", "2"))
    assert "robot 'SENA' robot: after it 'present', now 'absent', before it 'present'" in line
    assert cli(sample, "revert", "2", "--force") == "changeset 2: nothing left to revert\n"
    assert [c["id"] for c in history(sample)] == [3, 2, 1]
    with rpdstore.open_store(sample) as store:
        assert "SENA" not in store.robots()


def test_revert_a_revert(sample: str, tmp_path: Path) -> None:
    with rpdstore.open_store(sample) as store:
        store.set_param("max_linear_speed", "0.9", robots=["Picasso"])
    at2 = snapshot(sample, tmp_path / "a.db")
    cli(sample, "revert", "2")
    assert snapshot(sample, tmp_path / "b.db") == snapshot(sample, tmp_path / "c.db", at=1)
    # Reverting 2 again finds nothing left to undo, and writes nothing.
    assert cli(sample, "revert", "2") == "changeset 2: nothing left to revert\n"
    assert cli(sample, "revert", "3") == "changeset 4 reverts changeset 3 (1 robot)\n"
    assert snapshot(sample, tmp_path / "d.db") == at2
    assert history(sample)[0]["reverts"] == 3
    cli(sample, "revert", "4")
    assert snapshot(sample, tmp_path / "e.db") == snapshot(sample, tmp_path / "f.db", at=1)


# -- the store in the past -------------------------------------------------------------


def test_export_at_is_exactly_the_store_then(sample: str, tmp_path: Path) -> None:
    out = tmp_path / "x.db"
    then = {1: snapshot(sample, out)}
    binary_then = export(sample, out, "-f", "binary")
    picasso_then = export(sample, out, "-r", "Picasso", "--select", "Picasso")
    edits: list[tuple[str, ...]] = [
        ("param", "set", "max_linear_speed", "0.9", "-r", "Picasso"),
        ("settings", "set-key", "HAD_SONAR", "*", "COM_port", "COM9", "-r", "Sancho"),
        ("robot", "remove", "SENA"),
        ("robot", "rename", "Picasso", "Pablo"),
        ("select", "SimRobot"),
        ("robot", "copy", "Sancho", "Sancho-2"),
        ("revert", "4"),
    ]
    for n, args in enumerate(edits, start=2):
        cli(sample, *args)
        then[n] = snapshot(sample, out)
    assert len(set(then.values())) == len(then)  # every changeset changed the export
    for n, data in then.items():
        assert export(sample, out, "--at", str(n)) == data, n
    assert export(sample, out, "--at", "1", "-f", "binary") == binary_then
    assert export(sample, out, "--at", "1", "-r", "Picasso", "--select", "Picasso") == (
        picasso_then
    )
    with rpdstore.open_store(sample) as store:
        assert store.fleet_at(5).selected == "Pablo"
        assert [r.name for r in store.fleet_at(5).robots] == ["Sancho", "Pablo", "SimRobot"]
        assert [r.name for r in store.fleet_at(0).robots] == []
    assert export(sample, out, "--at", "0") == (
        b'\xef\xbb\xbf<?xml version="1.0" encoding="utf-8"?>\n<CSimpleDatabase-MRPT-Object/>\n'
    )
    assert one_error(invoke("--db", sample, "export", out, "--at", "99")) == (
        "error: no changeset 99 (changesets are 1..8)"
    )
    line = one_error(invoke("--db", sample, "export", out, "--at", "5", "-r", "Picasso"))
    assert line == "error: unknown robot 'Picasso' at that changeset"
    assert not out.exists()
    one_error(invoke("--db", sample, "export", "--per-robot", tmp_path / "d", "--at", "1"), 2)


def test_diff_against_changesets(sample: str) -> None:
    assert invoke("--db", sample, "diff", "@1", "store").exit_code == 0
    cli(sample, "param", "set", "max_linear_speed", "0.9", "-r", "Picasso")
    for a, b, code in (
        ("@1", "@1", 0),
        ("@2", "store", 0),
        ("@1", "@2", 3),
        ("@1", "store", 3),
        ("store", "@1", 3),
        ("@0", "@1", 3),
    ):
        r = invoke("--db", sample, "diff", a, b)
        assert r.exit_code == code, (a, b, r.stdout, r.stderr)
    r = invoke("--db", sample, "diff", "@1", "@2")
    assert r.stdout.splitlines() == [
        "--- @1",
        "+++ @2",
        "~ robot 'Picasso' changed",
        "    ~ param max_linear_speed: '0.45' -> '0.9'",
    ]
    assert invoke("--db", sample, "diff", "@2", "store").stdout == (
        "@2 and store hold the same robots and tables\n"
    )
    data = json.loads(invoke("--db", sample, "diff", "store", "@1", "--json").stdout)
    assert data["equal"] is False
    assert data["robots"] == [
        {
            "robot": "Picasso",
            "kind": "changed",
            "changes": [
                {
                    "kind": "changed",
                    "item": "param max_linear_speed",
                    "before": "0.9",
                    "after": "0.45",
                }
            ],
        }
    ]
    assert one_error(invoke("--db", sample, "diff", "@7", "store")) == (
        "error: no changeset 7 (changesets are 1..2)"
    )
    assert one_error(invoke("--db", sample, "diff", "@x", "store")) == (
        "error: @x: a changeset side is @NUMBER (see 'rpdstore history')"
    )
    assert invoke("--db", sample, "diff", "@1", SAMPLE).exit_code == 0


# -- history ---------------------------------------------------------------------------


def test_history_robot_filter_and_json(sample: str) -> None:
    with rpdstore.open_store(sample) as store:
        store.set_param("k", "1", robots=["Picasso"])  # 2
        store.set_param("k", "1", robots=["Sancho"])  # 3
        store.select("Sancho")  # 4
        store.rename_robot("Picasso", "Pablo")  # 5
        store.set_param("k", "2", all_robots=True)  # 6
    ids = {
        robot: [c["id"] for c in history_cli(sample, "--robot", robot)]
        for robot in ("Picasso", "Sancho", "Pablo", "SENA", "nobody")
    }
    assert ids == {
        "Picasso": [5, 2, 1],
        "Sancho": [6, 3, 1],
        "Pablo": [6, 5],
        "SENA": [6, 1],
        "nobody": [],
    }
    assert [c["id"] for c in history_cli(sample, "-r", "Pablo")] == [6, 5]
    everything = history_cli(sample)
    assert [c["id"] for c in everything] == [6, 5, 4, 3, 2, 1]
    for c in everything:
        assert set(c) == INFO_KEYS
        assert isinstance(c["time"], str) and c["time"].endswith("+00:00")
    assert [c["robots"] for c in everything] == [4, 2, 0, 1, 1, 4]
    assert [c["selection"] for c in everything] == [False, False, True, False, False, True]
    assert [c["command"] for c in everything] == [
        "edit",
        "edit",
        "select",
        "edit",
        "edit",
        "import",
    ]
    # The text form: a table of the same rows, newest first.
    text = cli(sample, "history", "--robot", "Sancho")
    rows = [line.split("│")[1].strip() for line in text.splitlines() if line.startswith("│")]
    assert [r for r in rows if r] == ["6", "3", "1"]
    assert "changeset" in text.splitlines()[1] and "actor" in text
    with rpdstore.open_store(sample) as store:
        assert [c.id for c in store.history("Sancho")] == [6, 3, 1]
        assert [c.to_json() for c in store.history()] == everything


# -- db copy ---------------------------------------------------------------------------


def test_db_copy_keeps_the_history(tmp_path: Path, store_url: str) -> None:
    source = str(tmp_path / "source.sqlite")
    with rpdstore.open_store(source) as store:
        store.import_file(SAMPLE)
        store.import_file(EXTRA, replace=True, actor="ann", message="extras")
        store.set_param("max_linear_speed", "0.9", robots=["Picasso"])
        store.remove_robots(["SENA"])
        store.select("SimRobot")
    ok(invoke("db", "copy", source, store_url))
    assert history_cli(store_url) == history_cli(source)
    out = tmp_path / "x.db"
    for n in range(0, 6):
        assert snapshot(store_url, out, at=n) == snapshot(source, out, at=n)
        if n:
            assert show_cli(store_url, n) == show_cli(source, n)
    # History keeps going on the copy, with fresh ids, and reverts reach back.
    for url in (source, store_url):
        assert cli(url, "revert", "4") == "changeset 6 reverts changeset 4 (1 robot)\n"
        assert cli(url, "revert", "3") == "changeset 7 reverts changeset 3 (1 robot)\n"
    assert snapshot(store_url, out) == snapshot(source, out)
    with rpdstore.open_store(store_url) as copied:
        assert "SENA" in copied.robots()
        assert [c.id for c in copied.history("SENA")] == [6, 4, 1]


# -- a store from before history -------------------------------------------------------


def store_at_0001(url: str) -> None:
    """A store migrated to 0001 (no history tables) holding robots A and B, A selected."""
    engine = make_engine(resolve_url(url), create=True)
    try:
        migrate.upgrade(engine, "0001")
        with write_transaction(engine) as conn:
            conn.execute(
                sa.insert(Robot),
                [
                    {"id": 1, "name": "A", "position": 0},
                    {"id": 2, "name": "B", "position": 1},
                ],
            )
            conn.execute(
                sa.insert(GlobalParam),
                [
                    {"robot_id": 1, "position": 0, "name": "speed", "value": "0.5"},
                    {"robot_id": 1, "position": 1, "name": "wheels", "value": "4"},
                    {"robot_id": 2, "position": 0, "name": "speed", "value": "0.3"},
                ],
            )
            conn.execute(
                sa.insert(ModuleSettings),
                [{"robot_id": 1, "module": "HAD_GPS", "alias": "0", "config": "[gps]\nb = 1\n"}],
            )
            conn.execute(
                sa.insert(OpaqueTable),
                [
                    {
                        "name": "A:notes",
                        "position": 0,
                        "fields": ["text"],
                        "records": [["old"]],
                        "robot_id": 1,
                    },
                    {
                        "name": "loose",
                        "position": 1,
                        "fields": ["k"],
                        "records": [["1"]],
                        "robot_id": None,
                    },
                ],
            )
            conn.execute(sa.insert(Selection).values(id=1, robot_id=1))
    finally:
        engine.dispose()


def test_store_from_0001_edits_and_reverts_robots_without_history(
    store_url: str, tmp_path: Path
) -> None:
    store_at_0001(store_url)
    line = one_error(invoke("--db", store_url, "param", "set", "speed", "1", "-r", "A"))
    assert "run 'rpdstore db upgrade'" in line
    cli(store_url, "db", "upgrade")
    assert history(store_url) == []
    out = tmp_path / "x.db"
    before = snapshot(store_url, out)
    assert export(store_url, out, "--at", "0") == before

    assert cli(store_url, "param", "set", "speed", "1", "-r", "A") == (
        "changeset 1: 1 robot changed\n"
    )
    assert shown(store_url, 1)["changes"]["robots"] == [
        {
            "robot": "A",
            "kind": "changed",
            "changes": [{"kind": "changed", "item": "param speed", "before": "0.5", "after": "1"}],
        }
    ]
    assert snapshot(store_url, out, at=0) == before
    cli(store_url, "revert", "1")
    assert snapshot(store_url, out) == before

    cli(store_url, "robot", "rename", "A", "Alpha")  # 3: A:notes follows, and the selection
    with rpdstore.open_store(store_url) as store:
        assert store.robot_name() == "Alpha"
        assert store.get_param("wheels", "Alpha") == "4"
    cli(store_url, "robot", "remove", "B")  # 4: a robot touched for the first time
    cli(store_url, "settings", "set-key", "HAD_GPS", "0", "b", "2", "-r", "Alpha")  # 5
    assert one_error(invoke("--db", store_url, "revert", "3")) == (
        "error: changeset 3 cannot be reverted: later changes touched the same rows: "
        "robot 'Alpha' robot: after it 'present', now 'present', before it 'absent'; "
        "pass --force to revert it anyway"
    )
    cli(store_url, "revert", "5")
    cli(store_url, "revert", "4")
    with rpdstore.open_store(store_url) as store:
        assert store.robots() == ["Alpha", "B"]
        store.revert(3)
        assert store.robots() == ["A", "B"]
        assert store.robot_name() == "A"
        assert store.settings_for_module("HAD_GPS", robot="A") == "[gps]\nb = 1\n"
    assert snapshot(store_url, out) == before
    assert snapshot(store_url, out, at=2) == before
    assert snapshot(store_url, out, at=0) == before


def test_a_replace_import_taking_another_robots_table_is_recorded_and_revertable(
    store_url: str, tmp_path: Path
) -> None:
    own = LegacyTable("A:extra", ("f",), (("orig",),))
    a = rpd_file(tmp_path / "a.db", ["A"], params={"A": [("a", "1")]}, extra=[own])
    taker = LegacyTable("A:extra", ("f",), (("taken",),))
    b = rpd_file(tmp_path / "b.db", ["B"], params={"B": [("b", "1")]}, extra=[taker])
    with rpdstore.open_store(store_url) as store:
        store.import_file(a)
        first = store.fleet_at(1)
        store.import_file(b, on_conflict="replace")
        # The state before changeset 2 still has A's own table ...
        assert store.fleet_at(1) == first
        assert [(o.name, o.robot, o.records) for o in first.opaque] == [
            ("A:extra", "A", (("orig",),))
        ]
        # ... and reverting 2 brings it back where it was.
        store.revert(2)
        now = store.fleet_at(3)
    assert [r.name for r in now.robots] == ["A"]
    assert [(o.name, o.robot, o.records) for o in now.opaque] == [("A:extra", "A", (("orig",),))]


def test_export_at_does_not_go_with_per_robot(sample: str, tmp_path: Path) -> None:
    line = one_error(
        invoke("--db", sample, "export", "--per-robot", tmp_path / "d", "--at", "1"), 2
    )
    assert line == (
        "error: --at does not go with --per-robot: deployment files are of the store now"
    )
    assert not (tmp_path / "d").exists()
