"""Two-way sync of linked legacy files (`rpdstore sync`), on real files and real stores."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import no_bug, ok, one_error, rpd_file, usage_error
from typer.testing import CliRunner, Result

import rpdstore.sync
from rpdstore.cli import app
from rpdstore.errors import OutputError
from rpdstore.importers.csimpledb.document import LegacyTable
from rpdstore.importers.csimpledb.files import read_fleet
from rpdstore.store import open_store

RUNNER = CliRunner()


def run(*args: object, input: str | None = None) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args], input=input)


def fleet_file(path: Path, speed_a: str = "0.5", gps_b: str = "[gps]\nbaud = 4800\n") -> Path:
    return rpd_file(
        path,
        ["A", "B"],
        selected="B",
        params={"A": [("max_speed", speed_a), ("wheels", "4")], "B": [("max_speed", "0.3")]},
        settings={"A": {("HAD_SONAR", "0"): "n = 8\n"}, "B": {("HAD_GPS", "0"): gps_b}},
    )


def params_of(path: Path, robot: str) -> dict[str, str]:
    _src, fleet = read_fleet(path)
    (r,) = [r for r in fleet.robots if r.name == robot]
    return {p.name: p.value for p in r.params}


def history_len(db: str) -> int:
    with open_store(db) as store:
        return len(store.history())


@pytest.fixture
def db(store_url: str, tmp_path: Path) -> tuple[str, Path]:
    """A store with one linked file (A and B)."""
    path = fleet_file(tmp_path / "deploy" / "fleet.db")
    ok(run("--db", store_url, "import", path))
    return store_url, path


def test_import_links_and_an_untouched_file_is_unchanged(db: tuple[str, Path]) -> None:
    url, path = db
    before = path.read_bytes()
    out = ok(run("--db", url, "sync", path))
    assert "1 unchanged" in out
    assert path.read_bytes() == before
    assert history_len(url) == 1  # the import only


def test_store_change_rewrites_the_file(db: tuple[str, Path]) -> None:
    url, path = db
    ok(run("--db", url, "param", "set", "max_speed", "0.9", "-r", "A"))
    out = ok(run("--db", url, "sync", path))
    assert "store changed: file rewritten" in out and "'0.5' -> '0.9'" in out
    assert params_of(path, "A") == {"max_speed": "0.9", "wheels": "4"}
    _src, fleet = read_fleet(path)
    assert fleet.selected == "B"  # the file's own selection is kept
    assert [r.name for r in fleet.robots] == ["A", "B"]
    # Now file and store agree: the next sync has nothing to do, and wrote no changeset.
    assert "1 unchanged" in ok(run("--db", url, "sync", path))
    assert history_len(url) == 2
    assert run("--db", url, "diff", path, "store").exit_code == 0


def test_file_change_goes_into_the_store_as_one_changeset(db: tuple[str, Path]) -> None:
    url, path = db
    fleet_file(path, speed_a="0.7")
    out = ok(run("--db", url, "sync", path, "--actor", "ops", "-m", "field fix"))
    assert "file changed: store updated" in out
    assert ok(run("--db", url, "param", "max_speed", "-r", "A")) == "0.7\n"
    with open_store(url) as store:
        (cs, *_rest) = store.history()
        assert (cs.command, cs.actor, cs.message, cs.robots) == ("sync", "ops", "field fix", 1)
    assert "1 unchanged" in ok(run("--db", url, "sync", path))


def test_changes_to_different_items_merge(db: tuple[str, Path]) -> None:
    url, path = db
    ok(run("--db", url, "param", "set", "wheels", "6", "-r", "A"))  # store: A.wheels
    fleet_file(path, speed_a="0.7", gps_b="[gps]\nbaud = 9600\n")  # file: A.max_speed, B's GPS
    out = ok(run("--db", url, "sync", path))
    assert "both changed: merged" in out
    assert params_of(path, "A") == {"max_speed": "0.7", "wheels": "6"}
    assert ok(run("--db", url, "param", "max_speed", "-r", "A")) == "0.7\n"
    assert ok(run("--db", url, "settings", "HAD_GPS", "0", "-r", "B")) == "[gps]\nbaud = 9600\n"
    assert run("--db", url, "diff", path, "store").exit_code == 0
    assert "1 unchanged" in ok(run("--db", url, "sync", path))


def test_the_same_item_changed_both_ways_is_a_conflict_and_changes_nothing(
    db: tuple[str, Path],
) -> None:
    url, path = db
    ok(run("--db", url, "param", "set", "max_speed", "0.9", "-r", "A"))
    ok(run("--db", url, "param", "set", "wheels", "6", "-r", "A"))
    fleet_file(path, speed_a="0.7")
    file_bytes = path.read_bytes()
    changesets = history_len(url)
    r = run("--db", url, "sync", path)
    no_bug(r)
    assert r.exit_code == 3
    assert "robot 'A' param max_speed: base '0.5', store '0.9', file '0.7'" in r.stdout
    assert path.read_bytes() == file_bytes  # the file is untouched ...
    assert history_len(url) == changesets  # ... and so is the store
    assert ok(run("--db", url, "param", "wheels", "-r", "A")) == "6\n"  # not even merged
    # --json lists the conflict with all three values.
    r = run("--db", url, "sync", path, "--json")
    assert r.exit_code == 3
    (entry,) = json.loads(r.stdout)
    assert entry["status"] == "conflict"
    assert entry["conflicts"] == [
        {"robot": "A", "item": "param max_speed", "base": "0.5", "store": "0.9", "file": "0.7"}
    ]


@pytest.mark.parametrize(("prefer", "speed"), [("store", "0.9"), ("file", "0.7")])
def test_prefer_settles_conflicts(db: tuple[str, Path], prefer: str, speed: str) -> None:
    url, path = db
    ok(run("--db", url, "param", "set", "max_speed", "0.9", "-r", "A"))
    ok(run("--db", url, "param", "set", "wheels", "6", "-r", "A"))
    fleet_file(path, speed_a="0.7")
    ok(run("--db", url, "sync", path, "--prefer", prefer))
    assert params_of(path, "A") == {"max_speed": speed, "wheels": "6"}
    assert ok(run("--db", url, "param", "max_speed", "-r", "A")) == f"{speed}\n"
    assert run("--db", url, "diff", path, "store").exit_code == 0


def test_dry_run_prints_the_plan_and_writes_nothing(db: tuple[str, Path], tmp_path: Path) -> None:
    url, path = db
    ok(run("--db", url, "param", "set", "wheels", "6", "-r", "A"))
    fleet_file(path, speed_a="0.7")
    new = fleet_file(tmp_path / "deploy" / "other.db", speed_a="1")
    new = rpd_file(new, ["C"], params={"C": [("x", "1")]})
    before = {p: p.read_bytes() for p in (path, new)}
    changesets = history_len(url)
    out = ok(run("--db", url, "sync", tmp_path / "deploy", "--dry-run"))
    assert "both changed: would merge" in out
    assert "not linked: would import and link" in out
    assert "'0.5' -> '0.7'" in out and "'4' -> '6'" in out
    assert {p: p.read_bytes() for p in before} == before
    assert history_len(url) == changesets


def test_an_unlinked_file_is_imported_and_linked(db: tuple[str, Path], tmp_path: Path) -> None:
    url, _path = db
    new = rpd_file(tmp_path / "c.db", ["C"], params={"C": [("x", "1")]})
    assert "imported and linked" in ok(run("--db", url, "sync", new))
    assert ok(run("--db", url, "param", "x", "-r", "C")) == "1\n"
    ok(run("--db", url, "param", "set", "x", "2", "-r", "C"))
    assert "file rewritten" in ok(run("--db", url, "sync", new))
    assert params_of(new, "C") == {"x": "2"}


def test_no_paths_syncs_every_linked_file(db: tuple[str, Path], tmp_path: Path) -> None:
    url, path = db
    other = rpd_file(tmp_path / "c.db", ["C"], params={"C": [("x", "1")]})
    ok(run("--db", url, "import", other))
    ok(run("--db", url, "param", "set", "x", "2", "-r", "C"))
    ok(run("--db", url, "param", "set", "wheels", "5", "-r", "A"))
    out = ok(run("--db", url, "sync"))
    assert "2 files: 2 to-file" in out
    assert params_of(other, "C") == {"x": "2"}
    assert params_of(path, "A")["wheels"] == "5"


def test_robots_added_and_removed_on_either_side(db: tuple[str, Path]) -> None:
    url, path = db
    # The file drops B and gains C: the store follows, removing B only with --force.
    rpd_file(
        path,
        ["A", "C"],
        selected="A",
        params={"A": [("max_speed", "0.5"), ("wheels", "4")], "C": [("max_speed", "1")]},
        settings={"A": {("HAD_SONAR", "0"): "n = 8\n"}},
    )
    changesets = history_len(url)
    line = one_error(run("--db", url, "sync", path))
    assert line == (
        f"error: {path}: would remove 1 robot from the store ('B', gone from the file): "
        "nothing changed; see the plan with --dry-run, and pass --force to remove them"
    )
    assert history_len(url) == changesets
    with open_store(url) as store:
        assert store.robots() == ["A", "B"]
    ok(run("--db", url, "sync", path, "--force"))
    with open_store(url) as store:
        assert store.robots() == ["A", "C"]
    # The store removes C: the file follows, with --force.
    ok(run("--db", url, "robot", "remove", "C"))
    before = path.read_bytes()
    line = one_error(run("--db", url, "sync", path))
    assert "would remove 1 robot from the file ('C', gone from the store)" in line
    assert path.read_bytes() == before
    ok(run("--db", url, "sync", path, "--force"))
    _src, fleet = read_fleet(path)
    assert [r.name for r in fleet.robots] == ["A"]
    assert fleet.selected == "A"


def test_a_dry_run_says_which_robots_a_sync_would_remove(db: tuple[str, Path]) -> None:
    url, path = db
    ok(run("--db", url, "robot", "add", "D"))  # not in the file: the file is not asked
    rpd_file(path, ["A"], selected="A", params={"A": [("max_speed", "0.5"), ("wheels", "4")]},
             settings={"A": {("HAD_SONAR", "0"): "n = 8\n"}})  # fmt: skip
    before = path.read_bytes()
    out = ok(run("--db", url, "sync", path, "--dry-run"))
    assert "file changed: would update the store" in out
    assert (
        "note: would remove 1 robot from the store ('B', gone from the file): needs --force"
    ) in out
    (plan,) = json.loads(ok(run("--db", url, "sync", path, "--dry-run", "--json")))
    assert (plan["removes_from_store"], plan["removes_from_file"]) == (["B"], [])
    # With --force the plan is the same but needs nothing more.
    out = ok(run("--db", url, "sync", path, "--dry-run", "--force"))
    assert "needs --force" not in out and "- robot 'B' removed" in out
    assert path.read_bytes() == before
    (done,) = json.loads(ok(run("--db", url, "sync", path, "--force", "--json")))
    assert done["status"] == "to-store" and done["removes_from_store"] == ["B"]
    with open_store(url) as store:
        assert store.robots() == ["A", "D"]


def test_export_over_a_linked_file_needs_force_and_moves_the_link(
    db: tuple[str, Path], tmp_path: Path
) -> None:
    url, path = db
    before = path.read_bytes()
    line = one_error(run("--db", url, "export", path, "-r", "A", "--select", "A"))
    assert line == (
        f"error: {path} is linked to the store for sync (robots 'A', 'B', synced at "
        "changeset 1): pass --force to overwrite it, and the link then follows the exported file"
    )
    assert path.read_bytes() == before
    ok(run("--db", url, "export", tmp_path / "other.db"))  # a file of no link: no --force
    changesets = history_len(url)
    ok(run("--db", url, "export", path, "-r", "A", "--select", "A", "--force"))
    _src, fleet = read_fleet(path)
    assert [r.name for r in fleet.robots] == ["A"] and fleet.selected == "A"
    assert history_len(url) == changesets  # moving the link is no change to the store
    # Sync takes the export for what the file holds: B is not removed from the store.
    assert "1 unchanged" in ok(run("--db", url, "sync", path))
    with open_store(url) as store:
        assert store.robots() == ["A", "B"]
    ok(run("--db", url, "param", "set", "wheels", "9", "-r", "A", "-r", "B"))
    assert "store changed: file rewritten" in ok(run("--db", url, "sync", path))
    assert params_of(path, "A")["wheels"] == "9"
    _src, fleet = read_fleet(path)
    assert [r.name for r in fleet.robots] == ["A"]


def test_export_at_a_changeset_over_a_linked_file_syncs_forward(db: tuple[str, Path]) -> None:
    url, path = db
    ok(run("--db", url, "param", "set", "wheels", "5", "-r", "A"))  # changeset 2
    ok(run("--db", url, "sync", path))
    assert params_of(path, "A")["wheels"] == "5"
    ok(run("--db", url, "export", path, "--at", "1", "--force"))
    assert params_of(path, "A")["wheels"] == "4"
    # The link's base is changeset 1, what the file now holds: the store's later
    # change is the store's, so the file takes it (it is not undone in the store).
    assert "store changed: file rewritten" in ok(run("--db", url, "sync", path))
    assert params_of(path, "A")["wheels"] == "5"
    assert ok(run("--db", url, "param", "wheels", "-r", "A")) == "5\n"


def test_removed_in_the_store_and_changed_in_the_file_conflicts(db: tuple[str, Path]) -> None:
    url, path = db
    ok(run("--db", url, "robot", "remove", "A"))
    fleet_file(path, speed_a="0.7")
    r = run("--db", url, "sync", path)
    assert r.exit_code == 3
    assert "robot 'A' robot: base 'present', store 'absent', file 'present'" in r.stdout


def test_opaque_tables_merge_as_items(store_url: str, tmp_path: Path) -> None:
    log = LegacyTable("maintenance_log", ("date", "what"), (("2026-01-01", "oil"),))
    path = rpd_file(tmp_path / "f.db", ["A"], params={"A": [("k", "1")]}, extra=[log])
    ok(run("--db", store_url, "import", path))
    changed = LegacyTable("maintenance_log", ("date", "what"), (("2026-02-01", "tyres"),))
    rpd_file(path, ["A"], params={"A": [("k", "1")]}, extra=[changed])
    out = ok(run("--db", store_url, "sync", path))
    assert "table maintenance_log" in out
    with open_store(store_url) as store:
        (table,) = store.fleet_at(history_len(store_url)).opaque
    assert table.records == (("2026-02-01", "tyres"),)


def test_robots_skipped_at_import_stay_the_files_own(store_url: str, tmp_path: Path) -> None:
    first = rpd_file(tmp_path / "a.db", ["A"], params={"A": [("k", "store")]})
    ok(run("--db", store_url, "import", first))
    second = rpd_file(
        tmp_path / "b.db", ["A", "B"], params={"A": [("k", "file")], "B": [("k", "1")]}
    )
    ok(run("--db", store_url, "import", second, "--on-conflict", "skip"))
    ok(run("--db", store_url, "param", "set", "k", "2", "-r", "B"))
    ok(run("--db", store_url, "sync", second))
    assert params_of(second, "A") == {"k": "file"}  # left alone
    assert params_of(second, "B") == {"k": "2"}
    assert ok(run("--db", store_url, "param", "k", "-r", "A")) == "store\n"


def test_binary_files_are_rewritten_in_their_format(store_url: str, tmp_path: Path) -> None:
    path = rpd_file(tmp_path / "f.bin", ["A"], params={"A": [("k", "1")]}, binary=True)
    ok(run("--db", store_url, "import", path))
    ok(run("--db", store_url, "param", "set", "k", "2", "-r", "A"))
    ok(run("--db", store_url, "sync", path))
    src, _fleet = read_fleet(path)
    assert src.format == "binary"
    assert params_of(path, "A") == {"k": "2"}


def test_a_failed_file_write_leaves_file_and_store_as_they_were(
    db: tuple[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    url, path = db
    ok(run("--db", url, "param", "set", "wheels", "6", "-r", "A"))
    fleet_file(path, speed_a="0.7")  # both sides changed: the store would change too
    before = path.read_bytes()
    changesets = history_len(url)

    def broken(target: object, data: bytes) -> None:
        raise OutputError(f"{target}: cannot write: disk full")

    monkeypatch.setattr(rpdstore.sync, "atomic_write", broken)
    r = run("--db", url, "sync", path)
    assert r.exit_code == 1 and "disk full" in r.stderr
    assert path.read_bytes() == before
    assert history_len(url) == changesets
    assert ok(run("--db", url, "param", "max_speed", "-r", "A")) == "0.5\n"
    monkeypatch.undo()
    ok(run("--db", url, "sync", path))  # and a later sync still merges cleanly
    assert params_of(path, "A") == {"max_speed": "0.7", "wheels": "6"}


def test_usage_errors(db: tuple[str, Path]) -> None:
    url, path = db
    text = usage_error(run("--db", url, "sync", path, "--prefer", "nobody"))
    assert "'nobody' is not one of 'store', 'file'" in text
    text = usage_error(run("--db", url, "sync", path, "--on-conflict", "maybe"))
    assert "'maybe' is not one of 'error', 'skip', 'replace'" in text


def test_deployment_files_link_as_they_are_and_follow_the_store(
    db: tuple[str, Path], tmp_path: Path
) -> None:
    url, _path = db
    deploy = tmp_path / "out"
    ok(run("--db", url, "export", "--per-robot", deploy))
    changesets = history_len(url)
    out = ok(run("--db", url, "sync", deploy))
    assert out.count("linked as it is") == 2
    assert history_len(url) == changesets  # linking wrote no changeset
    ok(run("--db", url, "param", "set", "wheels", "8", "-r", "A"))
    out = ok(run("--db", url, "sync", deploy))
    assert "A.db: store changed: file rewritten" in out and "1 to-file, 1 unchanged" in out
    _src, fleet = read_fleet(deploy / "A.db")
    assert fleet.selected == "A" and [r.name for r in fleet.robots] == ["A"]
    assert params_of(deploy / "A.db", "A")["wheels"] == "8"
    # A deployment file edited on the robot flows back into the store.
    rpd_file(deploy / "B.db", ["B"], selected="B", params={"B": [("max_speed", "0.4")]},
             settings={"B": {("HAD_GPS", "0"): "[gps]\nbaud = 4800\n"}})  # fmt: skip
    ok(run("--db", url, "sync", deploy / "B.db"))
    assert ok(run("--db", url, "param", "max_speed", "-r", "B")) == "0.4\n"


def test_a_robot_renamed_in_the_store_is_renamed_in_its_files(
    store_url: str, tmp_path: Path
) -> None:
    path = rpd_file(tmp_path / "a.db", ["A"], selected="A", params={"A": [("k", "1")]})
    ok(run("--db", store_url, "import", path))
    ok(run("--db", store_url, "robot", "rename", "A", "A2"))
    out = ok(run("--db", store_url, "sync", path))
    assert "it now selects 'A2'" in out
    _src, fleet = read_fleet(path)
    assert [r.name for r in fleet.robots] == ["A2"] and fleet.selected == "A2"
    assert params_of(path, "A2") == {"k": "1"}
    assert "1 unchanged" in ok(run("--db", store_url, "sync", path))


def test_a_rename_does_not_excuse_another_robots_removal_from_the_file(
    store_url: str, tmp_path: Path
) -> None:
    """A renamed in the store (and deleted from the file meanwhile), B removed in the store:
    writing B's removal into the file still takes --force."""
    path = rpd_file(tmp_path / "f.db", ["A", "B", "C"], params={"A": [("k", "1")]})
    ok(run("--db", store_url, "import", path))
    ok(run("--db", store_url, "robot", "rename", "A", "A2"))
    ok(run("--db", store_url, "robot", "remove", "B"))
    rpd_file(path, ["B", "C"])
    before = path.read_bytes()
    line = one_error(run("--db", store_url, "sync", path))
    assert "'B'" in line and "'A'" not in line and "--force" in line
    assert path.read_bytes() == before
    ok(run("--db", store_url, "sync", path, "--force"))
    _src, fleet = read_fleet(path)
    assert "B" not in [r.name for r in fleet.robots]


