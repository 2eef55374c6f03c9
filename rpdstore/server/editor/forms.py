"""The editor's forms: typed fields of a settings text, diffs to preview, form values,
and the merge a form carries after a conflict."""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rpdstore import devices, ini
from rpdstore.edit import NewDevice
from rpdstore.errors import RpdstoreError
from rpdstore.ini_edit import set_ini_value
from rpdstore.merge_fields import FieldConflict, choose_mine_params, choose_mine_text

_NUMBER = re.compile(r"-?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][-+]?\d+)?")
_BOOLS = {"true": "false", "false": "true", "yes": "no", "no": "yes", "on": "off", "off": "on"}


@dataclass(frozen=True, slots=True)
class Field:
    """One key of a settings table as a typed form field."""

    name: str  # form field name: f<line>
    section: str
    key: str
    value: str
    kind: str  # number, bool or text
    choices: tuple[str, ...] = ()


def fields_of(config: str) -> list[Field]:
    out = []
    for e in ini.entries(config):
        value = e.value
        kind, choices = "text", ()  # type: tuple[str, tuple[str, ...]]
        if e.number is not None and _NUMBER.fullmatch(value.strip()):
            kind = "number"
        elif value.strip().lower() in _BOOLS:
            other = _BOOLS[value.strip().lower()]
            other = (
                other.upper() if value.isupper() else other.title() if value.istitle() else other
            )
            kind, choices = "bool", (value, other)
        out.append(Field(f"f{e.line}", e.section, e.key, value, kind, choices))
    return out


def apply_fields(shown: str, raw: str, form: Mapping[str, str]) -> str:
    """The text to save: the raw text as submitted, with every typed field that
    differs from the text the fields were drawn from set on top of it."""
    text = raw
    for f in fields_of(shown):
        value = form.get(f.name)
        if value is not None and value != f.value:
            try:
                text = set_ini_value(text, f.section, f.key, value)
            except RpdstoreError as e:
                raise FormError(str(e), field=f.name) from None
    return text


def line_ends(text: str, crlf: bool) -> str:
    """A text from a form with the line ends it had: browsers send every line break
    of a form as CRLF (HTML's form encoding), so LF texts would turn CRLF on save.
    ``crlf``: the stored text had CRLF (a hidden flag, which no browser rewrites)."""
    lf = text.replace("\r\n", "\n")
    return lf.replace("\n", "\r\n") if crlf else lf


def diff_lines(a: str, b: str, a_name: str, b_name: str) -> list[tuple[str, str]]:
    """A unified diff as (css class, line) pairs; empty when equal."""
    out = []
    for line in difflib.unified_diff(
        a.splitlines(), b.splitlines(), a_name, b_name, lineterm="", n=2
    ):
        cls = "hunk" if line.startswith("@@") else "meta" if line[:3] in ("---", "+++") else ""
        if not cls:
            cls = "add" if line.startswith("+") else "del" if line.startswith("-") else "ctx"
        out.append((cls, line))
    return out


def diff_classes(lines: Sequence[str]) -> list[tuple[str, str]]:
    """Lines of a store diff (``rpdstore diff``), each with its css class."""
    return [(_sign(x.lstrip()), x) for x in lines]


def _sign(x: str) -> str:
    if x.startswith(("+++", "---")):
        return "meta"
    return "add" if x.startswith("+") else "del" if x.startswith("-") else "ctx"


def params_text(params: Sequence[tuple[str, str]]) -> str:
    return "".join(f"{n} = {v}\n" for n, v in params)


@dataclass
class Pending:
    """What a robot page shows in place of the stored values: a preview or a conflict."""

    params: list[tuple[str, str]] | None = None
    settings: dict[tuple[str, str], str] = field(default_factory=dict)
    sensor: dict[str, str] | None = None
    new_table: dict[str, str] | None = None  # the "add a settings table" form, as typed
    #: The revision the forms carry: the one the editor started from, until a save
    #: succeeds or a conflict was shown (None: the robot's current one).
    rev: int | None = None


def form_float(form: Mapping[str, str], key: str) -> float:
    text = form.get(key, "").strip()
    if not text:
        return 0.0
    try:
        x = float(text)
    except ValueError:
        raise FormError(f"{key} {text!r} is not a number", field=key) from None
    if not math.isfinite(x):
        raise FormError(f"{key} {text!r} is not a finite number", field=key)
    return x


def form_int(form: Mapping[str, str], key: str) -> int | None:
    text = form.get(key, "").strip()
    if not text:
        return None
    if not (text.isascii() and text.isdigit()) or int(text) > devices.MAX_ID:
        raise FormError(f"{key} {text!r} is not a device id", field=key)
    return int(text)


