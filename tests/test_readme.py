"""Every example in README.md and docs/*.md runs as written, and shown output must match.

The conventions (also told to writers in docs/README.md, "Examples"):

* A page is one shell session in a new, empty directory: its ``console`` and
  ``python`` blocks run in order, top to bottom, sharing files, stores and
  environment variables (``export``).
* In a ``console`` block, ``$ `` starts a command and the lines after it, up to the
  next command, are its output: what a terminal 80 columns wide shows (stdout and
  stderr together). A command shown without output is run, its output not compared.
  In an output line ``...`` stands for any text, and a line that is only ``...`` for
  any number of lines.
* A command exits 0, unless its comment starts ``exit code N``
  (``$ rpdstore diff a.db b.db  # exit code 3: they differ``).
* The commands a session can run: ``rpdstore ...`` (run in-process), ``export
  NAME=VALUE`` and ``cp SRC DST``; ``$(rpdstore ...)`` is replaced by what that
  command prints, as a shell does. Anything else fails the test.
* Each store a page names (``fleet.sqlite``, any ``NAME.sqlite``, a
  ``postgresql+psycopg://`` URL) is a fresh store on the test's backend, so every
  page runs on SQLite and, with ``$RPDSTORE_TEST_PG_URL``, on PostgreSQL; output
  naming the store shows the page's name for it.
* In a ``python`` block, a comment after an expression that starts with a Python
  literal (``# 'Picasso'``, ``# 3``) is checked against the value; one that starts
  with a class name is checked against the value's type (``# ImportSummary``,
  ``# [DeployedFile, ...]`` a non-empty list of them, ``# Reverted(changeset=5,
  ...)`` the type and each field given as a literal). Other comments are prose.
* A block preceded by ``<!-- not run: REASON -->`` is not run (``serve`` runs until
  Ctrl-C); every other console, python, sh or bash block is. README.md's first two
  blocks, the install-and-run commands, are the exception: the tests at the end of
  this module check them.

docs/cli-reference.md is generated from the commands' own help and is not run.
"""

from __future__ import annotations

import ast
import io
import re
import shlex
import shutil
import tokenize
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers import no_bug
from typer.testing import CliRunner

from rpdstore.cli import app

ROOT = Path(__file__).parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs"
#: Generated pages: examples there are the commands' docstrings, not sessions.
GENERATED = (DOCS / "cli-reference.md",)
PAGES = [README, *sorted(p for p in DOCS.glob("*.md") if p not in GENERATED)]
#: Languages of blocks that are commands or code: each runs, or says why not.
RUN = ("console", "python")
SHELL = ("sh", "bash", "shell", "zsh")
#: A store the docs name: a SQLite file or a PostgreSQL URL.
STORE = re.compile(r"[\w.-]+\.sqlite|postgresql\+psycopg://[^\s'\"]+")
#: The two install-and-run commands at the top of README.md (checked below).
README_COMMANDS = 2

#: Makes a fresh, empty store location from a short name (conftest's ``new_store``).
NewStore = Callable[[str], str]


@dataclass(frozen=True)
class Block:
    """One fenced code block of a page."""

    page: Path
    line: int  # the opening fence's line number
    lang: str
    lines: tuple[str, ...]
    not_run: str | None  # the reason given in <!-- not run: ... -->, if any

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The page's fenced code blocks, in order."""
    lines = page.read_text(encoding="utf-8").splitlines()
    found: list[Block] = []
    i = 0
    while i < len(lines):
        fence = re.match(r"(\s*)```(\S*)", lines[i])
        if not fence:
            i += 1
            continue
        assert not fence[1], f"{page.name}:{i + 1}: indented fence (blocks start at column 0)"
        end = next((j for j in range(i + 1, len(lines)) if lines[j] == "```"), None)
        assert end is not None, f"{page.name}:{i + 1}: the block is not closed"
        before = next((lines[j].strip() for j in range(i - 1, -1, -1) if lines[j].strip()), "")
        reason = re.fullmatch(r"<!-- not run: (.+?) -->", before)
        found.append(
            Block(page, i + 1, fence[2], tuple(lines[i + 1 : end]), reason[1] if reason else None)
        )
        i = end + 1
    return found


