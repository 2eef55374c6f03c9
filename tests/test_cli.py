"""The ``rpdstore`` command: every command, its options, ``--json`` shapes and exit codes.

Most runs go through Typer's ``CliRunner`` (in-process, stdout and stderr kept
apart); a few run the installed ``rpdstore`` (beside ``sys.executable``) for real, to prove the
exit codes are the process's and that no traceback reaches the user.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
import typer
import typer.main
from helpers import RPDSTORE, no_bug, ok, one_error, usage_error
from typer.testing import CliRunner, Result

from rpdstore.cli import app
from rpdstore.db import migrate
from rpdstore.db.engine import resolve_url
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.files import read_legacy
from rpdstore.importers.csimpledb.writer import write_xml

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"
VECTORS: list[dict[str, Any]] = json.loads((LEGACY / "MANIFEST.json").read_text("utf-8"))["vectors"]
REJECTED = [v for v in VECTORS if not v["loads"]]
HEAD = migrate.head_revision()
# Typer >= 0.26 vendors Click (typer._click; no click package here): its CliRunner
# always keeps stderr apart from stdout (result.stdout / result.stderr, no mix_stderr).
RUNNER = CliRunner()
#: conftest's ``new_store`` fixture: a fresh store location from a short name.
NewStore = Callable[[str], str]

PICASSO_SHAPE = "[ -0.30 -0.30 0.30 0.30; -0.20 0.20 0.20 -0.20 ]"
GPS = "// This is a configuration block for HAD_GPS\n[gps]\nCOM_port = COM1\nbaud_rate = 9600"
SONAR_1 = "// Rear sonar ring\n[sonar]\nCOM_port = COM6\nsensor_count = 8\nfirst_sensor = 8"


@pytest.fixture(autouse=True)
def _no_ambient_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # A store named by the developer's environment or cwd must not leak in.
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    monkeypatch.chdir(tmp_path)


def invoke(*args: str | Path, env: dict[str, str] | None = None) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args], env=env)


def rpd_file(path: Path, robots: list[str], selected: str | None = None) -> Path:
    tables = [LegacyTable("RPD_list", ("robot_name",), tuple((r,) for r in robots))]
    if selected is not None:
        tables.append(LegacyTable("selected_RPD", ("selected_robot",), ((selected,),)))
    for r in robots:
        tables.append(LegacyTable(f"{r}:global_params", ("param", "value"), (("wheels", "4"),)))
    path.write_bytes(write_xml(LegacyDocument.from_tables(tables)))
    return path


@pytest.fixture
def db(store_url: str) -> str:
    """A store with seed_example.db imported through the CLI, on each backend."""
    out = ok(invoke("--db", store_url, "import", SEED))
    assert out == f"{SEED}: imported xml: 4 robots, 9 tables, 0 warnings\n"
    return store_url


def stamped(path: str, revision: str) -> str:
    engine = sa.create_engine(resolve_url(path))
    try:
        with engine.begin() as conn:
            conn.execute(sa.text("UPDATE alembic_version SET version_num = :v"), {"v": revision})
    finally:
        engine.dispose()
    return path


# -- the services --------------------------------------------------------------------------


def test_services_as_text(db: str) -> None:
    listing = ok(invoke("--db", db, "robots"))
    for name in ("SENA", "Sancho", "Picasso", "SimRobot"):
        assert name in listing
    picasso_row = next(line for line in listing.splitlines() if "Picasso" in line)
    assert "*" in picasso_row
    assert ok(invoke("--db", db, "selected")) == "Picasso\n"
    assert ok(invoke("--db", db, "param", "shape_2D")) == PICASSO_SHAPE + "\n"
    assert ok(invoke("--db", db, "param", "max_linear_speed", "--robot", "Sancho")) == "0.60\n"
    assert ok(invoke("--db", db, "param", "SHAPE_2d", "-r", "Picasso")) == PICASSO_SHAPE + "\n"
    assert ok(invoke("--db", db, "param", "robot_name")) == "Picasso\n"
    assert ok(invoke("--db", db, "param", "HAD_SONAR:num_alias", "-r", "Sancho")) == "3\n"
    assert ok(invoke("--db", db, "settings", "HAD_GPS")) == GPS + "\n"
    assert (
        ok(invoke("--db", db, "settings", "HAD_SONAR", "1", "--robot", "Sancho")) == SONAR_1 + "\n"
    )
    assert ok(invoke("--db", db, "aliases", "HAD_SONAR", "-r", "Sancho")) == "3\n"
    shape = ok(invoke("--db", db, "shape"))
    assert "Picasso" in shape and "-0.3" in shape and "0.2" in shape
    assert ok(invoke("--db", db, "select", "Sancho")).startswith("selected Sancho (changeset ")
    assert ok(invoke("--db", db, "selected")) == "Sancho\n"
    assert ok(invoke("--db", db, "settings", "HAD_SONAR", "1")) == SONAR_1 + "\n"


def test_json_shapes(db: str) -> None:
    def js(*args: str) -> Any:
        return json.loads(ok(invoke("--db", db, *args, "--json")))

    assert js("robots") == ["SENA", "Sancho", "Picasso", "SimRobot"]
    assert js("selected") == {"robot": "Picasso"}
    assert js("param", "shape_2D") == {
        "robot": "Picasso",
        "name": "shape_2D",
        "value": PICASSO_SHAPE,
    }
    assert js("param", "HAD_SONAR:num_alias", "-r", "Sancho") == {
        "robot": "Sancho",
        "name": "HAD_SONAR:num_alias",
        "value": "3",
    }
    assert js("settings", "HAD_GPS") == {
        "robot": "Picasso",
        "module": "HAD_GPS",
        "alias": "0",
        "config": GPS,
    }
    assert js("settings", "HAD_SONAR", "1", "--robot", "Sancho") == {
        "robot": "Sancho",
        "module": "HAD_SONAR",
        "alias": "1",
        "config": SONAR_1,
    }
    assert js("settings", "HAD_SONAR", " ", "-r", "Sancho")["alias"] == "0"
    assert js("aliases", "HAD_SONAR", "-r", "Sancho") == {
        "robot": "Sancho",
        "module": "HAD_SONAR",
        "num_alias": 3,
        "aliases": ["0", "1", "2"],
    }
    assert js("shape") == {
        "robot": "Picasso",
        "x": [-0.3, -0.3, 0.3, 0.3],
        "y": [-0.2, 0.2, 0.2, -0.2],
    }
    assert js("shape", "-r", "Sancho") == {
        "robot": "Sancho",
        "x": [-0.25, -0.25, 0.25, 0.25],
        "y": [-0.25, 0.25, 0.25, -0.25],
    }


def test_user_errors_are_one_line_exit_1(db: str, tmp_path: Path) -> None:
    copy = tmp_path / "seed_copy.db"
    shutil.copy(SEED, copy)
    cases: list[tuple[list[str], list[str]]] = [
        (["param", "wheel_radius"], ["'wheel_radius'", "'Picasso'", "shape_2D"]),
        (["param", "shape_2D", "-r", "Nobody"], ["'Nobody'", "'SENA'"]),
        (["settings", "HAD_CAMERA"], ["'HAD_CAMERA'", "HAD_GPS"]),
        (["settings", "HAD_SONAR", "9", "-r", "Sancho"], ["'9'", "0, 1, 2"]),
        (["aliases", "HAD_CAMERA"], ["'HAD_CAMERA'"]),
        (["shape", "-r", "SENA"], ["'SENA'", "'shape_2D'"]),
        (["select", "Nobody"], ["'Nobody'", "'Picasso'"]),
        (["export", str(tmp_path / "x.db"), "-r", "Sancho"], ["'Picasso'", "--select"]),
        (["export", str(tmp_path / "no" / "x.db")], ["does not exist"]),
        (["import", str(tmp_path / "missing.db")], ["missing.db", "no such file"]),
        # The same robots from another file: a conflict naming both files.
        (["import", str(copy)], ["'SENA'", "seed_copy.db", "seed_example.db", "--on-conflict"]),
    ]
    for args, needles in cases:
        line = one_error(invoke("--db", db, *args))
        for needle in needles:
            assert needle in line, (args, line)
    assert not (tmp_path / "x.db").exists()
    assert ok(invoke("--db", db, "selected")) == "Picasso\n"


def test_no_selection_is_a_user_error(tmp_path: Path, store_url: str) -> None:
    db = store_url
    ok(invoke("--db", db, "import", rpd_file(tmp_path / "ab.db", ["A", "B"])))
    line = one_error(invoke("--db", db, "selected"))
    assert "no robot is selected" in line and "'A'" in line
    one_error(invoke("--db", db, "param", "wheels", "--json"))
    assert ok(invoke("--db", db, "param", "wheels", "-r", "B")) == "4\n"
    listing = ok(invoke("--db", db, "robots"))  # a listing needs no selection
    assert "A" in listing and "*" not in listing


def test_usage_errors_exit_2(db: str) -> None:
    for args in (
        ["bogus"],
        ["param"],  # missing argument
        ["robots", "--bogus"],
        ["--wait", "soon", "robots"],
        ["db", "bogus"],
        ["legacy", "dump"],
    ):
        result = invoke("--db", db, *args)
        no_bug(result)
        assert result.exit_code == 2, (args, result.stderr)
        assert result.stderr.strip()


def _placeholders(command: Any) -> list[str]:
    """A value for each required argument of ``command``, so only the option is wrong."""
    return [
        "1" if p.type.name == "integer" else "x"
        for p in command.params
        if p.param_type_name == "argument" and p.required
    ]


def test_every_choice_option_refuses_a_bad_value_as_a_usage_error(tmp_path: Path) -> None:
    root = typer.main.get_command(app)
    found = set()
    for path, is_group in _commands(root):
        if is_group:
            continue
        command: Any = root
        for name in path:
            command = command.commands[name]
        for p in command.params:
            choices = getattr(p.type, "choices", None)
            if p.param_type_name != "option" or not choices:
                continue
            found.add((" ".join(path), p.opts[0]))
            args = [*path, *_placeholders(command), p.opts[0], "bogus"]
            text = usage_error(invoke("--db", tmp_path / "none.sqlite", *args))
            assert f"Invalid value for '{p.opts[0]}'" in text, (args, text)
            assert "'bogus' is not one of " + ", ".join(map(repr, choices)) in text, text
            assert "|".join(choices) in " ".join(ok(invoke(*path, "--help")).split())
    assert found == {
        ("import", "--on-conflict"),
        ("export", "--format"),
        ("sync", "--prefer"),
        ("sync", "--on-conflict"),
    }
    assert list(tmp_path.iterdir()) == []  # refused before any store was opened


def test_the_cli_choices_are_the_librarys() -> None:
    from typing import get_args

    from rpdstore import pipeline, plot, sync
    from rpdstore.cli import _options

    assert get_args(_options.OnConflictChoice) == pipeline.ON_CONFLICT
    assert get_args(_options.FormatChoice) == get_args(pipeline.Format)
    assert get_args(_options.PreferChoice) == get_args(sync.Side)
    for suffix in _options.PICTURE_SUFFIXES:
        plot._format(Path("picture" + suffix.upper()))  # what plot draws, in any case


def test_a_picture_of_another_suffix_is_a_usage_error(db: str, tmp_path: Path) -> None:
    cases: list[list[str | Path]] = [
        ["plot", "Picasso", "-o", tmp_path / "p.gif"],
        ["report", "run", "no-such-report", "--chart", tmp_path / "p.jpg"],
        ["report", "run", "fleet-summary", "--chart", tmp_path / "p"],
    ]
    for args in cases:
        text = usage_error(invoke("--db", db, *args))
        assert ".png or .svg" in text and str(args[-1]) in text, text
    assert list(tmp_path.glob("p*")) == []


# -- where the store is ------------------------------------------------------------------


def test_db_option_env_and_default(tmp_path: Path, backend: str, new_store: NewStore) -> None:
    by_option, by_env = new_store("a"), new_store("b")
    ok(invoke("--db", by_option, "import", rpd_file(tmp_path / "a.db", ["A"], "A")))
    ok(invoke("import", rpd_file(tmp_path / "b.db", ["B"], "B"), env={"RPDSTORE_DB": str(by_env)}))
    ok(invoke("import", rpd_file(tmp_path / "c.db", ["C"], "C")))  # cwd is tmp_path
    default = tmp_path / "rpdstore.sqlite"  # the default store is always SQLite
    if backend == "sqlite":
        assert Path(by_option).is_file() and Path(by_env).is_file()
    assert default.is_file()
    assert ok(invoke("--db", by_option, "selected")) == "A\n"
    assert ok(invoke("selected", env={"RPDSTORE_DB": str(by_env)})) == "B\n"
    assert ok(invoke("selected")) == "C\n"
    # --db wins over the environment.
    assert ok(invoke("--db", by_option, "selected", env={"RPDSTORE_DB": str(by_env)})) == "A\n"


def test_db_option_after_the_command_wins(tmp_path: Path, new_store: NewStore) -> None:
    a, b = new_store("a"), new_store("b")
    ok(invoke("--db", a, "import", rpd_file(tmp_path / "a.db", ["A"], "A")))
    ok(invoke("import", rpd_file(tmp_path / "b.db", ["B"], "B"), "--db", b))  # also for writes
    assert ok(invoke("selected", "--db", b)) == "B\n"
    assert ok(invoke("--db", a, "selected")) == "A\n"
    assert ok(invoke("--db", a, "selected", "--db", b)) == "B\n"
    assert ok(invoke("selected", "--db", b, env={"RPDSTORE_DB": str(a)})) == "B\n"
    assert ok(invoke("--db", b, "selected", env={"RPDSTORE_DB": str(a)})) == "B\n"
    # In groups, and in a group's default command (param NAME is param get NAME).
    assert ok(invoke("--db", a, "param", "wheels", "-r", "B", "--db", b)) == "4\n"
    assert ok(invoke("--db", a, "param", "get", "wheels", "--db", b, "-r", "B")) == "4\n"
    ok(invoke("--db", a, "param", "set", "wheels", "6", "-r", "B", "--db", b))
    assert ok(invoke("--db", b, "param", "wheels", "-r", "B")) == "6\n"
    assert "at head" in ok(invoke("db", "check", "--db", b))


def test_every_command_that_opens_a_store_takes_db_after_it() -> None:
    root = typer.main.get_command(app)
    # db copy names both of its stores; legacy and report list open none.
    no_store = {"db copy", "legacy dump", "legacy sample", "report list"}
    for path, is_group in _commands(root):
        name = " ".join(path)
        if is_group or name in no_store:
            continue
        command: Any = root
        for part in path:
            command = command.commands[part]
        assert any("--db" in p.opts for p in command.params), name
        assert "--db" in ok(invoke(*path, "--help")), name


def test_reading_a_missing_store_creates_nothing(tmp_path: Path) -> None:
    # SQLite only: a SQLite store is a file, which a read must not create.  A
    # PostgreSQL store is a database (or schema) that is always "there".
    missing = tmp_path / "missing.sqlite"
    for args in (["robots"], ["selected"], ["param", "x"], ["db", "current"], ["db", "check"]):
        line = one_error(invoke("--db", missing, *args))
        assert str(missing) in line
    assert list(tmp_path.iterdir()) == []
    one_error(invoke("robots"))  # the default store is missing too
    assert list(tmp_path.iterdir()) == []


# -- db upgrade | current | check ---------------------------------------------------------


def test_db_commands_on_a_fresh_store(tmp_path: Path, store_url: str) -> None:
    db = store_url
    assert ok(invoke("--db", db, "db", "upgrade")) == f"{db}: upgraded from empty to {HEAD}\n"
    assert ok(invoke("--db", db, "db", "upgrade")) == f"{db}: already at {HEAD} (head)\n"
    assert ok(invoke("--db", db, "db", "current")) == f"{db}: {HEAD} (head)\n"
    assert ok(invoke("--db", db, "db", "check")) == f"{db}: at head ({HEAD})\n"
    assert json.loads(ok(invoke("--db", db, "robots", "--json"))) == []
    line = one_error(invoke("--db", tmp_path / "no" / "s.sqlite", "db", "upgrade"))
    assert "does not exist" in line


def test_db_commands_on_a_store_behind_head(db: str) -> None:
    stamped(db, "0000")
    assert ok(invoke("--db", db, "db", "current")) == (
        f"{db}: 0000 (not a revision this rpdstore knows, head is {HEAD}: a newer rpdstore's?)\n"
    )
    line = one_error(invoke("--db", db, "db", "check"), code=3)
    assert "0000" in line and HEAD in line and "run 'rpdstore db upgrade'" in line
    for args in (["robots"], ["import", str(LEGACY / "quirks" / "no_bom.db")], ["select", "SENA"]):
        assert "run 'rpdstore db upgrade'" in one_error(invoke("--db", db, *args))


def test_db_upgrade_brings_an_empty_revision_store_to_head(tmp_path: Path, store_url: str) -> None:
    db = store_url
    ok(invoke("--db", db, "db", "upgrade"))
    engine = migrate.open_engine(db)
    try:
        migrate.downgrade(engine, "base")  # a store no migration has run on yet
    finally:
        engine.dispose()
    assert ok(invoke("--db", db, "db", "current")) == (
        f"{db}: empty (behind head {HEAD}: run 'rpdstore db upgrade')\n"
    )
    line = one_error(invoke("--db", db, "db", "check"), code=3)
    assert "no revision" in line and "run 'rpdstore db upgrade'" in line
    assert ok(invoke("--db", db, "db", "upgrade")) == f"{db}: upgraded from empty to {HEAD}\n"
    ok(invoke("--db", db, "db", "check"))
    ok(invoke("--db", db, "import", SEED))
    assert ok(invoke("--db", db, "selected")) == "Picasso\n"


def test_db_upgrade_of_an_unknown_revision_is_one_line_error(db: str) -> None:
    # A store stamped with a revision this code does not have (made by hand here;
    # in the field: a store written by a newer rpdstore) cannot be upgraded; the
    # user must get one line saying so, not Alembic's traceback.
    stamped(db, "0000")
    line = one_error(invoke("--db", db, "db", "upgrade"))
    assert "0000" in line
    assert ok(invoke("--db", db, "db", "current")) == (
        f"{db}: 0000 (not a revision this rpdstore knows, head is {HEAD}: a newer rpdstore's?)\n"
    )


# -- import and export --------------------------------------------------------------------


def test_import_several_files_one_failing(tmp_path: Path, store_url: str) -> None:
    db = store_url
    bad = LEGACY / "quirks" / "raw_ampersand.db"
    a = rpd_file(tmp_path / "a.db", ["A"], "A")
    b = rpd_file(tmp_path / "b.db", ["B"])
    result = invoke("--db", db, "import", a, bad, b)
    line = one_error(result)
    assert str(bad) in line and "Unknown character entity" in line
    lines = result.stdout.splitlines()
    assert lines[:2] == [
        f"{a}: imported xml: 1 robot, 3 tables, 0 warnings",
        f"{b}: imported xml: 1 robot, 2 tables, 0 warnings",
    ]
    # Then the summary table: files, robots and tables per outcome.
    rows = {cells[0]: cells[1:] for cells in (_cells(line) for line in lines[2:]) if cells}
    assert rows["imported"] == ["2", "2", "5"]
    assert rows["failed"] == ["1", "0", "0"]
    assert rows["unchanged"] == ["0", "0", "0"] and rows["skipped"] == ["0", "0", "0"]
    assert json.loads(ok(invoke("--db", db, "robots", "--json"))) == ["A", "B"]


def _cells(line: str) -> list[str]:
    """The cells of one row of a rich table ('│ a │ b │' -> ['a', 'b'])."""
    return [c.strip() for c in line.strip().strip("│┃").split("│") if "━" not in c and "─" not in c]


def test_import_replace(db: str, tmp_path: Path) -> None:
    new = rpd_file(tmp_path / "picasso.db", ["Picasso"])
    line = one_error(invoke("--db", db, "import", new))
    assert "'Picasso'" in line and "--on-conflict replace" in line
    out = ok(invoke("--db", db, "import", "--replace", new))
    assert out == f"{new}: imported xml: 1 robot (1 replaced), 2 tables, 0 warnings\n"
    assert ok(invoke("--db", db, "param", "wheels")) == "4\n"
    assert ok(invoke("--db", db, "selected")) == "Picasso\n"
    assert json.loads(ok(invoke("--db", db, "robots", "--json"))) == [
        "SENA",
        "Sancho",
        "Picasso",
        "SimRobot",
    ]
    one_error(invoke("--db", db, "settings", "HAD_GPS"))  # replaced whole


def test_import_reports_warnings_on_stderr(tmp_path: Path, store_url: str) -> None:
    db = store_url
    result = invoke("--db", db, "import", LEGACY / "extra_tables.db")
    ok(result)
    assert "kept verbatim" in result.stdout
    warnings = result.stderr.splitlines()
    assert warnings and all(w.startswith("warning: ") for w in warnings)


def test_export_formats_robots_and_select(db: str, tmp_path: Path) -> None:
    for name, fmt in (("out.db", "xml"), ("out.bin", "binary"), ("out.bin.gz", "gzip")):
        out = tmp_path / name
        assert ok(invoke("--db", db, "export", out)) == f"{out}: wrote {fmt}\n"
        assert read_legacy(out).format == fmt
        assert read_legacy(out).document == read_legacy(SEED).document
    forced = tmp_path / "forced.db"
    assert ok(invoke("--db", db, "export", forced, "-f", "binary")) == f"{forced}: wrote binary\n"
    assert read_legacy(forced).format == "binary"
    assert (tmp_path / "out.bin.gz").read_bytes() == (LEGACY / "seed_example.bin.gz").read_bytes()

    part = tmp_path / "part.db"
    ok(invoke("--db", db, "export", part, "-r", "Sancho", "--robot", "SENA", "--select", "Sancho"))
    doc = json.loads(read_legacy(part).document.to_json())
    assert doc["RPD_list"]["records"] == [["SENA"], ["Sancho"]]  # the store's order
    assert doc["selected_RPD"]["records"] == [["Sancho"]]
    assert not any(name.startswith(("Picasso", "SimRobot")) for name in doc)


# -- legacy dump | sample -------------------------------------------------------------------


@pytest.mark.parametrize("v", REJECTED, ids=[v["file"] for v in REJECTED])
def test_legacy_dump_of_an_error_vector(v: dict[str, Any]) -> None:
    path = LEGACY / v["file"]
    line = one_error(invoke("legacy", "dump", path))
    assert str(path) in line
    assert invoke("legacy", "dump", path).stdout == ""


def test_legacy_dump_of_a_missing_file_or_a_folder(tmp_path: Path) -> None:
    assert "no such file" in one_error(invoke("legacy", "dump", tmp_path / "nope.db"))
    assert "is a directory" in one_error(invoke("legacy", "dump", tmp_path))


def test_legacy_dump_and_sample(tmp_path: Path, store_url: str) -> None:
    assert ok(invoke("legacy", "dump", SEED)) == (LEGACY / "seed_example.json").read_text("utf-8")
    sample = Path(ok(invoke("legacy", "sample")).strip())
    assert sample.is_file()
    ok(invoke("--db", store_url, "import", sample))
    assert ok(invoke("--db", store_url, "selected")) == "Picasso\n"
    assert len(json.loads(ok(invoke("--db", store_url, "robots", "--json")))) == 4


# -- help ------------------------------------------------------------------------------------


def _commands(group: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], bool]]:
    """Every registered command as (argv path, is a group), sub-apps included."""
    for name, cmd in group.commands.items():
        sub = (*path, name)
        is_group = hasattr(cmd, "commands")
        yield sub, is_group
        if is_group:
            yield from _commands(cmd, sub)


def test_every_command_has_help_with_an_example() -> None:
    root = typer.main.get_command(app)
    found = list(_commands(root))
    names = {" ".join(p) for p, _ in found}
    assert names == {
        "import", "export", "diff", "robots", "selected", "select", "aliases", "shape",
        "history", "show", "revert", "sync", "devices", "pose",
        "report", "report list", "report run", "sql", "plot", "serve",
        "robot", "robot add", "robot remove", "robot rename", "robot copy",
        "param", "param get", "param set", "param unset",
        "settings", "settings show", "settings set", "settings remove", "settings set-key",
        "settings get",
        "db", "db upgrade", "db current", "db check", "db copy", "legacy", "legacy dump",
        "legacy sample",
        "robot profiles", "explain", "export-ros", "import-urdf",
        "profile", "profile create", "profile remove", "profile list", "profile show",
        "profile extract", "profile param", "profile param set", "profile param unset",
        "profile settings", "profile settings set", "profile settings remove",
        "profile settings set-key", "profile settings unset-key",
    }  # fmt: skip
    assert "Usage" in ok(invoke("--help"))
    for path, is_group in found:
        out = ok(invoke(*path, "--help"))
        assert "Usage" in out, path
        if is_group:
            group = root
            for part in path:  # groups nest: "profile settings"
                group = group.commands[part]  # type: ignore[attr-defined]
            for sub in group.commands:  # type: ignore[attr-defined]
                assert sub in out, (path, sub)
        else:
            assert "Example:" in out, path


def test_version() -> None:
    from importlib.metadata import version

    assert ok(invoke("--version")) == f"rpdstore {version('rpdstore')}\n"
    assert ok(invoke("--version", "robots")) == f"rpdstore {version('rpdstore')}\n"  # eager
    assert "--version" in ok(invoke("--help"))


_BOX = {ord(c): " " for c in "│╭╮╰╯─"}


def test_help_shows_every_bracket_its_text_has() -> None:
    # Rich reads "[word ...]" in help as markup and drops it: the global --db's
    # default went missing so.  Defaults are said with show_default instead.
    out = " ".join(ok(invoke("--help")).translate(_BOX).split())
    # Click's plain help joins them: "[env var: RPDSTORE_DB; default: (./rpdstore.sqlite)]".
    assert "default: (./rpdstore.sqlite)]" in out and "[env var: RPDSTORE_DB" in out
    root = typer.main.get_command(app)
    checked = 0
    for path, _is_group in [((), True), *_commands(root)]:
        command: Any = root
        for part in path:
            command = command.commands[part]
        texts = [command.help or ""] + [getattr(p, "help", None) or "" for p in command.params]
        shown = " ".join(ok(invoke(*path, "--help")).translate(_BOX).split())
        for text in texts:
            for bracket in re.findall(r"\[[^\]]*\]", text):
                assert " ".join(bracket.split()) in shown, (path, bracket)
                checked += 1
    assert checked > 0  # e.g. settings MODULE [ALIAS]
    shown = " ".join(ok(invoke("robot", "add", "--help")).translate(_BOX).split())
    assert "[default: (OS user)]" in shown


# -- the real executable ---------------------------------------------------------------------


def run(
    *args: str | Path, cwd: Path, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    base = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
    return subprocess.run(
        [str(RPDSTORE), *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=base | (env or {}),
        timeout=60,
        check=False,
    )


def test_real_process_exit_codes(tmp_path: Path, store_url: str) -> None:
    db = store_url
    done = run("import", SEED, cwd=tmp_path, env={"RPDSTORE_DB": db})
    assert done.returncode == 0 and done.stderr == ""
    assert "imported xml: 4 robots" in done.stdout

    done = run("--db", db, "robots", "--json", cwd=tmp_path)
    assert done.returncode == 0
    assert json.loads(done.stdout) == ["SENA", "Sancho", "Picasso", "SimRobot"]

    for args, code in (
        (("--db", db, "param", "wheel_radius"), 1),
        (("--db", db, "settings", "HAD_GPS", "-r", "Nobody"), 1),
        (("legacy", "dump", LEGACY / "quirks" / "binary_truncated.bin"), 1),
        (("robots",), 1),  # no ./rpdstore.sqlite in tmp_path
    ):
        done = run(*args, cwd=tmp_path)
        assert done.returncode == code, (args, done.stderr)
        assert "Traceback" not in done.stderr
        lines = done.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, lines)
    assert not (tmp_path / "rpdstore.sqlite").exists()

    done = run("--db", db, "bogus", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr

    stamped(db, "0000")
    done = run("--db", db, "db", "check", cwd=tmp_path)
    assert done.returncode == 3 and "Traceback" not in done.stderr
    assert done.stderr.startswith("error: ") and "run 'rpdstore db upgrade'" in done.stderr