class FormError(Exception):
    """A form value that cannot be read: one line; ``field``: the name of the form field
    it is about (None: the form as a whole), where the page shows it."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


def sensor_device(form: Mapping[str, str]) -> NewDevice:
    return NewDevice(
        type=form.get("type", "").strip(),
        x=form_float(form, "x"),
        y=form_float(form, "y"),
        z=form_float(form, "z"),
        yaw=form_float(form, "yaw"),
        pitch=form_float(form, "pitch"),
        roll=form_float(form, "roll"),
        base=form_int(form, "base"),
        chaining=form.get("chaining") == "1",
        joint=form.get("joint") or None,
        module=form.get("module", "").strip() or None,
        alias=(form.get("alias", "").strip() or "0") if form.get("module", "").strip() else None,
        id=form_int(form, "id"),
    )


def form_number(text: str) -> int | None:
    """A revision or changeset id as a form or query sends it (None: not one): digits
    only, fewer than 19 of them (a 64-bit integer, as both databases store it)."""
    return int(text) if text.isascii() and text.isdigit() and len(text) < 19 else None


def params_of(form: Mapping[str, str]) -> list[tuple[str, str]]:
    """The parameters form's rows ``name<i>``/``value<i>``, less those ``drop<i>`` ticks off."""
    out = []
    i = 0
    while f"name{i}" in form:
        name, value = form[f"name{i}"].strip(), form.get(f"value{i}", "")
        if name and form.get(f"drop{i}") != "1":
            out.append((name, value))
        i += 1
    return out


def settings_text(form: Mapping[str, str], *, strict: bool = True) -> str:
    """The text to save; ``strict=False``: the raw text when a field cannot be set
    (to show the form again as typed, with the error)."""
    crlf = form.get("crlf") == "1"
    shown = line_ends(form.get("shown", ""), crlf)
    raw = line_ends(form.get("config", ""), crlf)
    try:
        return apply_fields(shown, raw, form)
    except FormError:
        if strict:
            raise
        return raw


@dataclass(frozen=True, slots=True)
class FieldError:
    """A form error as the robot page shows it: next to the element ``target`` (its id)."""

    target: str
    message: str


def field_error(
    form_kind: str, form: Mapping[str, str], error: Exception, tables: Collection[tuple[str, str]]
) -> FieldError | None:
    """Where on the robot page ``error`` of a ``form_kind`` form (the last part of its
    address: params, settings, sensors, manage) goes; None: the form as a whole.
    ``tables``: the robot's (module, alias) pairs (the other settings form adds one).
    The ids are the ones the robot_*.html partials give their fields."""
    name = error.field if isinstance(error, FormError) else None
    text = str(error)
    if form_kind == "params":
        i = 0
        while name is None and f"name{i}" in form:
            # a store error names the parameter it refuses: ``parameter 'x' ...``, or
            # the parameter and its value: ``shape_2D '1 2' is not a matrix``
            row = form[f"name{i}"].strip()
            if row and (repr(row) in text or f"{row} {form.get(f'value{i}', '')!r}" in text):
                name = f"value{i}"
            i += 1
        return None if name is None else FieldError(f"params-{name}", text)
    if form_kind == "sensors":
        if name is None and text.startswith("device joint"):
            name = "joint"
        return None if name is None else FieldError(f"sensor-{name}", text)
    if form_kind == "manage":
        if name is None and form.get("action") in ("copy", "rename"):
            name = "name"  # the one field those actions read
        return None if name is None else FieldError(f"manage-{name}", text)
    if form_kind == "settings":
        module, alias = form.get("module", ""), form.get("alias", "")
        if (module, alias) in tables:
            return None if name is None else FieldError(f"{module}-{alias}-{name}", text)
        if name is None and text.startswith(("module name", "alias")):
            name = text.split()[0]  # the store's key check names the part it refuses
        return None if name is None else FieldError(f"add-table-{name}", text)
    return None


# -- merging a conflicting save (issue 14, part 5) ------------------------------------------

#: What a merged form is about: ("params",) or ("settings", module, alias).
Table = tuple[str, ...]


