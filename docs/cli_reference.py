"""Generate docs/cli-reference.md from the Typer app (``rpdstore.cli.app``).

    python docs/cli_reference.py           # rewrite docs/cli-reference.md
    python docs/cli_reference.py --check   # exit 1 if it is not what this would write

The reference is built from the command objects Typer makes (``typer.main.get_command``):
each command's docstring, its parameters' declarations, help, defaults and whether they
are required. Nothing is read from the terminal, the colour settings or the environment
(``$RPDSTORE_DB`` names an environment variable here, its value is never looked at), so
the output is the same on every machine. tests/test_docs.py fails when the file is stale.
"""

from __future__ import annotations

import argparse
import inspect
import re
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import typer
import typer.main

from rpdstore.cli import app

OUT = Path(__file__).with_name("cli-reference.md")
#: How to regenerate, as the stale-file test says it.
REGENERATE = "python docs/cli_reference.py"

_MARKDOWN_SPECIAL = re.compile(r"([\\`*_\[\]<>|#])")


def _escape(text: str) -> str:
    """Help text as literal Markdown (backslash before every character Markdown reads)."""
    return _MARKDOWN_SPECIAL.sub(r"\\\1", text)


def _code(text: str) -> str:
    """An inline code span holding ``text`` exactly, whatever backticks it holds."""
    fence = "`"
    while fence in text:
        fence += "`"
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def _anchor(path: str) -> str:
    """The anchor GitHub gives the heading ``path`` (e.g. ``rpdstore settings set-key``)."""
    return path.lower().replace(" ", "-")


def _commands(command: Any, path: str) -> Iterator[tuple[str, Any]]:
    """(command path, command) for ``command`` and, depth first, everything under it."""
    yield path, command
    for name, sub in (getattr(command, "commands", None) or {}).items():
        if not getattr(sub, "hidden", False):
            yield from _commands(sub, f"{path} {name}")


def _is_option(param: Any) -> bool:
    return bool(param.param_type_name == "option")


def _metavar(param: Any) -> str:
    """A placeholder for an argument or an option's value.

    Its metavar if it declares one, else the argument's name or the option's long
    name in capitals (``--on-conflict ON_CONFLICT``), with ``...`` when it takes many.
    """
    if param.metavar:
        name = str(param.metavar)
    elif _is_option(param):
        name = max(param.opts, key=len).lstrip("-").replace("-", "_").upper()
    else:
        name = (param.name or "value").strip("_").upper()
    return f"{name}..." if param.nargs == -1 else name


def _usage(path: str, command: Any) -> str:
    """The usage line, in click's classic form: required ARG, optional [ARG], many ARG...."""
    pieces = [path, "[OPTIONS]"]
    for param in command.params:
        if _is_option(param) or getattr(param, "hidden", False):
            continue
        pieces.append(_metavar(param) if param.required else f"[{_metavar(param)}]")
    if getattr(command, "commands", None) is not None:
        pieces.append("COMMAND [ARGS]...")
    return " ".join(pieces)


def _default(param: Any) -> str | None:
    """The default worth showing: not for flags off by default, nor for nothing."""
    default = param.default
    if callable(default):
        return "(computed when run)"
    if default is None or (getattr(param, "is_flag", False) and default is False):
        return None
    if isinstance(default, list | tuple):
        if not default:
            return None
        return ", ".join(str(d) for d in default)
    return str(default.value if hasattr(default, "value") else default)


def _choices(param: Any) -> list[str]:
    """The values a parameter accepts when they are a fixed set (a Literal or an Enum)."""
    choices = getattr(getattr(param, "type", None), "choices", None)
    if choices is None:  # Typer 0.29 keeps the annotation instead of a click Choice
        annotation = getattr(getattr(param, "type_descriptor", None), "annotation", None)
        if get_origin(annotation) is Literal:
            choices = get_args(annotation)
    return [str(getattr(c, "value", c)) for c in choices or ()]


