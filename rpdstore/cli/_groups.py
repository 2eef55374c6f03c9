"""A command group with a default subcommand: ``rpdstore param NAME`` = ``param get NAME``.

So the RPD_Server read services keep their short form while the group also
holds the edits (``param set``, ``settings set`` ...).
"""

from __future__ import annotations

import typer
from typer.core import TyperGroup


def with_default(command: str) -> type[TyperGroup]:
    """A TyperGroup class that runs ``command`` when the first word is no subcommand."""

    class DefaultGroup(TyperGroup):
        def parse_args(self, ctx: typer.Context, args: list[str]) -> list[str]:  # type: ignore[override]
            if args and not args[0].startswith("-") and args[0] not in self.commands:
                args = [command, *args]
            return super().parse_args(ctx, args)

    return DefaultGroup
