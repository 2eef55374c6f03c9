"""'Did you mean' in the messages for names the store lacks (``rpdstore.suggest``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from helpers import ok, one_error, rpd_file
from typer.testing import CliRunner, Result

from rpdstore import suggest
from rpdstore.cli import app
from rpdstore.suggest import did_you_mean

RUNNER = CliRunner()
ROBOTS = ["SENA", "Sancho", "Picasso", "SimRobot"]


def run(*args: object) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args])


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("Sanch", "; did you mean 'Sancho'?"),
        ("sancho", "; did you mean 'Sancho'?"),  # case-insensitive, the candidate as spelled
        ("PICASO", "; did you mean 'Picasso'?"),
        ("Nobody", ""),  # nothing close enough
        ("", ""),
    ],
)
def test_did_you_mean(name: str, expected: str) -> None:
    assert did_you_mean(name, ROBOTS) == expected


def test_did_you_mean_takes_any_iterable_and_never_the_name_itself() -> None:
    assert did_you_mean("Sancho", iter(ROBOTS)) == ""
    assert did_you_mean("baud_rte", (k for k in ("baud_rate", "COM_port"))) == (
        "; did you mean 'baud_rate'?"
    )
    assert did_you_mean("x", []) == ""


@pytest.fixture
def db(store_url: str, tmp_path: Path) -> str:
    ok(run("--db", store_url, "import", rpd_file(tmp_path / "f.db", ROBOTS, selected="Picasso")))
    return store_url


@pytest.mark.parametrize(
    "args",
    [
        ("select", "sancho"),
        ("robot", "rename", "Sanch", "X"),
        ("robot", "copy", "sancho", "X"),
        ("robot", "remove", "Sanch"),
        ("param", "set", "k", "v", "-r", "Sanch"),
        ("export", "out.db", "-r", "Sanch"),
        ("export", "out.db", "-r", "Picasso", "--select", "picasso"),
    ],
)
def test_an_unknown_robot_suggests_the_closest(db: str, args: tuple[str, ...]) -> None:
    line = one_error(run("--db", db, *args))
    assert line.endswith("; did you mean 'Sancho'?") or line.endswith(
        "; did you mean 'Picasso'?"
    ), line
    assert "'Sancho'" in line or "'Picasso'" in line


def test_a_name_like_none_gets_no_suggestion(db: str) -> None:
    line = one_error(run("--db", db, "select", "Nobody"))
    assert "did you mean" not in line and "'SENA'" in line


def test_an_unknown_report_suggests_the_closest(db: str) -> None:
    line = one_error(run("--db", db, "report", "run", "fleet-sumary"))
    assert line.endswith("; did you mean 'fleet-summary'?"), line


def test_the_services_suggest_the_module_parameter_alias_and_key_meant(tmp_path: Path) -> None:
    from importlib.resources import files

    from rpdstore import NotFoundError, open_store

    with open_store(tmp_path / "s.sqlite") as store:
        store.import_file(Path(str(files("rpdstore.data").joinpath("sample.db"))))
        cases: list[tuple[Callable[[], object], str]] = [
            (lambda: store.get_param("shape2d"), "did you mean 'shape_2D'?"),
            (lambda: store.settings_for_module("HAD_SONARR", "1", "Sancho"), "'HAD_SONAR'?"),
            (lambda: store.alias_count("had_sonr", "Sancho"), "did you mean 'HAD_SONAR'?"),
            (lambda: store.setting("HAD_SONAR", "1", "COM_prt", robot="Sancho"), "'COM_port'?"),
            (lambda: store.get_param("robot_nam"), "did you mean 'robot_name'?"),
            (lambda: store.robot_name() and store.shape_2d("sancho"), "did you mean 'Sancho'?"),
        ]
        for call, hint in cases:
            with pytest.raises(NotFoundError) as e:
                call()
            assert str(e.value).endswith(hint), str(e.value)
        with pytest.raises(NotFoundError) as e:
            store.get_param("completely_else")
        assert "did you mean" not in str(e.value)


def test_a_fleet_of_thousands_is_searched_near_the_name_only() -> None:
    """difflib over every name of a 20,000-robot fleet took a second per unknown robot
    (and held the server's event loop for it); the neighbours in sorted order suffice,
    whether the typo is at the end or at the start of the name."""
    names = [f"robot-{i:05d}" for i in range(20_000)]
    assert did_you_mean("robt-12345", names) == "; did you mean 'robot-12345'?"
    assert did_you_mean("xrobot-00042", names) == "; did you mean 'robot-00042'?"
    assert did_you_mean("zzz", names) == ""
    assert len(suggest._nearby("robot-12345", names)) <= suggest.COMPARED