def test_a_merge_keeps_repeated_parameters_in_their_order(store_url: str, tmp_path: Path) -> None:
    params = [("a", "1"), ("b", "2"), ("a", "3")]
    path = rpd_file(tmp_path / "a.db", ["A"], params={"A": params})
    ok(run("--db", store_url, "import", path))
    ok(run("--db", store_url, "param", "set", "b", "5", "-r", "A"))
    rpd_file(path, ["A"], params={"A": [*params, ("c", "9")]})
    assert "both changed: merged" in ok(run("--db", store_url, "sync", path))
    _src, fleet = read_fleet(path)
    assert [tuple(p) for p in fleet.robots[0].params] == [
        ("a", "1"), ("b", "5"), ("a", "3"), ("c", "9")
    ]  # fmt: skip
    assert run("--db", store_url, "diff", path, "store").exit_code == 0


def test_a_file_bringing_a_table_the_store_keeps_elsewhere_fails_in_one_line(
    store_url: str, tmp_path: Path
) -> None:
    a = rpd_file(tmp_path / "a.db", ["A"], params={"A": [("k", "1")]})
    ok(run("--db", store_url, "import", a))
    extra = LegacyTable("A:extra", ("f",), (("from b",),))  # kept verbatim: A is not in b
    ok(run("--db", store_url, "import", rpd_file(tmp_path / "b.db", ["B"], extra=[extra])))
    mine = LegacyTable("A:extra", ("f",), (("from a",),))
    rpd_file(a, ["A"], params={"A": [("k", "1")]}, extra=[mine])
    before = history_len(store_url)
    r = run("--db", store_url, "sync", a)
    assert r.exit_code == 1
    assert one_line_error(r).endswith(
        "robot 'A' brings table 'A:extra', which the store already keeps for another robot or "
        "for none"
    )
    assert history_len(store_url) == before