def _param(param: Any) -> str:
    """One Markdown list item for an argument or option."""
    if _is_option(param):
        opts = sorted([*param.opts], key=lambda o: (o.startswith("--"), o))
        names = ", ".join(opts)
        if param.secondary_opts:
            names += " / " + ", ".join(param.secondary_opts)
        if not getattr(param, "is_flag", False):
            names += f" {_metavar(param)}"
    else:
        names = _metavar(param)
    facts = []
    choices = _choices(param)
    if choices:
        facts.append("one of " + ", ".join(_code(c) for c in choices))
    if param.required:
        facts.append("required")
    if param.multiple:
        facts.append("repeatable")
    default = _default(param)
    if default is not None:
        facts.append(f"default: {_code(default)}")
    envvar = getattr(param, "envvar", None)
    if envvar:
        envvars = [envvar] if isinstance(envvar, str) else list(envvar)
        facts.append("environment: " + ", ".join(_code(f"${e}") for e in envvars))
    item = f"- {_code(names)}"
    if param.help:
        item += f": {_escape(' '.join(param.help.split()))}"
    if facts:
        item += f" ({'; '.join(facts)})"
    return item


def _section(path: str, command: Any, depth: int) -> list[str]:
    lines = [f"{'#' * min(depth + 2, 6)} {path}", ""]
    help_text = inspect.cleandoc(command.help or "").replace("\b\n", "")
    lines += ["```text", f"Usage: {_usage(path, command)}"]
    if help_text:
        lines += ["", *help_text.splitlines()]
    lines += ["```", ""]
    visible = [p for p in command.params if not getattr(p, "hidden", False)]
    arguments = [p for p in visible if not _is_option(p)]
    options = [p for p in visible if _is_option(p)]
    if arguments:
        lines += ["Arguments:", "", *(_param(p) for p in arguments), ""]
    lines += ["Options:", "", *(_param(p) for p in options)]
    lines.append(f"- {_code('--help')}: Show the help and exit.")
    lines.append("")
    subs = getattr(command, "commands", None) or {}
    if subs:
        lines += ["Commands:", ""]
        for name, sub in subs.items():
            if getattr(sub, "hidden", False):
                continue
            summary = (inspect.cleandoc(sub.help or "").splitlines() or [""])[0]
            link = f"[{path} {name}](#{_anchor(f'{path} {name}')})"
            lines.append(f"- {link}: {_escape(summary)}")
        lines.append("")
    return lines


def render() -> str:
    """The whole reference, as docs/cli-reference.md holds it."""
    root = typer.main.get_command(app)
    lines = [
        "# CLI reference",
        "",
        f"<!-- Generated from rpdstore.cli.app by docs/cli_reference.py: do not edit by hand;"
        f" run `{REGENERATE}`. -->",
        "",
        "Every `rpdstore` command and sub-command, with its help (the docstring `--help`",
        "prints), its usage line, and its arguments and options with their defaults. The",
        "global options (`--db`, `--wait`) go before the command:",
        "`rpdstore --db fleet.sqlite robots`. The guide to what the commands do together",
        "is in [the documentation](README.md).",
        "",
    ]
    commands = list(_commands(root, "rpdstore"))
    for path, _ in commands:
        depth = path.count(" ")
        lines.append(f"{'  ' * depth}- [{path}](#{_anchor(path)})")
    lines.append("")
    for path, command in commands:
        lines += _section(path, command, path.count(" "))
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if the file is stale; write nothing"
    )
    args = parser.parse_args(argv)
    text = render()
    current = OUT.read_text(encoding="utf-8") if OUT.exists() else None
    if args.check:
        if current != text:
            print(f"{OUT.name} is stale: run '{REGENERATE}'", file=sys.stderr)
            return 1
        return 0
    if current != text:
        OUT.write_text(text, encoding="utf-8")
        print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
