"""Three-way merge inside one table: a settings text key by key, parameters by name.

``rpdstore.merge`` merges whole robots item by item (a settings table is one
item); the editor needs one level finer, because two people editing one module
usually edit different keys.  Given the text a form was drawn from (base), the
text stored now (theirs) and the form's text (mine):

* a key changed on one side only takes that side's value, changed the same way
  on both that value, changed differently it is a :class:`FieldConflict`;
  a key is a (section, key) pair compared as MRPT compares them (``ini.fold``);
* the merged text is a line merge of the three texts when that merges cleanly
  and reads back as the key merge says (it keeps comments and layout from both);
  otherwise it is theirs with my key changes set on it (``set_ini_value``).
  When my edit was more than key changes (comments, order: what replaying my key
  changes on the base does not give back, blank lines aside), that part cannot
  be merged and is one conflict on the whole text;
* parameters merge by name, the values of all records of a name together, as
  ``rpdstore.merge`` does.

In the merged value a conflicting key or parameter has *their* value: saving it
as it is never undoes their change; :func:`choose_mine` puts mine back.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from rpdstore import ini
from rpdstore.errors import EditError
from rpdstore.ini_edit import set_ini_value
from rpdstore.merge import _value

T = TypeVar("T")
#: ("key", section, key), ("param", name) or ("text",): the whole text.
Item = tuple[str, ...]
#: A side's value of an item: () when that side does not have it; a key one value;
#: a parameter the values of all its records; the text itself.
Values = tuple[str, ...]
Rows = list[tuple[str, str]]


@dataclass(frozen=True, slots=True)
class FieldConflict:
    """One item both sides changed, differently."""

    item: Item
    label: str
    base: Values
    theirs: Values
    mine: Values


@dataclass(frozen=True, slots=True)
class Merged(Generic[T]):
    """The merged value (their value where they conflict) and what went into it."""

    value: T
    theirs: list[str] = field(default_factory=list)  # labels of their changes kept
    mine: list[str] = field(default_factory=list)  # labels of my changes applied
    conflicts: list[FieldConflict] = field(default_factory=list)


# -- settings texts --------------------------------------------------------------------

Slot = tuple[str, str]  # (folded section, folded key)
_LINE_END = re.compile(r"(\r\n|\r|\n)")  # the line ends MRPT knows (rpdstore.ini)


def _keys(text: str) -> dict[Slot, ini.Entry]:
    return {(ini.fold(e.section), ini.fold(e.key)): e for e in ini.entries(text)}


def key_label(section: str, key: str) -> str:
    return f"[{section}] {key}" if section else key


def merge_settings(base: str, theirs: str, mine: str) -> Merged[str]:
    """Merge my edit of a settings text (from ``base``) with theirs, key by key."""
    b, t, m = _keys(base), _keys(theirs), _keys(mine)
    slots = list(dict.fromkeys([*m, *t, *b]))
    entry = {s: m.get(s) or t.get(s) or b[s] for s in slots}  # a spelling of each slot

    def val(side: dict[Slot, ini.Entry], s: Slot) -> str | None:
        return side[s].value if s in side else None

    if mine in (base, theirs):
        return Merged(theirs)
    mine_ch = {s: val(m, s) for s in slots if val(m, s) != val(b, s)}
    if theirs == base:
        return Merged(mine, mine=[_label(entry[s]) for s in mine_ch])
    theirs_ch = {s: val(t, s) for s in slots if val(t, s) != val(b, s)}
    clash = [s for s in mine_ch if s in theirs_ch and mine_ch[s] != theirs_ch[s]]
    want = {s: mine_ch[s] if s in mine_ch else val(t, s) for s in slots}
    lines = merge_lines(base, mine, theirs)
    text_conflict = False
    if lines is not None and not clash and all(val(_keys(lines), s) == want[s] for s in slots):
        text = lines
    else:
        text = theirs
        for s, value in mine_ch.items():
            if s in theirs_ch:  # theirs kept where we clash; the same change is there
                continue
            try:
                text = _put(text, entry[s], value)
            except EditError:
                clash.append(s)
        text_conflict = not _replays(base, mine_ch, entry, mine)
    conflicts = [
        FieldConflict(
            ("key", entry[s].section, entry[s].key),
            _label(entry[s]),
            _one(val(b, s)),
            _one(val(t, s)),
            _one(mine_ch[s]),
        )
        for s in clash
    ]
    if text_conflict:
        conflicts.append(
            FieldConflict(("text",), "the rest of the text", (base,), (theirs,), (mine,))
        )
    return Merged(
        text,
        theirs=[_label(entry[s]) for s in theirs_ch if s not in clash],
        mine=[_label(entry[s]) for s in mine_ch if s not in clash and s not in theirs_ch],
        conflicts=conflicts,
    )


def _label(e: ini.Entry) -> str:
    return key_label(e.section, e.key)


def _one(value: str | None) -> Values:
    return () if value is None else (value,)


def _put(text: str, e: ini.Entry, value: str | None) -> str:
    """``text`` with key ``e`` set to ``value`` (None: removed)."""
    if value is not None:
        return set_ini_value(text, e.section, e.key, value)
    return drop_key(text, e.section, e.key)


def drop_key(text: str, section: str, key: str) -> str:
    """``text`` without the lines that set ``key`` in ``section``, every other key
    read as before (else EditError: a line joined to another by a backslash)."""
    slot = (ini.fold(section), ini.fold(key))
    others = [(s, e.value) for s, e in _keys(text).items() if s != slot]
    edited = text
    while slot in (found := _keys(edited)):
        parts = _LINE_END.split(edited)  # line, end, line, end, ..., line
        i = 2 * (found[slot].line - 1)
        if i >= len(parts) or parts[i].endswith("\\"):
            raise EditError(f"cannot remove {key_label(section, key)!r}: it spans lines")
        del parts[i : i + 2]
        edited = "".join(parts)
    if [(s, e.value) for s, e in _keys(edited).items()] != others:
        raise EditError(f"cannot remove {key_label(section, key)!r} on its own line")
    return edited


def _replays(
    base: str, changes: dict[Slot, str | None], entry: dict[Slot, ini.Entry], mine: str
) -> bool:
    """Whether my key changes, set on the base, give my text back (blank lines and
    trailing blanks aside: MRPT reads neither)."""
    text = base
    try:
        for s, value in changes.items():
            text = _put(text, entry[s], value)
    except EditError:
        return False
    return _significant(text) == _significant(mine)


def _significant(text: str) -> list[str]:
    return [x.rstrip(" \t") for x in _LINE_END.split(text)[::2] if x.strip(" \t")]


def merge_lines(base: str, mine: str, theirs: str) -> str | None:
    """The three texts merged line by line (None: both changed the same lines).

    The classic diff3 walk (as bzr's merge3): regions that neither side changed
    are kept; between them a side's lines are taken where the other side left
    the base's; the same change on both sides is taken once.
    """
    b, m, t = _ended(base), _ended(mine), _ended(theirs)
    out: list[str] = []
    iz = im = it = 0
    for zs, ze, ms, me, ts, te in _sync_regions(b, m, t):
        base_chunk, mine_chunk, their_chunk = b[iz:zs], m[im:ms], t[it:ts]
        if mine_chunk == their_chunk or base_chunk == their_chunk:
            out += mine_chunk
        elif base_chunk == mine_chunk:
            out += their_chunk
        else:
            return None
        out += b[zs:ze]
        iz, im, it = ze, me, te
    return "".join(out)


def _ended(text: str) -> list[str]:
    parts = _LINE_END.split(text)
    out = [parts[i] + parts[i + 1] for i in range(0, len(parts) - 1, 2)]
    return [*out, parts[-1]] if parts[-1] else out


def _sync_regions(
    b: Sequence[str], m: Sequence[str], t: Sequence[str]
) -> list[tuple[int, int, int, int, int, int]]:
    """Base ranges both sides kept, with where they are in each side; then the ends."""
    mm = difflib.SequenceMatcher(None, b, m, autojunk=False).get_matching_blocks()
    tm = difflib.SequenceMatcher(None, b, t, autojunk=False).get_matching_blocks()
    out = []
    i = j = 0
    while i < len(mm) and j < len(tm):
        mb, mo, ml = mm[i]
        tb, to, tl = tm[j]
        start, end = max(mb, tb), min(mb + ml, tb + tl)
        if start < end:
            ms, ts = mo + start - mb, to + start - tb
            out.append((start, end, ms, ms + end - start, ts, ts + end - start))
        if mb + ml < tb + tl:
            i += 1
        else:
            j += 1
    out.append((len(b), len(b), len(m), len(m), len(t), len(t)))
    return out


def choose_mine_text(text: str, conflict: FieldConflict) -> str:
    """``text`` with my side of a settings conflict."""
    if conflict.item[0] == "text":
        return conflict.mine[0]
    _kind, section, key = conflict.item
    e = ini.Entry(0, section, key, "", None)
    return _put(text, e, conflict.mine[0] if conflict.mine else None)


# -- parameters ------------------------------------------------------------------------


def _grouped(rows: Rows) -> dict[str, Values]:
    out: dict[str, list[str]] = {}
    for name, value in rows:
        out.setdefault(name, []).append(value)
    return {n: tuple(v) for n, v in out.items()}


def merge_params(base: Rows, theirs: Rows, mine: Rows) -> Merged[Rows]:
    """Merge my parameter rows (edited from ``base``) with theirs, name by name."""
    b, t, m = _grouped(base), _grouped(theirs), _grouped(mine)
    merged: dict[str, Values] = {}
    kept, applied, conflicts = [], [], []
    for name in dict.fromkeys([*m, *t, *b]):
        value, clash = _value(b.get(name), m.get(name), t.get(name))
        if clash:
            conflicts.append(
                FieldConflict(("param", name), name, b.get(name, ()), t.get(name, ()), m[name])
                if name in m
                else FieldConflict(("param", name), name, b.get(name, ()), t[name], ())
            )
            value = t.get(name)
        elif t.get(name) != b.get(name):
            kept.append(name)
        elif m.get(name) != b.get(name):
            applied.append(name)
        if value is not None:
            merged[name] = value
    return Merged(_rows(merged, mine, theirs), kept, applied, conflicts)


def _rows(merged: dict[str, Values], mine: Rows, theirs: Rows) -> Rows:
    """The merged rows in my order, names only they have after them (their order)."""
    left = {n: list(v) for n, v in merged.items()}
    out = []
    for name, _v in (*mine, *theirs):
        if left.get(name):
            out.append((name, left[name].pop(0)))
    return out


def choose_mine_params(rows: Rows, conflict: FieldConflict) -> Rows:
    """``rows`` with my values of a conflicting parameter (in place of its rows)."""
    name = conflict.item[1]
    out: Rows = []
    placed = False
    for n, v in rows:
        if n != name:
            out.append((n, v))
        elif not placed:
            out += [(name, x) for x in conflict.mine]
            placed = True
    return out if placed else out + [(name, x) for x in conflict.mine]
