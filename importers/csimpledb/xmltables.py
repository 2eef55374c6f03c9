"""The tokenizer's tables, read as each one ends instead of kept as a tree.

A full :class:`~.xmlparser.Node` tree costs about fifteen times the file, so a
72 MB fleet that must take the tokenizer (a CR byte is enough) needed 1.1 GB.
What ``reader._read_mrpt`` reads from it is small: per ``<table>`` of the root
element, its ``name`` attribute, the names of its first ``<fields>`` child's
children, and per ``<record>`` the first text of the first child of each name.

:class:`Compactor` hooks into the parse: a ``<record>`` of a candidate table
becomes two tuples (its children's names, lowered, first of each name; and their
first texts) when it ends, and a candidate table becomes a :class:`CompactTable`
when it ends; both leave their parent's ``children`` (nothing else in the tree
reads them).  The root is only decided after the parse (``parse_file``), so a
candidate ``CSimpleDatabase-MRPT-Object`` is any child of the document or of its
first child that has that name; the other tables are left as they are.  Records
are not expanded to one cell per field here: that waits for the record and cell
limits, which the reader checks first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .xmlparser import Node, c_str

MAIN = b"csimpledatabase-mrpt-object"


def named(name: bytes | None, want: bytes) -> bool:
    """``c_str(name).lower() == want`` without copying a long name."""
    if name is None:
        return False
    n = len(want)
    return name[:n].lower() == want and (len(name) == n or name[n] == 0)


@dataclass(eq=False, slots=True)
class CompactTable:
    """What the reader reads of one ``<table>``: raw bytes, as the tree holds them."""

    pos: int  # the table's start, for the line of an error
    has_name: bool
    raw_name: bytes | None  # the name attribute's value (None: none, or unvalued)
    fields: tuple[bytes, ...] | None  # c_str'd names of <fields>' children; None: no <fields>
    # Per record: the lowered names of its children (first of each name) and
    # their first texts, in the same order.
    keys: list[tuple[bytes, ...]] = field(default_factory=list)
    texts: list[tuple[bytes | None, ...]] = field(default_factory=list)


class _Building:
    """Node.compact of a candidate table while it is parsed."""

    __slots__ = ("keys", "texts")

    def __init__(self) -> None:
        self.keys: list[tuple[bytes, ...]] = []
        self.texts: list[tuple[bytes | None, ...]] = []


class Compactor:
    """The parser's hooks: ``start`` as an element is created, ``end`` once it is parsed."""

    def __init__(self) -> None:
        # Shared key tuples and names: the records of a file mostly repeat them.
        self._shapes: dict[tuple[bytes, ...], tuple[bytes, ...]] = {}
        self._names: dict[bytes, bytes] = {}

    def start(self, parent: Node, new: Node) -> bool:
        """Mark ``new`` by its role; True when it is a record to compact when it ends."""
        role = parent.compact
        if isinstance(role, _Building):
            return named(new.name, b"record")
        if role is not None and named(new.name, b"table"):
            new.compact = _Building()
            return False
        up = parent.parent
        if (up is None or (up.parent is None and up.children[0] is parent)) and named(
            new.name, MAIN
        ):
            new.compact = []  # a candidate root: its CompactTables, in file order
        return False

    def end(self, parent: Node, new: Node, record: bool) -> None:
        if record:
            building = parent.compact
            assert isinstance(building, _Building) and parent.children[-1] is new
            parent.children.pop()
            names = self._names
            seen: set[bytes] = set()
            keys: list[bytes] = []
            texts: list[bytes | None] = []
            for c in new.children:
                k = c_str(c.name or b"").lower()
                if k in seen:
                    continue
                seen.add(k)
                keys.append(names.setdefault(k, k))
                texts.append(c.first_text())
            shape = tuple(keys)
            building.keys.append(self._shapes.setdefault(shape, shape))
            building.texts.append(tuple(texts))
            new.children.clear()  # drop the cells now, not at the next cycle collection
            return
        building = new.compact
        if not isinstance(building, _Building):
            return
        tables = parent.compact
        assert isinstance(tables, list) and parent.children[-1] is new
        parent.children.pop()
        has_name, raw_name = new.attribute(b"name")
        fields_el = new.child(b"fields")
        fields = None
        if fields_el is not None:
            fields = tuple(c_str(c.name or b"") for c in fields_el.children)
            fields = self._shapes.setdefault(fields, fields)
        tables.append(
            CompactTable(new.pos, has_name, raw_name, fields, building.keys, building.texts)
        )
        new.compact = None
        new.children.clear()


def tables_of(main: Node) -> list[CompactTable] | None:
    """The compacted tables of ``main`` (None: it was not compacted)."""
    tables = main.compact
    if isinstance(tables, list):
        return tables
    return None
