"""Differences between two versions of an opaque table, row by row and cell by cell.

A table (a device table ``<robot>:RPD_logical_devices`` above all) is fields and
records; a diff of two versions says which fields were added or removed and
which records were added, removed or changed, and in a changed record which
cells.  Records are matched by their ``id`` field (any case) when both versions
have one whose values are unique, as a device table's are; otherwise by
content (``difflib``), a run of replaced records paired record for record.
Fields are matched by name, or by position when a version repeats a name.  A
record is changed when a field both versions have differs; a field added or
removed shows in every record (its cells are the new or the lost values).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

#: "same": a record whose common fields are equal, listed when fields came or went.
RowKind = Literal["added", "removed", "changed", "same"]
Cell = str | None  # None: the record has no such field
Record = tuple[Cell, ...]
_MARK = {"added": "+", "removed": "-", "changed": "~"}


@dataclass(frozen=True, slots=True)
class Row:
    """One record; cells in :attr:`TableDiff.fields` order."""

    kind: RowKind
    label: str  # "id 6", or "row 3" (its place, 1-based) in a table without ids
    before: Record  # all None for an added record
    after: Record  # all None for a removed record
    changed: tuple[bool, ...]  # per field: a field of both versions whose value changed

    @property
    def cells(self) -> tuple[tuple[Cell, Cell, bool], ...]:
        """Per field: before, after, and whether it changed."""
        return tuple(zip(self.before, self.after, self.changed, strict=True))


@dataclass(frozen=True, slots=True)
class TableDiff:
    fields: tuple[str, ...]  # the fields after, then those removed
    added_fields: tuple[str, ...]
    removed_fields: tuple[str, ...]
    rows: tuple[Row, ...]  # what changed (every record, when fields came or went)
    unchanged: int  # records whose common fields are equal ("same" rows included)

    @property
    def field_kinds(self) -> tuple[str, ...]:
        """Per field: "add" (added), "del" (removed) or "" (in both versions)."""
        return tuple(
            "add" if f in self.added_fields else "del" if f in self.removed_fields else ""
            for f in self.fields
        )

    def count(self, kind: RowKind) -> int:
        return sum(r.kind == kind for r in self.rows)

    @property
    def equal(self) -> bool:
        moved = self.added_fields or self.removed_fields
        return not moved and all(r.kind == "same" for r in self.rows)

    def summary(self) -> str:
        """``8 records: 1 added, 1 removed, 2 changed, 5 unchanged`` (records after)."""
        kinds: tuple[RowKind, ...] = ("added", "removed", "changed")
        parts = [f"{self.count(k)} {k}" for k in kinds if self.count(k)]
        n = self.count("added") + self.count("changed") + self.unchanged
        return f"{n} record{'' if n == 1 else 's'}: " + ", ".join(
            [*parts, f"{self.unchanged} unchanged"]
        )

    def lines(self, indent: str = "") -> list[str]:
        """``rpdstore show``'s lines: each field added or removed with its values, and
        each record added, removed or changed."""
        out: list[str] = []
        for sign, names, after in (
            ("+", self.added_fields, True),
            ("-", self.removed_fields, False),
        ):
            for name in names:
                i = self.fields.index(name)
                kept = [r for r in self.rows if r.kind in ("same", "changed")]
                values = [f"{r.label} {(r.after if after else r.before)[i]!r}" for r in kept]
                tail = f": {', '.join(values)}" if values else ""
                out.append(f"{indent}{sign} field {name!r}{tail}")
        for r in self.rows:
            if r.kind == "same":
                continue
            if r.kind == "changed":
                cells = [
                    f"{f} {a!r} -> {b!r}"
                    for f, (a, b, c) in zip(self.fields, r.cells, strict=True)
                    if c
                ]
            else:
                record = r.after if r.kind == "added" else r.before
                cells = [
                    f"{f}={v!r}" for f, v in zip(self.fields, record, strict=True) if v is not None
                ]
            out.append(f"{indent}{_MARK[r.kind]} {r.label}: {', '.join(cells)}")
        return out


def _columns(value: Any) -> tuple[list[str], list[list[str]]]:
    if value is None:
        return [], []
    return [str(f) for f in value["fields"]], [[str(c) for c in r] for r in value["records"]]


def table_diff(before: Any, after: Any) -> TableDiff:
    """The diff of two versions of a table, each ``{"fields": [...], "records": [[...]]}``
    (as ``rpdstore.diff`` holds tables) or None (no such table)."""
    b_fields, b_recs = _columns(before)
    a_fields, a_recs = _columns(after)
    if len(set(b_fields)) == len(b_fields) and len(set(a_fields)) == len(a_fields):
        fields = [*a_fields, *(f for f in b_fields if f not in a_fields)]
        b_has = [f in b_fields for f in fields]
        a_has = [f in a_fields for f in fields]
        b_rows = [_by_name(fields, b_fields, r) for r in b_recs]
        a_rows = [_by_name(fields, a_fields, r) for r in a_recs]
    else:  # a repeated field name: columns by position
        width = max(len(a_fields), len(b_fields))
        fields = [a_fields[i] if i < len(a_fields) else b_fields[i] for i in range(width)]
        b_has = [i < len(b_fields) for i in range(width)]
        a_has = [i < len(a_fields) for i in range(width)]
        b_rows = [_by_place(width, len(b_fields), r) for r in b_recs]
        a_rows = [_by_place(width, len(a_fields), r) for r in a_recs]
    both = [b and a for b, a in zip(b_has, a_has, strict=True)]
    # A whole table added or removed has no fields "added": its records are.
    sides = list(zip(fields, b_has, a_has, strict=True))
    added = tuple(f for f, b, a in sides if a and not b and before is not None)
    removed = tuple(f for f, b, a in sides if b and not a and after is not None)
    key = _key(fields, both, b_rows, a_rows)
    pairs = _by_key(key, b_rows, a_rows) if key is not None else _by_content(both, b_rows, a_rows)
    show_all = bool(added or removed)
    width = len(fields)
    absent: Record = (None,) * width
    rows: list[Row] = []
    unchanged = 0
    for label, old, new in pairs:
        if old is None:
            rows.append(Row("added", label, absent, new or absent, (False,) * width))
            continue
        if new is None:
            rows.append(Row("removed", label, old, absent, (False,) * width))
            continue
        changed = tuple(c and x != y for c, x, y in zip(both, old, new, strict=True))
        if any(changed):
            rows.append(Row("changed", label, old, new, changed))
        else:
            unchanged += 1
            if show_all:
                rows.append(Row("same", label, old, new, changed))
    return TableDiff(tuple(fields), added, removed, tuple(rows), unchanged)


def _by_name(fields: Sequence[str], own: Sequence[str], record: Sequence[str]) -> Record:
    cells = dict(zip(own, record, strict=False))
    return tuple(cells.get(f) for f in fields)


def _by_place(width: int, own: int, record: Sequence[str]) -> Record:
    return tuple(record[i] if i < own and i < len(record) else None for i in range(width))


def _key(
    fields: Sequence[str], both: Sequence[bool], b_rows: Sequence[Record], a_rows: Sequence[Record]
) -> int | None:
    """The column of an ``id`` field that keys the records on both sides, if any."""
    for i, f in enumerate(fields):
        whole = not b_rows or not a_rows  # a table added or removed
        if f.lower() != "id" or not (both[i] or whole):
            continue
        for rows in (b_rows, a_rows):
            ids = [r[i] for r in rows]
            if None in ids or len(set(ids)) != len(ids):
                return None
        return i
    return None


Pair = tuple[str, Record | None, Record | None]  # label, before, after


def _by_key(key: int, b_rows: Sequence[Record], a_rows: Sequence[Record]) -> list[Pair]:
    old = {r[key]: r for r in b_rows}
    new = {r[key]: r for r in a_rows}
    # In the order after, each removed record after the one it followed before.
    order = list(new)
    for i, k in enumerate(old):
        if k not in new:
            order.insert(min(i, len(order)), k)
    return [(f"id {k}", old.get(k), new.get(k)) for k in order]


def _by_content(
    both: Sequence[bool], b_rows: Sequence[Record], a_rows: Sequence[Record]
) -> list[Pair]:
    def common(r: Record) -> Record:
        return tuple(v for v, c in zip(r, both, strict=True) if c)

    matcher = difflib.SequenceMatcher(
        None, [common(r) for r in b_rows], [common(r) for r in a_rows], autojunk=False
    )
    out: list[Pair] = []
    for op, i1, i2, j1, j2 in matcher.get_opcodes():
        if op == "equal":
            out += [(f"row {j1 + n + 1}", b_rows[i1 + n], a_rows[j1 + n]) for n in range(i2 - i1)]
            continue
        paired = min(i2 - i1, j2 - j1) if op == "replace" else 0
        out += [(f"row {j1 + n + 1}", b_rows[i1 + n], a_rows[j1 + n]) for n in range(paired)]
        out += [(f"row {n + 1}", b_rows[n], None) for n in range(i1 + paired, i2)]
        out += [(f"row {n + 1}", None, a_rows[n]) for n in range(j1 + paired, j2)]
    return out
