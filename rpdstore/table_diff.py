"""Differences between two versions of an opaque table, row by row and cell by cell.

A table (a device table ``<robot>:RPD_logical_devices`` above all) is fields and
records; a diff of two versions says which fields were added or removed and
which records were added, removed or changed, and in a changed record which
cells.  Records are matched by their ``id`` field (any case) when both versions
have one whose values are unique, as a device table's are; otherwise by
content (``difflib``), a run of replaced records paired record for record.
Fields are matched by name, or by position when a version repeats a name.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

RowKind = Literal["added", "removed", "changed"]
Cell = str | None  # None: the record has no such field


@dataclass(frozen=True, slots=True)
class Row:
    """One record added, removed or changed; cells in :attr:`TableDiff.fields` order."""

    kind: RowKind
    label: str  # "id 6", or "row 3" (its place, 1-based) in a table without ids
    before: tuple[Cell, ...]  # all None for an added record
    after: tuple[Cell, ...]  # all None for a removed record

    @property
    def changed(self) -> tuple[bool, ...]:
        """Per field, whether this record's cell differs."""
        return tuple(a != b for a, b in zip(self.before, self.after, strict=True))

    @property
    def cells(self) -> tuple[tuple[Cell, Cell, bool], ...]:
        """Per field: before, after, and whether they differ."""
        return tuple(zip(self.before, self.after, self.changed, strict=True))


@dataclass(frozen=True, slots=True)
class TableDiff:
    fields: tuple[str, ...]  # the fields after, then those removed
    added_fields: tuple[str, ...]
    removed_fields: tuple[str, ...]
    rows: tuple[Row, ...]
    unchanged: int  # records the same on both sides

    @property
    def equal(self) -> bool:
        return not self.rows and not self.added_fields and not self.removed_fields

    def summary(self) -> str:
        """``1 record added, 2 changed, 5 unchanged``."""
        counts = {k: sum(r.kind == k for r in self.rows) for k in ("added", "removed", "changed")}
        parts = [f"{n} {k}" for k, n in counts.items() if n]
        parts.append(f"{self.unchanged} unchanged")
        n = len(self.rows) + self.unchanged
        return f"{n} record{'' if n == 1 else 's'}: " + ", ".join(parts)

    def lines(self, indent: str = "") -> list[str]:
        """One line per field added or removed and per record, for ``rpdstore show``."""
        out = [f"{indent}+ field {f!r}" for f in self.added_fields]
        out += [f"{indent}- field {f!r}" for f in self.removed_fields]
        mark = {"added": "+", "removed": "-", "changed": "~"}
        for r in self.rows:
            if r.kind == "changed":
                cells = [
                    f"{f} {a!r} -> {b!r}"
                    for f, a, b, c in zip(self.fields, r.before, r.after, r.changed, strict=True)
                    if c
                ]
            else:
                values = r.after if r.kind == "added" else r.before
                pairs = zip(self.fields, values, strict=True)
                cells = [f"{f}={v!r}" for f, v in pairs if v is not None]
            out.append(f"{indent}{mark[r.kind]} {r.label}: {', '.join(cells)}")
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
        added = tuple(f for f in a_fields if f not in b_fields and before is not None)
        removed = tuple(f for f in b_fields if f not in a_fields and after is not None)
        b_rows = [_by_name(fields, b_fields, r) for r in b_recs]
        a_rows = [_by_name(fields, a_fields, r) for r in a_recs]
    else:  # a repeated field name: columns by position
        wide = a_fields if len(a_fields) >= len(b_fields) else b_fields
        fields = [a_fields[i] if i < len(a_fields) else b_fields[i] for i in range(len(wide))]
        added = tuple(a_fields[len(b_fields) :]) if before is not None else ()
        removed = tuple(b_fields[len(a_fields) :]) if after is not None else ()
        b_rows = [_by_place(len(fields), len(b_fields), r) for r in b_recs]
        a_rows = [_by_place(len(fields), len(a_fields), r) for r in a_recs]
    key = _key(fields, b_fields, a_fields, b_rows, a_rows)
    rows, unchanged = (
        _match_by_key(key, b_rows, a_rows) if key is not None else _match_by_content(b_rows, a_rows)
    )
    return TableDiff(tuple(fields), added, removed, tuple(rows), unchanged)


def _by_name(fields: Sequence[str], own: Sequence[str], record: Sequence[str]) -> tuple[Cell, ...]:
    cells = dict(zip(own, record, strict=False))
    return tuple(cells.get(f) for f in fields)


def _by_place(width: int, own: int, record: Sequence[str]) -> tuple[Cell, ...]:
    return tuple(record[i] if i < own and i < len(record) else None for i in range(width))


def _key(
    fields: Sequence[str],
    b_fields: Sequence[str],
    a_fields: Sequence[str],
    b_rows: Sequence[tuple[Cell, ...]],
    a_rows: Sequence[tuple[Cell, ...]],
) -> int | None:
    """The column of the ``id`` field both sides key their records by, if any."""
    for i, f in enumerate(fields):
        if f.lower() != "id" or (b_rows and f not in b_fields) or (a_rows and f not in a_fields):
            continue
        for rows in (b_rows, a_rows):
            ids = [r[i] for r in rows]
            if None in ids or len(set(ids)) != len(ids):
                return None
        return i
    return None


def _match_by_key(
    key: int, b_rows: Sequence[tuple[Cell, ...]], a_rows: Sequence[tuple[Cell, ...]]
) -> tuple[list[Row], int]:
    width = len(a_rows[0]) if a_rows else len(b_rows[0]) if b_rows else 0
    absent: tuple[Cell, ...] = (None,) * width
    old = {r[key]: r for r in b_rows}
    new = {r[key]: r for r in a_rows}
    rows: list[Row] = []
    unchanged = 0
    # In the order after, each removed record where it stood before.
    order = list(new)
    for i, k in enumerate(old):
        if k not in new:
            order.insert(min(i, len(order)), k)
    for k in order:
        label = f"id {k}"
        if k not in old:
            rows.append(Row("added", label, absent, new[k]))
        elif k not in new:
            rows.append(Row("removed", label, old[k], absent))
        elif old[k] != new[k]:
            rows.append(Row("changed", label, old[k], new[k]))
        else:
            unchanged += 1
    return rows, unchanged


def _match_by_content(
    b_rows: Sequence[tuple[Cell, ...]], a_rows: Sequence[tuple[Cell, ...]]
) -> tuple[list[Row], int]:
    width = len(a_rows[0]) if a_rows else len(b_rows[0]) if b_rows else 0
    absent: tuple[Cell, ...] = (None,) * width
    rows: list[Row] = []
    unchanged = 0
    matcher = difflib.SequenceMatcher(None, b_rows, a_rows, autojunk=False)
    for op, i1, i2, j1, j2 in matcher.get_opcodes():
        if op == "equal":
            unchanged += i2 - i1
            continue
        pairs = min(i2 - i1, j2 - j1) if op == "replace" else 0
        for n in range(pairs):
            rows.append(Row("changed", f"row {j1 + n + 1}", b_rows[i1 + n], a_rows[j1 + n]))
        for n in range(i1 + pairs, i2):
            rows.append(Row("removed", f"row {n + 1}", b_rows[n], absent))
        for n in range(j1 + pairs, j2):
            rows.append(Row("added", f"row {n + 1}", absent, a_rows[n]))
    return rows, unchanged
