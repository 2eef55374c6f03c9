"""The docs cannot go stale: the CLI reference is what the CLI says, and every link lands.

docs/cli-reference.md is generated from the Typer app by docs/cli_reference.py;
the examples in the pages are run by tests/test_readme.py.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from types import ModuleType
from typing import Any

import typer.main
from typer.core import TyperGroup

import rpdstore
from rpdstore.cli import app

ROOT = Path(__file__).parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
PAGES = [README, *sorted(DOCS.glob("*.md"))]
REFERENCE = DOCS / "cli-reference.md"

_FENCE = re.compile(r"^```.*?^```", re.S | re.M)
_INLINE_CODE = re.compile(r"(`+).+?\1", re.S)
_LINK = re.compile(r"(?<!\\)\[([^\]\n]*)\]\(([^)\s]+)\)")
_HEADING = re.compile(r"^(#{1,6}) +(.+?) *#*$", re.M)


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location("cli_reference", DOCS / "cli_reference.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _prose(page: Path) -> str:
    """The page without its code blocks and code spans (links there are not links)."""
    text = _FENCE.sub("", page.read_text(encoding="utf-8"))
    return _INLINE_CODE.sub("", text)


def slug(heading: str) -> str:
    """The anchor GitHub makes of a heading (code spans and punctuation dropped)."""
    text = heading.replace("`", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of the page's headings, GitHub's -1, -2 … for repeated ones."""
    found: set[str] = set()
    text = _FENCE.sub("", page.read_text(encoding="utf-8"))
    for match in _HEADING.finditer(text):
        base = slug(match[2])
        name, n = base, 0
        while name in found:
            n += 1
            name = f"{base}-{n}"
        found.add(name)
    return found


def links(page: Path) -> list[str]:
    return [m[2] for m in _LINK.finditer(_prose(page))]


def _commands(command: Any, path: str) -> list[str]:
    paths = [path]
    for name, sub in (getattr(command, "commands", None) or {}).items():
        if not getattr(sub, "hidden", False):
            paths += _commands(sub, f"{path} {name}")
    return paths


def test_cli_reference_is_current() -> None:
    expected: str = _generator().render()
    current = REFERENCE.read_text(encoding="utf-8") if REFERENCE.exists() else ""
    assert current == expected, (
        "docs/cli-reference.md is not what the CLI says now: run `python docs/cli_reference.py`"
    )


def test_cli_reference_has_every_command_and_option() -> None:
    """Every command, recursively, has its section, usage line and every option."""
    text = REFERENCE.read_text(encoding="utf-8")
    sections = {m[2]: m.start() for m in _HEADING.finditer(text)}
    root = typer.main.get_command(app)
    assert isinstance(root, TyperGroup)
    for path in _commands(root, "rpdstore"):
        assert path in sections, f"{path} is missing from the reference"
        assert f"Usage: {path} [OPTIONS]" in text, path
    import_section = text[sections["rpdstore import"] : sections["rpdstore export"]]
    for option in root.commands["import"].params:
        for opt in option.opts:
            if opt.startswith("-"):
                assert opt in import_section, opt


def test_cli_reference_check_mode() -> None:
    """``--check`` says 0 on the checked-in file (the stale case is the test above)."""
    if REFERENCE.read_text(encoding="utf-8") == _generator().render():
        assert _generator().main(["--check"]) == 0


def test_every_relative_link_lands() -> None:
    """Each relative link in README.md and docs/*.md names a file, and a heading there."""
    broken = []
    for page in PAGES:
        for target in links(page):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):
                continue  # https:, mailto: …
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            where = f"{page.relative_to(ROOT)}: ({target})"
            if not file.exists():
                broken.append(f"{where}: no such file")
            elif anchor and file.suffix == ".md" and anchor not in anchors(file):
                broken.append(f"{where}: no heading #{anchor} in {file.name}")
    assert not broken, "\n".join(broken)


def test_every_page_is_reachable_from_the_readme() -> None:
    seen = {README.resolve()}
    todo = [README]
    while todo:
        page = todo.pop()
        for target in links(page):
            path = target.partition("#")[0]
            if not path or re.match(r"[a-z][a-z0-9+.-]*:", path):
                continue
            file = (page.parent / path).resolve()
            if file.suffix == ".md" and file.exists() and file not in seen:
                seen.add(file)
                todo.append(file)
    unlinked = [p.name for p in DOCS.glob("*.md") if p.resolve() not in seen]
    assert not unlinked, f"docs pages no link leads to: {unlinked}"


def test_documented_names_are_exported() -> None:
    """Each ``rpdstore.Name`` the docs cite is exported (or is a sub-package) as documented."""
    cited = set()
    for page in PAGES:
        cited |= set(re.findall(r"`rpdstore\.([A-Za-z_]\w*)`", page.read_text(encoding="utf-8")))
    assert {"RpdstoreError", "UsageError", "open_store"} <= cited
    modules = {n for n in cited if importlib.util.find_spec(f"rpdstore.{n}") is not None}
    missing = sorted(n for n in cited - modules if n not in rpdstore.__all__)
    assert not missing, f"the docs cite rpdstore.{missing} but rpdstore does not export them"
    errors = [n for n in cited if n.endswith("Error")]
    for name in errors:
        assert issubclass(getattr(rpdstore, name), rpdstore.RpdstoreError), name


def test_slugs_follow_github() -> None:
    assert slug("rpdstore settings set-key") == "rpdstore-settings-set-key"
    assert slug("Settings as data") == "settings-as-data"
    assert slug("The `--help` option: why?") == "the---help-option-why"