def _split_comment(line: str) -> tuple[str, str]:
    """(command, comment) as a shell splits them: ``#`` starting a word, not quoted."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip(), line[i + 1 :].strip()
    return line.rstrip(), ""


def steps(block: Block) -> list[tuple[str, list[str]]]:
    """(command line, shown output lines) of a console block."""
    found: list[tuple[str, list[str]]] = []
    for line in block.lines:
        if line.startswith("$ "):
            found.append((line[2:], []))
        else:
            assert found, f"{block.where}: output before the first command"
            found[-1][1].append(line)
    return found


def shows(expected: list[str], actual: str) -> bool:
    """Whether ``actual`` is the output shown (``...`` elides text, a ``...`` line lines)."""
    pattern = "".join(
        r"(?:.*\n)*?" if line == "..." else re.escape(line).replace(r"\.\.\.", ".*") + "\n"
        for line in _trimmed(expected)
    )
    text = "".join(line + "\n" for line in _trimmed(actual.splitlines()))
    return re.fullmatch(pattern, text) is not None


def _trimmed(lines: list[str]) -> list[str]:
    out = [line.rstrip() for line in lines]
    while out and not out[-1]:
        out.pop()
    return out


_NO_LITERAL = object()


def _literal_prefix(text: str) -> object:
    """The Python literal ``text`` starts with, or _NO_LITERAL."""
    if not text or not (text[0] in "'\"[({-0123456789" or text.startswith(("True", "False"))):
        return _NO_LITERAL
    for end in range(len(text), 0, -1):
        try:
            return ast.literal_eval(text[:end])
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            continue
    return _NO_LITERAL


def _has_ellipsis(value: object) -> bool:
    if value is Ellipsis:
        return True
    if isinstance(value, list | tuple | set):
        return any(_has_ellipsis(v) for v in value)
    return False


def _closing(text: str) -> int:
    """The index of the parenthesis closing the first one in ``text``."""
    depth = 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == ")" and depth == 0:
            return i
    return len(text) - 1


def claim(value: object, comment: str, where: str) -> None:
    """Check what a Python example's comment says about the value before it."""
    text = comment.lstrip("#").strip()
    said = f"{where}: the comment says {text!r}, the value is {value!r}"
    literal = _literal_prefix(text)
    if literal is not _NO_LITERAL and not _has_ellipsis(literal):
        assert value == literal, said
        return
    many = re.match(r"\[([A-Z]\w*), \.\.\.\]", text)
    if many:
        assert isinstance(value, list) and value, said
        assert all(type(v).__name__ == many[1] for v in value), said
        return
    name = re.match(r"[A-Z]\w*", text)
    if not name:
        return  # prose
    assert type(value).__name__ == name[0], said
    if text[name.end() :].startswith("("):
        # "Name(a=1, ...)": the fields given, the rest elided
        given = text[: _closing(text) + 1].replace(", ...)", ")")
        call = ast.parse(given, mode="eval").body
        assert isinstance(call, ast.Call), said
        for keyword in call.keywords:
            try:
                field = ast.literal_eval(keyword.value)
            except ValueError:
                continue
            if keyword.arg is not None and not _has_ellipsis(field):
                assert getattr(value, keyword.arg) == field, said


class _Claims(ast.NodeTransformer):
    """Wrap each commented expression statement in a call to ``claim``."""

    def __init__(self, comments: dict[int, str], page: str, offset: int) -> None:
        self.comments, self.page, self.offset = comments, page, offset

    def visit_Expr(self, node: ast.Expr) -> ast.Expr:
        line = node.end_lineno or node.lineno
        comment = self.comments.get(line)
        if comment is None:
            return node
        where = f"{self.page}:{line + self.offset}"
        node.value = ast.Call(
            ast.Name("_docs_claim", ast.Load()),
            [node.value, ast.Constant(comment), ast.Constant(where)],
            [],
        )
        return node


