"""The project runs on any machine: no path of one machine in code, tests, benchmarks or CI.

A test that ran the ``rpdstore`` of one machine's virtual environment passed on
the machine that had that folder and failed on every fresh clone.  Programs are found beside
``sys.executable`` and files relative to the repository; this test fails on any
absolute path into a home folder, a virtual environment, an interpreter's
installation or another machine-specific place.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: What is checked: everything that runs (docs and the README may show example
#: output such as "write token in" a home folder).
CHECKED = ("rpdstore", "importers", "migrations", "tests", "benchmarks", ".ci", "pyproject.toml")
#: Files holding other programs' data (the legacy vectors), not our code.
SKIPPED = ("tests/fixtures/",)

_ROOTS = "|".join(
    re.escape(r)
    for r in ("/work", "/home", "/root", "/Users", "/opt", "/mnt", "/srv", "/var/folders")
)
MACHINE_PATH = re.compile(
    # An absolute path under a machine's own folders ...
    rf"(?<![\w.~/-])(?:{_ROOTS})/[\w.-]"
    # ... or into a virtual environment or an interpreter's installation ...
    r"|(?<![\w.-])(?:/|~/)[^\s'\"]*?(?:\b\.?venv|\.pyenv|site-packages|dist-packages)/"
    # ... or a Windows user folder.
    r"|\b[A-Za-z]:\\{1,2}Users\\"
)


def checked_files() -> list[Path]:
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--", *CHECKED],
        cwd=REPO,
        capture_output=True,
        check=False,
    )
    if listed.returncode != 0:  # not a git checkout (an sdist): every file there is
        return [p for c in CHECKED for p in sorted((REPO / c).rglob("*")) if p.is_file()]
    names = [n for n in listed.stdout.decode().split("\0") if n]
    return [REPO / n for n in names if not n.startswith(SKIPPED)]


def machine_paths(text: str) -> list[str]:
    return [m.group(0) for m in MACHINE_PATH.finditer(text)]


def test_no_machine_paths_in_code_tests_or_ci() -> None:
    found = []
    for path in checked_files():
        try:
            text = path.read_text("utf-8")
        except (UnicodeDecodeError, FileNotFoundError):
            continue  # binary data (a bundled sample), or deleted in the work tree
        for lineno, line in enumerate(text.splitlines(), 1):
            found += [f"{path.relative_to(REPO)}:{lineno}: {hit}" for hit in machine_paths(line)]
    assert not found, "paths of one machine:\n" + "\n".join(found)


# Written with {R} for the root "/", so that this file holds no such path itself:
# the whole-tree check above reads this file too.
@pytest.mark.parametrize(
    "line",
    [
        'RPDSTORE = Path("{R}work{R}venv{R}bin{R}rpdstore")',
        "cmd = '{R}home{R}ana{R}project{R}.venv{R}bin{R}python'",
        "python = '{R}root{R}.pyenv{R}versions{R}3.11.7{R}bin{R}python3'",
        'site = "{R}usr{R}lib{R}python3{R}dist-packages{R}rpdstore"',
        'x = "{R}Users{R}ana{R}rpdstore"',
        'p = "~{R}venv{R}bin{R}rpdstore"',
        r'p = "C:{W}Users{W}ana{W}rpdstore"',
        "export PATH={R}opt{R}tools{R}bin:$PATH",
    ],
)
def test_the_check_finds_machine_paths(line: str) -> None:
    assert machine_paths(line.replace("{R}", "/").replace("{W}", "\\"))


@pytest.mark.parametrize(
    "line",
    [
        'RPDSTORE = Path(sys.executable).parent / "rpdstore"',
        "python3 -m venv .venv && . .venv/bin/activate",
        "\"COPY robot TO '/tmp/rpdstore-evil.csv'\"",
        'CHROMIUM = "/usr/bin/chromium"',
        'TOKEN = "~/.config/rpdstore/token"',
        "LEGACY = Path(__file__).parent / 'fixtures' / 'legacy'",
        '"https://example.com/home/page"',
    ],
)
def test_the_check_lets_portable_paths_pass(line: str) -> None:
    assert not machine_paths(line)
