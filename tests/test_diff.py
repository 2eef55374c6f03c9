"""`rpdstore diff` and `import --dry-run`: what differs, robot by robot."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

import rpdstore
from rpdstore.cli import app
from rpdstore.diff import diff_fleets
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, OpaqueTable, Robot

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"
EXTRA = LEGACY / "extra_tables.db"


def run(*args: object) -> Result:
    return CliRunner().invoke(app, [str(a) for a in args])


def edited(tmp_path: Path, name: str, *pairs: tuple[str, str]) -> Path:
    """seed_example.db with text replacements (each must occur)."""
    text = SEED.read_text(encoding="utf-8-sig")
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / name
    path.write_text("\ufeff" + text, encoding="utf-8")
    return path


@pytest.fixture
def db(store_url: str) -> str:
    """A store (on each backend) with seed_example.db imported."""
    assert run("--db", store_url, "import", SEED).exit_code == 0
    return store_url


def test_equal_sides_exit_0(db: str) -> None:
    for a, b in (("store", SEED), (SEED, "store"), ("store", "store"), ("store:Sancho", SEED)):
        r = run("--db", db, "diff", a, b)
        assert r.exit_code == 0, r.output
        assert "hold the same robots and tables" in r.stdout
    j = run("--db", db, "diff", "store", SEED, "--json")
    assert json.loads(j.stdout)["equal"] is True


def test_changes_are_listed_per_robot(db: str, tmp_path: Path) -> None:
    b = edited(
        tmp_path,
        "b.db",
        ("baud_rate = 9600", "baud_rate = 19200"),
        ("Pioneer 3-DX based service robot", "Pioneer 3-AT based service robot"),
    )
    r = run("--db", db, "diff", "store", b)
    assert r.exit_code == 3
    out = r.stdout
    assert "~ robot 'Picasso' changed" in out
    assert "~ param robot_description: 'Pioneer 3-DX based service robot' -> " in out
    assert "-baud_rate = 9600" in out and "+baud_rate = 19200" in out
    assert "Sancho" not in out  # unchanged robots are not listed
    data = json.loads(run("--db", db, "diff", "store", b, "--json").stdout)
    assert data["equal"] is False and data["selected"] is None
    (picasso,) = data["robots"]
    assert picasso["robot"] == "Picasso" and picasso["kind"] == "changed"
    items = {c["item"]: c for c in picasso["changes"]}
    assert items["settings HAD_GPS:0"]["kind"] == "changed"
    assert "+baud_rate = 19200" in items["settings HAD_GPS:0"]["diff"]
    assert items["param robot_description"]["after"] == "Pioneer 3-AT based service robot"


def test_added_removed_robots_tables_and_selection(store_url: str) -> None:
    with rpdstore.open_store(store_url) as store:
        store.import_file(EXTRA)
        d = store.diff(str(SEED), "store")
        in_store = set(store.robots())
    kinds = {r.robot: r.kind for r in d.robots}
    # Robots of the seed file that the store (extra_tables.db) lacks are removed from a to b.
    for name in ("SENA", "Sancho", "Picasso", "SimRobot"):
        if name not in in_store:
            assert kinds[name] == "removed"
    assert kinds["SENA"] == "removed"
    tables = {c.item: c.kind for c in d.tables}
    assert tables["table calibration_offsets"] == "added"
    assert not d.equal


def test_model_level_diff() -> None:
    a = Fleet(
        (
            Robot(
                "R",
                (GlobalParam("k", "1"), GlobalParam("d", "x")),
                (ModuleSettings("M", "0", "a"),),
            ),
        ),
        "R",
        (OpaqueTable("log", ("m",), (("1",),)),),
    )
    b = Fleet(
        (
            Robot(
                "R",
                (GlobalParam("k", "2"), GlobalParam("n", "y"), GlobalParam("n", "z")),
                (ModuleSettings("M", "1", "b"),),
            ),
            Robot("S"),
        ),
        "S",
        (OpaqueTable("log", ("m",), (("2",),)), OpaqueTable("R:x", ("v",), (), robot="R")),
    )
    d = diff_fleets(a, b)
    (r, s) = d.robots
    assert (r.robot, r.kind, s.robot, s.kind) == ("R", "changed", "S", "added")
    got = {c.item: (c.kind, c.before, c.after) for c in r.changes}
    assert got == {
        "param d": ("removed", "x", None),
        "param k": ("changed", "1", "2"),
        "param n": ("added", None, ["y", "z"]),  # a repeated name keeps every value
        "settings M:0": ("removed", "a", None),
        "settings M:1": ("added", None, "b"),
        "table R:x": ("added", None, {"fields": ["v"], "records": []}),
    }
    assert [(c.item, c.kind) for c in d.tables] == [("table log", "changed")]
    assert d.selected == ("R", "S")
    assert diff_fleets(a, a).equal


def test_bad_sides_are_one_line_errors(db: str, tmp_path: Path) -> None:
    for side, needle in (
        ("@12", "changesets"),
        (str(tmp_path / "missing.db"), "no such file"),
        (str(tmp_path), "directory"),
        ("store:Nobody", "'Nobody'"),
        (str(LEGACY / "quirks" / "raw_ampersand.db"), "Unknown character entity"),
    ):
        r = run("--db", db, "diff", "store", side)
        assert r.exit_code == 1, (side, r.output)
        assert r.stderr.count("\n") == 1 and needle in r.stderr, (side, r.stderr)


def test_import_dry_run_prints_the_diff_and_writes_nothing(db: str, tmp_path: Path) -> None:
    b = edited(tmp_path, "b.db", ("baud_rate = 9600", "baud_rate = 4800"))
    before = run("--db", db, "export", tmp_path / "before.db")
    assert before.exit_code == 0
    # Under the default policy the dry run fails exactly as the import would.
    conflict = run("--db", db, "import", "--dry-run", b)
    assert conflict.exit_code == 1 and "--on-conflict" in conflict.stderr
    r = run("--db", db, "import", "--dry-run", "--on-conflict", "replace", b)
    assert r.exit_code == 3 and "+baud_rate = 4800" in r.stdout
    skipped = run("--db", db, "import", "--dry-run", "--on-conflict", "skip", b)
    assert skipped.exit_code == 0  # the store keeps all of its robots: nothing changes
    assert run("--db", db, "import", "--dry-run", "--replace", SEED).exit_code == 0
    assert run("--db", db, "export", tmp_path / "after.db").exit_code == 0
    assert (tmp_path / "before.db").read_bytes() == (tmp_path / "after.db").read_bytes()
    assert run("--db", db, "settings", "HAD_GPS").stdout.endswith("baud_rate = 9600\n")


def test_dry_run_on_a_missing_store_shows_everything_new(tmp_path: Path) -> None:
    # SQLite only: a store that does not exist is a file that must not appear.
    db = tmp_path / "new.sqlite"
    r = run("--db", db, "import", "--dry-run", SEED)
    assert r.exit_code == 3
    assert "+ robot 'Picasso' added" in r.stdout and "+ settings HAD_GPS:0" in r.stdout
    assert not db.exists()


def test_dry_run_of_an_empty_folder_is_an_error(db: str, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no files to import" in run("--db", db, "import", "--dry-run", empty).stderr
    assert run("--db", db, "import", "--dry-run", empty).exit_code == 1
    bad = run("--db", db, "import", "--dry-run", LEGACY / "quirks" / "raw_ampersand.db")
    assert bad.exit_code == 1 and bad.stderr.count("\n") == 1
