"""A bulk edit over the robots a fleet filter matches: its preview, before it is saved.

The edit is one of the bulk edits the store makes (``Store.set_param``,
``unset_param``, ``set_key``, ``set_settings``, ``remove_settings``; over HTTP
``POST /api/v1/edits``).  :func:`preview` runs the same pure edit
(``rpdstore.edit``) over the robots' current states in memory and writes
nothing: which robots it changes, which it leaves as they are, and the diff
of the first few.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final, Literal, cast, get_args

from sqlalchemy import Connection

from rpdstore import edit, ini
from rpdstore.db import history as h
from rpdstore.diff import diff_fleets
from rpdstore.errors import UsageError
from rpdstore.model import Fleet

Op = Literal["set_param", "unset_param", "set_key", "set_settings", "remove_settings"]
OPS: Final[tuple[str, ...]] = get_args(Op)
#: Robots whose diff a preview shows (the rest are counted and named).
DIFFED: Final = 5


@dataclass(frozen=True, slots=True)
class BulkChange:
    """What a bulk edit does, as ``POST /api/v1/edits`` takes it (``op`` and its fields)."""

    op: Op
    name: str | None = None
    value: str | None = None
    module: str | None = None
    alias: str | None = None
    key: str | None = None
    section: str | None = None
    config: str | None = None

    def _need(self, field: str) -> str:
        value = getattr(self, field)
        if value is None or (field not in ("value", "config", "section") and not value.strip()):
            raise UsageError(f"{self.op.replace('_', ' ')}: give the {field}")
        return cast(str, value)

    def edit(self) -> edit.Edit:
        """The pure edit (EditError, UsageError: it cannot be made as given)."""
        op = self.op
        if op == "set_param":
            return edit.set_param(self._need("name"), self._need("value"))
        if op == "unset_param":
            return edit.unset_param(self._need("name"))
        if op == "set_settings":
            return edit.set_settings(
                self._need("module"), self._need("alias"), self._need("config")
            )
        if op == "remove_settings":
            return edit.remove_settings(self._need("module"), self._need("alias"))
        return edit.set_key(
            self._need("module"),
            self._need("alias"),
            self._need("key"),
            self._need("value"),
            self.section,
        )

    @property
    def with_module(self) -> str | None:
        """Only robots with this module are edited (set_key, as the store's bulk edit)."""
        return self.module if self.op == "set_key" else None

    def describe(self) -> str:
        """What it does, in the CLI's words (the changeset's message when none is typed)."""
        where = f"[{self.section}] " if self.section is not None else ""
        return {
            "set_param": lambda: f"param set {self.name}={self.value}",
            "unset_param": lambda: f"param unset {self.name}",
            "set_settings": lambda: f"settings set {self.module}:{self.alias}",
            "remove_settings": lambda: f"settings remove {self.module}:{self.alias}",
            "set_key": lambda: (
                f"settings set-key {self.module}:{self.alias} {where}{self.key}={self.value}"
            ),
        }[self.op]()


def parse_change(form: dict[str, str]) -> BulkChange:
    """A :class:`BulkChange` from form fields (``op``, then the fields it needs)."""
    op = form.get("op", "")
    if op not in OPS:
        raise UsageError(f"unknown bulk edit {op!r}: one of {', '.join(OPS)}")

    def text(field: str) -> str | None:
        value = form.get(field)
        return None if value is None else value

    section = form.get("section", "")
    return BulkChange(
        cast(Op, op),
        name=text("name"),
        value=text("value"),
        module=text("module"),
        alias=text("alias"),
        key=text("key"),
        section=section if section.strip() else None,
        config=text("config"),
    )


@dataclass(frozen=True, slots=True)
class BulkPreview:
    """What a bulk edit would do: the robots it changes, in store order, and a diff."""

    change: BulkChange
    changed: tuple[str, ...]
    unchanged: int  # robots of the selection it leaves as they are
    diff: tuple[str, ...]  # ``rpdstore diff`` lines for the first DIFFED robots changed


def preview(conn: Connection, names: Sequence[str], change: BulkChange) -> BulkPreview:
    """``change`` over the robots ``names`` (store order), in memory: nothing is written."""
    run = change.edit()
    states = h.robot_states(conn, names)
    module = None if change.with_module is None else ini.fold(change.with_module)
    before: list[h.RobotState] = []
    after: list[h.RobotState] = []
    for name in names:
        state = states.get(name)
        if state is None:
            continue
        if module is not None and not any(
            ini.fold(s.module) == module for s in state.robot.settings
        ):
            continue
        new = run(state)
        if new != state:
            before.append(state)
            after.append(new)
    shown = slice(0, DIFFED)
    diff = diff_fleets(
        _fleet(before[shown]), _fleet(after[shown]), "stored", "after the edit"
    ).lines()
    return BulkPreview(
        change,
        tuple(s.robot.name for s in before),
        len(names) - len(before),
        tuple(diff) if before else (),
    )


def _fleet(states: Sequence[h.RobotState]) -> Fleet:
    return Fleet(tuple(s.robot for s in states), None, tuple(t for s in states for t in s.opaque))
