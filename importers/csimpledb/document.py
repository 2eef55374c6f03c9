"""The generic content of an MRPT ``CSimpleDatabase``: ordered tables of strings.

Values are Python ``str``.  Bytes that are not valid UTF-8 are carried as lone
surrogates (``\\udcXX``, Python's ``surrogateescape``), so a document maps one to
one onto the raw bytes MRPT holds and back: :func:`to_bytes` / :func:`from_bytes`.
This module knows nothing about robots.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

_SURROGATE = re.compile("[\udc80-\udcff]")


def to_bytes(s: str) -> bytes:
    """The raw bytes MRPT would hold for ``s``."""
    return s.encode("utf-8", "surrogateescape")


def from_bytes(b: bytes) -> str:
    """The document string for raw bytes ``b`` (lossless, see module doc)."""
    return b.decode("utf-8", "surrogateescape")


def has_surrogates(s: str) -> bool:
    """Whether ``s`` carries bytes that are not valid UTF-8."""
    return _SURROGATE.search(s) is not None


def map_order_key(name: str) -> bytes:
    """MRPT keeps tables in a ``std::map<std::string,…>``: bytewise unsigned order."""
    return to_bytes(name)


class LegacyTable(NamedTuple):
    """One table: field names as spelled, and records of exactly ``len(fields)`` values.

    A named tuple rather than a frozen dataclass: a big file has 10^5-10^6 tables
    and tuple construction is several times cheaper.
    """

    name: str
    fields: tuple[str, ...]
    records: tuple[tuple[str, ...], ...]


@dataclass(frozen=True, slots=True)
class LegacyDocument:
    """Tables in MRPT's map order, names unique (build with :meth:`from_tables`).

    ``utf8`` promises that no string holds a non-UTF-8 byte (a surrogate); readers
    that know it (lxml only yields valid UTF-8) set it so the mapping can skip
    checking every value.  It takes no part in equality.
    """

    tables: tuple[LegacyTable, ...] = ()
    utf8: bool = field(default=False, compare=False)

    @classmethod
    def from_tables(cls, tables: Iterable[LegacyTable], *, utf8: bool = False) -> LegacyDocument:
        """Store ``tables`` the way MRPT's map does: the last of a name wins, map order."""
        by_name: dict[str, LegacyTable] = {}
        for t in tables:
            by_name[t.name] = t
        names = list(by_name)
        if _SURROGATE.search("".join(names)):
            names.sort(key=map_order_key)
        else:
            names.sort()  # without surrogates, code point order is UTF-8 byte order
        return cls(tuple(by_name[n] for n in names), utf8)

    def table(self, name: str) -> LegacyTable | None:
        for t in self.tables:
            if t.name == name:
                return t
        return None

    # -- the vectors' JSON shape -------------------------------------------------

    def to_json_obj(self) -> dict[str, dict[str, Any]]:
        return {
            t.name: {"fields": list(t.fields), "records": [list(r) for r in t.records]}
            for t in self.tables
        }

    @classmethod
    def from_json_obj(cls, obj: Mapping[str, Mapping[str, Sequence[Any]]]) -> LegacyDocument:
        return cls.from_tables(
            LegacyTable(
                name,
                tuple(t["fields"]),
                tuple(tuple(r) for r in t["records"]),
            )
            for name, t in obj.items()
        )

    def to_json(self) -> str:
        """The layout of the vectors' ``NAME.json``: byte-identical for the same content."""
        return dump_json(self.to_json_obj())


def _q(s: str) -> str:
    # json.dumps(ensure_ascii=False) copies lone surrogates raw; the vectors write
    # them as \udcXX escapes so the JSON stays valid UTF-8.
    return _SURROGATE.sub(lambda m: f"\\u{ord(m.group()):04x}", json.dumps(s, ensure_ascii=False))


def _row(values: Iterable[str]) -> str:
    return "[" + ", ".join(_q(v) for v in values) + "]"


def dump_json(obj: Mapping[str, Mapping[str, Sequence[Any]]]) -> str:
    """Format ``{table: {"fields": [...], "records": [[...]]}}`` like the vectors do."""
    if not obj:
        return "{}\n"
    parts = []
    for name, t in obj.items():
        records = t["records"]
        rows = ",\n".join("   " + _row(r) for r in records)
        recs = f"[\n{rows}\n  ]" if records else "[]"
        parts.append(f' {_q(name)}: {{\n  "fields": {_row(t["fields"])},\n  "records": {recs}\n }}')
    return "{\n" + ",\n".join(parts) + "\n}\n"