@dataclass(frozen=True, slots=True)
class MergeState:
    """A merge the form carries until it is saved: the revisions it was between,
    what merged by itself (labels), and the conflicts the user must choose on."""

    table: Table
    expected: int
    current: int
    theirs: list[str]
    mine: list[str]
    conflicts: list[FieldConflict]

    def dump(self) -> str:
        return json.dumps(
            {
                "expected": self.expected,
                "current": self.current,
                "theirs": self.theirs,
                "mine": self.mine,
                "conflicts": [
                    [list(c.item), c.label, list(c.base), list(c.theirs), list(c.mine)]
                    for c in self.conflicts
                ],
            },
            separators=(",", ":"),
        )


def _strs(x: object) -> list[str]:
    if not isinstance(x, list) or not all(isinstance(s, str) for s in x):
        raise ValueError(x)
    return x


def _well_formed(c: FieldConflict, table: Table) -> bool:
    """Whether a conflict read back from a form has the shape merge_fields gives one."""
    if table == ("params",):
        return len(c.item) == 2 and c.item[0] == "param"
    if c.item == ("text",):
        return len(c.base) == len(c.theirs) == len(c.mine) == 1
    return len(c.item) == 3 and c.item[0] == "key" and len(c.mine) <= 1


def merge_state(form: Mapping[str, str], table: Table) -> MergeState | None:
    """The merge a form carries (hidden ``merge``; None: none)."""
    text = form.get("merge", "")
    if not text:
        return None
    try:
        data = json.loads(text)
        expected, current = data["expected"], data["current"]
        if not (isinstance(expected, int) and isinstance(current, int)):
            raise ValueError(data)
        conflicts = []
        for item, label, base, theirs, mine in data["conflicts"]:
            if not isinstance(label, str):
                raise ValueError(label)
            c = FieldConflict(
                tuple(_strs(item)),
                label,
                tuple(_strs(base)),
                tuple(_strs(theirs)),
                tuple(_strs(mine)),
            )
            if not _well_formed(c, table):
                raise ValueError(c)
            conflicts.append(c)
        theirs_labels, mine_labels = _strs(data["theirs"]), _strs(data["mine"])
    except (ValueError, KeyError, TypeError):
        raise FormError("the form's merge data is damaged: reload the page") from None
    return MergeState(table, expected, current, theirs_labels, mine_labels, conflicts)


def unchosen(form: Mapping[str, str], state: MergeState | None) -> list[str]:
    """The conflicts of ``state`` the form has no choice (``pick<i>``) for."""
    if state is None:
        return []
    return [
        c.label
        for i, c in enumerate(state.conflicts)
        if form.get(f"pick{i}") not in ("theirs", "mine")
    ]


def settings_table(form: Mapping[str, str]) -> Table:
    return ("settings", form.get("module", ""), form.get("alias", ""))


def resolved_text(form: Mapping[str, str], *, strict: bool = True) -> str:
    """The settings text to save: the form's, with "mine" set where it was chosen."""
    text = settings_text(form, strict=strict)
    state = merge_state(form, settings_table(form))
    if state is None:
        return text
    picked = [c for i, c in enumerate(state.conflicts) if form.get(f"pick{i}") == "mine"]
    # The whole text first: a key chosen as mine then holds in it as well.
    for c in sorted(picked, key=lambda c: c.item != ("text",)):
        try:
            text = choose_mine_text(text, c)
        except RpdstoreError:
            if strict:
                raise
    return text


def resolved_params(form: Mapping[str, str]) -> list[tuple[str, str]]:
    """The parameter rows to save: the form's, with "mine" where it was chosen."""
    rows = params_of(form)
    state = merge_state(form, ("params",))
    for i, c in enumerate(state.conflicts if state else []):
        if form.get(f"pick{i}") == "mine":
            rows = choose_mine_params(rows, c)
    return rows


def _shown(values: tuple[str, ...]) -> str:
    return ", ".join(values) if values else "(none)"


def merge_view(state: MergeState, form: Mapping[str, str] | None = None) -> dict[str, Any]:
    """What the merged form shows: the choices, each with base, theirs and mine
    (and the one ``form`` made, when shown again)."""
    form = form or {}
    choices = []
    for i, c in enumerate(state.conflicts):
        text = c.item == ("text",)
        choices.append(
            {
                "i": i,
                "label": c.label,
                "text": text,
                "base": "" if text else _shown(c.base),
                "theirs": "" if text else _shown(c.theirs),
                "mine": "" if text else _shown(c.mine),
                "diff": diff_lines(c.theirs[0], c.mine[0], "theirs", "yours") if text else [],
                "picked": form.get(f"pick{i}", ""),
            }
        )
    return {
        "table": state.table,
        "theirs": state.theirs,
        "mine": state.mine,
        "choices": choices,
        "data": state.dump(),
    }
