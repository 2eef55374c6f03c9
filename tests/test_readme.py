"""Every command the README shows is run here, and shown output must match."""

from __future__ import annotations

import os
import re
import shlex
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rpdstore.cli import app
from rpdstore.data import devices_sample_path

README = Path(__file__).parent.parent / "README.md"
SAMPLE = Path(__file__).parent / "fixtures" / "legacy" / "seed_example.db"
#: The store the README's session names.
STORE = "fleet.sqlite"


def _session(index: int = 0) -> list[tuple[str, list[str]]]:
    """(command, expected output lines) from the README's ``index``-th ```console block."""
    blocks = re.findall(r"```console\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) > index, "README has that console session"
    steps: list[tuple[str, list[str]]] = []
    for line in blocks[index].splitlines():
        if line.startswith("$ "):
            steps.append((line[2:].split("  #")[0].strip(), []))
        elif steps:
            steps[-1][1].append(line)
    return steps


def test_readme_first_lines_are_the_two_commands() -> None:
    blocks = re.findall(r"```sh\n(.*?)\n```", README.read_text(), re.S)
    assert "pip install ." in blocks[0] and "rpdstore legacy sample" in blocks[0]
    assert "pip install -e '.[test]'" in blocks[1] and blocks[1].endswith("pytest")
    ci = (Path(__file__).parent.parent / ".ci" / "run").read_text()
    assert blocks[1] in ci, ".ci/run runs the README's test command"


def _run_session(
    steps: list[tuple[str, list[str]]], monkeypatch: pytest.MonkeyPatch, store_url: str
) -> None:
    runner = CliRunner()
    for command, expected in steps:
        if command.startswith("export "):
            name, value = command.removeprefix("export ").split("#")[0].strip().split("=", 1)
            monkeypatch.setenv(name, store_url if value == STORE else value)
            continue
        argv = [store_url if a == STORE else a for a in shlex.split(command.split("  #")[0])]
        assert argv[0] == "rpdstore"
        result = runner.invoke(app, argv[1:], env=dict(os.environ))
        assert result.exit_code == 0, (command, result.output)
        if expected:
            assert result.stdout.splitlines() == expected, command


def test_readme_history_session(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, store_url: str
) -> None:
    """The history, editing and sync session, as shown, on each backend."""
    shutil.copy(SAMPLE, tmp_path / "roboticPlatformDescriptors.db")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    steps = _session(1)
    assert any(c.startswith("rpdstore revert") for c, _ in steps)
    assert any(c.startswith("rpdstore sync") for c, _ in steps)
    _run_session(steps, monkeypatch, store_url)
    assert (tmp_path / "deploy" / "Picasso-2.db").is_file()


def test_readme_inventory_session(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, store_url: str
) -> None:
    """The device inventory and reports session, as shown, on each backend."""
    shutil.copy(devices_sample_path(), tmp_path / "devices.db")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    steps = _session(2)
    assert any(c.startswith("rpdstore report run drift") for c, _ in steps)
    _run_session(steps, monkeypatch, store_url)
    for picture in ("inventory.png", "guide.svg"):
        assert (tmp_path / picture).stat().st_size > 1000, picture


def test_readme_session(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, store_url: str) -> None:
    """The session as shown, its store ``fleet.sqlite`` replaced by each backend's store."""
    shutil.copy(SAMPLE, tmp_path / "roboticPlatformDescriptors.db")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    steps = _session()
    assert len(steps) >= 10
    assert any(STORE in command for command, _ in steps)
    _run_session(steps, monkeypatch, store_url)
    assert (tmp_path / "Sancho.db").is_file()
    assert (tmp_path / "fleet.bin").is_file()


#: The PostgreSQL store the README's PostgreSQL section names.
PG_STORE = "postgresql+psycopg://rpd@dbhost/fleet"


def test_readme_postgresql_section(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, store_url: str
) -> None:
    """The PostgreSQL section's session, its PostgreSQL URL replaced by each backend's store."""
    shutil.copy(SAMPLE, tmp_path / "roboticPlatformDescriptors.db")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    runner = CliRunner()
    steps = _session(3)
    assert any("db copy" in command and PG_STORE in command for command, _ in steps)
    for command, expected in steps:
        if command.startswith("export "):
            name, value = command.removeprefix("export ").split("#")[0].strip().split("=", 1)
            monkeypatch.setenv(name, store_url if value == PG_STORE else value)
            continue
        argv = [store_url if a == PG_STORE else a for a in shlex.split(command.split("  #")[0])]
        assert argv[0] == "rpdstore"
        result = runner.invoke(app, argv[1:], env=dict(os.environ))
        assert result.exit_code == 0, (command, result.output)
        if expected:
            assert result.stdout.splitlines() == expected, command


def test_readme_main_command_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The first line's rpdstore part (the install is CI's job).

    SQLite only: the first line shows the embedded default, a file ``demo.sqlite``.
    """
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    paths = []
    for flags in ([], ["--devices"]):
        sample = runner.invoke(app, ["legacy", "sample", *flags])
        assert sample.exit_code == 0
        paths.append(sample.stdout.strip())
        assert Path(paths[-1]).is_file()
    for argv in (
        ["--db", "demo.sqlite", "import", *paths],
        ["--db", "demo.sqlite", "report", "run", "device-inventory"],
    ):
        result = runner.invoke(app, argv)
        assert result.exit_code == 0, (argv, result.output)
    for robot in ("Picasso", "Sancho", "Guide", "Porter"):
        assert robot in result.stdout