class Session:
    """One page's shell session: a directory, its stores and environment."""

    def __init__(self, page: Path, new_store: NewStore, monkeypatch: pytest.MonkeyPatch) -> None:
        self.page = page
        self.new_store = new_store
        self.monkeypatch = monkeypatch
        self.runner = CliRunner()
        self.stores: dict[str, str] = {}
        self.namespace: dict[str, object] = {"__name__": "__docs__", "_docs_claim": claim}
        self.ran: list[str] = []

    def store(self, name: str) -> str:
        """The backend's store standing for the store ``name`` the page gives."""
        if name not in self.stores:
            stem = name.removesuffix(".sqlite") if name.endswith(".sqlite") else "pg_"
            tag = re.sub(r"\W", "", stem if stem != "pg_" else stem + name.rsplit("/")[-1])
            self.stores[name] = self.new_store(f"{tag[:20] or 'store'}{len(self.stores)}")
        return self.stores[name]

    def _arg(self, arg: str) -> str:
        return self.store(arg) if STORE.fullmatch(arg) else arg

    def _as_shown(self, output: str) -> str:
        """Output naming each store as rpdstore names the page's own: a SQLite file by
        its absolute path in the session's directory, a URL as the page gives it."""
        for name, store in sorted(self.stores.items(), key=lambda kv: -len(kv[1])):
            shown = str(Path.cwd() / name) if name.endswith(".sqlite") else name
            output = output.replace(store, shown)
        return output

    def _rpdstore(self, argv: list[str]) -> tuple[int, str]:
        result = self.runner.invoke(app, argv)
        no_bug(result)
        return result.exit_code, result.output

    def _substitute(self, command: str, where: str) -> str:
        def output(match: re.Match[str]) -> str:
            argv = [self._arg(a) for a in shlex.split(match[1])]
            assert argv[0] == "rpdstore", f"{where}: only $(rpdstore ...) is run"
            code, out = self._rpdstore(argv[1:])
            assert code == 0, (where, out)
            return out.strip()

        command = re.sub(r"\$\(([^()]*)\)", output, command)
        assert "$" not in command, f"{where}: only $(rpdstore ...) is expanded: {command}"
        return command

    def console(self, block: Block) -> None:
        for offset, (line, expected) in enumerate(steps(block)):
            where = f"{block.where} (command {offset + 1}: {line})"
            assert not line.endswith("\\"), f"{where}: one command per line"
            command, comment = _split_comment(line)
            code = re.match(r"exit code (\d+)", comment)
            argv = shlex.split(self._substitute(command, where))
            self.ran.append(" ".join(argv))
            if argv[0] == "export":
                assert len(argv) == 2 and "=" in argv[1], where
                name, value = argv[1].split("=", 1)
                self.monkeypatch.setenv(name, self._arg(value))
                assert not expected, f"{where}: export prints nothing"
            elif argv[0] == "cp":
                assert len(argv) == 3, where
                shutil.copy(argv[1], argv[2])
                assert not expected, f"{where}: cp prints nothing"
            elif argv[0] == "rpdstore":
                exit_code, out = self._rpdstore([self._arg(a) for a in argv[1:]])
                out = self._as_shown(out)
                assert exit_code == (int(code[1]) if code else 0), (where, exit_code, out)
                if expected:
                    shown = "\n".join(expected)
                    assert shows(expected, out), f"{where}: shows\n{shown}\nbut prints\n{out}"
            else:
                pytest.fail(
                    f"{where}: {argv[0]!r} is not run by the docs test (rpdstore, export, cp); "
                    "precede the block with <!-- not run: why -->"
                )

    def python(self, block: Block) -> None:
        source = "\n".join(block.lines) + "\n"
        source = re.sub(rf"([\"'])({STORE.pattern})\1", lambda m: repr(self.store(m[2])), source)
        comments = {
            tok.start[0]: tok.string
            for tok in tokenize.generate_tokens(io.StringIO(source).readline)
            if tok.type == tokenize.COMMENT
        }
        page = str(block.page.relative_to(ROOT))
        tree = _Claims(comments, page, block.line).visit(ast.parse(source))
        tree = ast.increment_lineno(ast.fix_missing_locations(tree), block.line)
        self.ran.append(f"python block at {block.where}")
        exec(compile(tree, str(block.page), "exec"), self.namespace)

    def run(self, block: Block) -> None:
        if block.lang == "console":
            self.console(block)
        elif block.lang == "python":
            self.python(block)


def runnable(page: Path) -> Iterator[Block]:
    for index, block in enumerate(blocks(page)):
        if page == README and index < README_COMMANDS:
            continue
        if block.lang in RUN and block.not_run is None:
            yield block


@dataclass(frozen=True)
class Expect:
    """What a page's session must at least do, so it cannot shrink to nothing."""

    commands: tuple[str, ...] = ()  # each the start of a command the page runs
    files: tuple[str, ...] = ()  # left in the directory afterwards
    steps: int = 1


