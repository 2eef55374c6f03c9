"""The root command's sub-commands, built when used: a command starts in the time it needs.

Typer turns every command into a Click command (its options, their types and
help) before it runs any of them; for 37 commands in 11 modules that was most
of a read command's start-up (``benchmarks/bench_startup.py``).  Here the root
group knows each command as ``module:attribute`` and imports and builds it on
first use, so ``rpdstore selected`` loads the services module and nothing
else, and ``rpdstore --help`` lists the commands from their docstrings without
building their options.  ``group.commands`` still behaves as Click's mapping
(name -> command), building what it is asked for.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Iterator, MutableMapping
from typing import Any

import typer
import typer.main
from typer._click import Command, Context, HelpFormatter
from typer._click.utils import make_default_short_help
from typer.core import TyperGroup
from typer.models import DefaultPlaceholder

#: Every sub-command of ``rpdstore`` in help order: a Typer sub-app or a function.
COMMANDS = {
    "import": "rpdstore.cli.transfer:import_",
    "export": "rpdstore.cli.transfer:export",
    "diff": "rpdstore.cli.compare:diff",
    "sync": "rpdstore.cli.sync:sync",
    "sql": "rpdstore.cli.reports:sql",
    "plot": "rpdstore.cli.reports:plot",
    "serve": "rpdstore.cli.serve:serve",
    "robots": "rpdstore.cli.services:robots",
    "selected": "rpdstore.cli.services:selected",
    "select": "rpdstore.cli.services:select",
    "aliases": "rpdstore.cli.services:aliases",
    "shape": "rpdstore.cli.services:shape",
    "devices": "rpdstore.cli.devices:devices",
    "pose": "rpdstore.cli.devices:pose",
    "history": "rpdstore.cli.history:history",
    "show": "rpdstore.cli.history:show",
    "revert": "rpdstore.cli.history:revert",
    "db": "rpdstore.cli.db:app",
    "legacy": "rpdstore.cli.legacy:app",
    "robot": "rpdstore.cli.edit:robot_app",
    "param": "rpdstore.cli.edit:param_app",
    "settings": "rpdstore.cli.edit:settings_app",
    "report": "rpdstore.cli.reports:app",
    "profile": "rpdstore.cli.profiles:profile_app",
    "explain": "rpdstore.cli.profiles:explain",
    "export-ros": "rpdstore.cli.ros:export_ros",
    "import-urdf": "rpdstore.cli.ros:import_urdf",
}


def _target(name: str) -> Any:
    module, _, attribute = COMMANDS[name].partition(":")
    return getattr(importlib.import_module(module), attribute)


def _plain_help(command: Command) -> None:
    """Help as plain text (Click's formatter), for the command and all below it.

    Rich's help panels cost more to render than a read command costs to run.
    """
    command.rich_markup_mode = None  # type: ignore[attr-defined]
    for sub in getattr(command, "commands", {}).values():
        _plain_help(sub)


def build(name: str) -> Command:
    """The Click command ``rpdstore NAME``, as Typer builds it."""
    target = _target(name)
    if isinstance(target, typer.Typer):
        command: Command = typer.main.get_group(target)
    else:
        single = typer.Typer(add_completion=False)
        single.command(name)(target)
        command = typer.main.get_command(single)
    command.name = name
    _plain_help(command)
    return command


def short_help(name: str, limit: int) -> str:
    """The line ``rpdstore --help`` shows for NAME, from its docstring or help (nothing built)."""
    target = _target(name)
    if isinstance(target, typer.Typer):
        text = target.info.help
        text = "" if isinstance(text, DefaultPlaceholder) or text is None else text
    else:
        text = inspect.getdoc(target) or ""
    return make_default_short_help(text, limit)


class _Commands(MutableMapping[str, Command]):
    """Click's ``commands`` mapping, building each command the first time it is looked up."""

    def __init__(self) -> None:
        self._built: dict[str, Command] = {}

    def __getitem__(self, name: str) -> Command:
        if name not in self._built:
            if name not in COMMANDS:
                raise KeyError(name)
            self._built[name] = build(name)
        return self._built[name]

    def __setitem__(self, name: str, command: Command) -> None:
        self._built[name] = command

    def __delitem__(self, name: str) -> None:
        del self._built[name]

    def __iter__(self) -> Iterator[str]:
        yield from COMMANDS
        yield from (n for n in self._built if n not in COMMANDS)

    def __len__(self) -> int:
        return len(set(COMMANDS) | set(self._built))

    def __contains__(self, name: object) -> bool:
        return name in COMMANDS or name in self._built


class LazyGroup(TyperGroup):
    """The root group: sub-commands from :data:`COMMANDS`, built when used."""

    def __init__(self, **attrs: Any) -> None:
        super().__init__(**attrs)
        self.commands = _Commands()

    def list_commands(self, ctx: Context) -> list[str]:
        return list(self.commands)

    def format_commands(self, ctx: Context, formatter: HelpFormatter) -> None:
        names = self.list_commands(ctx)
        limit = formatter.width - 6 - max(len(n) for n in names)
        with formatter.section("Commands"):
            formatter.write_dl([(n, short_help(n, limit)) for n in names])