def test_files_later_in_a_run_see_what_earlier_ones_changed(
    db: tuple[str, Path], tmp_path: Path
) -> None:
    url, path = db
    deploy = tmp_path / "z-deploy"  # after deploy/ in the walk
    ok(run("--db", url, "export", "--per-robot", deploy))
    ok(run("--db", url, "sync", deploy))
    fleet_file(path, speed_a="0.8")
    out = ok(run("--db", url, "sync", path, deploy))
    assert "file changed: store updated" in out and "A.db: store changed: file rewritten" in out
    assert params_of(deploy / "A.db", "A")["max_speed"] == "0.8"


def one_line_error(r: Result) -> str:
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


def test_tables_skipped_at_import_stay_the_files_own(store_url: str, tmp_path: Path) -> None:
    one = LegacyTable("shared", ("f",), (("one",),))
    ok(run("--db", store_url, "import", rpd_file(tmp_path / "a.db", ["A"], extra=[one])))
    two = LegacyTable("shared", ("f",), (("two",),))
    b = rpd_file(tmp_path / "b.db", ["B"], params={"B": [("k", "1")]}, extra=[two])
    ok(run("--db", store_url, "import", b, "--on-conflict", "skip"))
    ok(run("--db", store_url, "param", "set", "k", "2", "-r", "B"))
    assert "file rewritten" in ok(run("--db", store_url, "sync", b))  # no conflict on 'shared'
    _src, fleet = read_fleet(b)
    assert [(o.name, o.records) for o in fleet.opaque] == [("shared", (("two",),))]
    with open_store(store_url) as store:
        (table,) = store.fleet_at(history_len(store_url)).opaque
    assert table.records == (("one",),)  # the store keeps its own
    assert "1 unchanged" in ok(run("--db", store_url, "sync", b))


def test_a_file_table_named_like_a_robots_own_table_fails_in_one_line(
    store_url: str, tmp_path: Path
) -> None:
    own = LegacyTable("A:log", ("f",), (("a",),))
    ok(run("--db", store_url, "import", rpd_file(tmp_path / "a.db", ["A"], extra=[own])))
    b = rpd_file(tmp_path / "b.db", ["B"], params={"B": [("k", "1")]})
    ok(run("--db", store_url, "import", b))
    clash = LegacyTable("A:log", ("f",), (("from b",),))  # unbound here: A is not in b
    rpd_file(b, ["B"], params={"B": [("k", "1")]}, extra=[clash])
    before = history_len(store_url)
    r = run("--db", store_url, "sync", b)
    assert r.exit_code == 1
    assert one_line_error(r).endswith(
        "table 'A:log' is kept in the store with a robot of that name"
    )
    assert history_len(store_url) == before