EXPECT = {
    "README.md": Expect(("rpdstore --db fleet.sqlite import", "rpdstore param set"), (), 8),
    "docs/services.md": Expect(("rpdstore selected", "rpdstore settings get", "rpdstore shape")),
    "docs/import-export.md": Expect(
        ("rpdstore export --per-robot", "rpdstore diff", "rpdstore legacy dump"),
        ("Sancho.db", "fleet.bin", "deploy/Sancho.db"),
        10,
    ),
    "docs/editing-and-history.md": Expect(
        ("rpdstore revert", "rpdstore show", "rpdstore export --at", "rpdstore history"),
        ("then.db",),
    ),
    "docs/sync.md": Expect(("rpdstore sync deploy --dry-run",), ("deploy/Picasso-2.db",)),
    "docs/devices.md": Expect(
        ("rpdstore devices", "rpdstore pose", "rpdstore plot"), ("guide.svg",)
    ),
    "docs/reports.md": Expect(
        ("rpdstore report run drift", "rpdstore sql", "rpdstore report run device-inventory"),
        ("inventory.png",),
    ),
    "docs/postgresql.md": Expect(("rpdstore db copy fleet.sqlite postgresql+psycopg://",)),
    "docs/http-api.md": Expect(("python block",)),
    "docs/python-api.md": Expect(("python block",), ("out.db", "then.db", "guide.svg")),
}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_examples_run_as_shown(
    page: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    new_store: NewStore,
) -> None:
    """The page's sessions and snippets, in order, in a new directory, on each backend."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    for name in ("RPDSTORE_DB", "FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("COLUMNS", "80")  # the width the shown tables have
    session = Session(page, new_store, monkeypatch)
    for block in runnable(page):
        session.run(block)
    expect = EXPECT.get(page.relative_to(ROOT).as_posix(), Expect(steps=0))
    assert len(session.ran) >= expect.steps, session.ran
    for start in expect.commands:
        shown = [c for c in session.ran if c.startswith(start)]
        assert shown, f"{page.name} runs {start!r}"
    for name in expect.files:
        assert (work / name).is_file(), f"{page.name} leaves {name}"


def test_expectations_name_pages() -> None:
    """Every page with expectations exists (a renamed page keeps its checks)."""
    for name in EXPECT:
        assert (ROOT / name).is_file(), name


def test_every_block_runs_or_says_why() -> None:
    """No command or code block is skipped silently; the skipped ones are few."""
    skipped = []
    for page in PAGES:
        for index, block in enumerate(blocks(page)):
            if page == README and index < README_COMMANDS:
                assert block.lang == "sh", "README.md starts with the two install commands"
                continue
            if block.not_run is not None:
                skipped.append(block.where)
            elif block.lang in SHELL:
                pytest.fail(f"{block.where}: a {block.lang} block: make it console, or not run")
            elif any(line.startswith("$ ") for line in block.lines):
                assert block.lang == "console", f"{block.where}: a session is a console block"
    assert len(skipped) <= 8, skipped


def test_the_harness_compares_output() -> None:
    """``...`` elides; anything else must match line for line."""
    assert shows(["a", "...", "d"], "a\nb\nc\nd\n")
    assert shows(["a ... c"], "a b c")
    assert shows(["a", "..."], "a\n")
    assert not shows(["a", "b"], "a\nc\n")
    assert not shows(["a"], "a\nb\n")
    assert not shows(["1 warning"], "2 warnings")
    claim("Picasso", "# 'Picasso' (the selected robot)", "x")
    claim(3, "# 3", "x")
    with pytest.raises(AssertionError):
        claim(2, "# 3", "x")
    with pytest.raises(AssertionError):
        claim("x", "# ImportSummary", "x")
    claim([Block(README, 1, "", (), None)], "# [Block, ...]", "x")
    with pytest.raises(AssertionError):
        claim(Block(README, 1, "", (), None), "# Block(line=2, ...)", "x")
    claim("x", "# any prose", "x")


# -- the two commands at the top of README.md ------------------------------------------


def test_readme_first_lines_are_the_two_commands() -> None:
    blocks_ = re.findall(r"```sh\n(.*?)\n```", README.read_text(), re.S)
    assert "pip install ." in blocks_[0] and "rpdstore legacy sample" in blocks_[0]
    assert "pip install -e '.[test]'" in blocks_[1] and blocks_[1].endswith("pytest")
    ci = (ROOT / ".ci" / "run").read_text()
    assert blocks_[1] in ci, ".ci/run runs the README's test command"
    first = [b for b in blocks(README)][:README_COMMANDS]
    assert [b.lines[0] for b in first] == blocks_[:2], "they are the README's first blocks"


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
