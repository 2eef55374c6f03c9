"""Read CSimpleDatabase XML exactly as MRPT's ``loadFromXML`` does (FORMAT.md §3).

Two paths give the same answer:

* the fast path hands well-formed, plain UTF-8 files to lxml (built only in
  ``rpdstore.importers._xml``) and applies MRPT's rules on its tree: ASCII
  case-insensitive names, the first text run of the first matching element,
  trimming, comment joining, last duplicate table wins;
* everything lxml cannot read, or would read differently (NUL bytes, raw
  Latin-1, ``&#N;`` single-byte references, CR bytes, CDATA, DOCTYPE, ``<PRE>``,
  processing instructions, namespaces, tab or newline inside a table name, a
  missing declaration, any lxml error), goes to ``xmlparser``, our own port of
  MRPT's parsing rules, whose verdict is final.

Both paths count records and cells against the file's ``ReadLimits`` (a table
at a time) and refuse a value past ``max_value``.  A file with a text over
libxml2's default 10 MB limit is parsed by lxml once more with that limit
lifted (``huge``), levels counted so that it takes the same files as without.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from typing import IO

from lxml import etree

from rpdstore.errors import InputError

from .._xml import DEFAULT_DEPTH, safe_iterparse
from . import xmlparser, xmltables
from .document import LegacyDocument, LegacyTable, from_bytes
from .limits import Budget, ReadLimits, resolve

ROOT = "csimpledatabase-mrpt-object"
_BOM = b"\xef\xbb\xbf"
_WS = " \t\r\n"
#: What may follow ``<?xml`` in a declaration (XML 1.0 production 23: S).
_DECL_SPACE = (b" ", b"\t", b"\n", b"\r")
# Byte sequences that lxml reads differently from MRPT (see module doc), each
# behind a rarer "gate" to look for first: bytes.find of one byte is a memchr,
# while a pattern starting with the frequent '<' costs several times more.
_GATES: tuple[tuple[bytes, tuple[bytes, ...]], ...] = (
    (b"\x00", ()),
    (b"\r", ()),
    (b"&", (b"&#",)),
    (b"!", (b"<![CDATA[", b"<!DOCTYPE")),
    (b"?", (b"<?",)),
    (b"PRE>", (b"<PRE>",)),
    (b"xmlns", ()),
)


def _contains_blocker(data: bytes, start: int = 0) -> bool:
    for gate, patterns in _GATES:
        if data.find(gate, start) >= 0 and (
            not patterns or any(data.find(p, start) >= 0 for p in patterns)
        ):
            return True
    return False


_ASCII_LOWER = {c: c + 32 for c in range(ord("A"), ord("Z") + 1)}


#: Per distinct field list: (the fields, their lower-case keys, keys unique).
_Shapes = dict[tuple[str, ...], tuple[tuple[str, ...], list[str], bool]]


class FastPathUnavailable(Exception):
    """The lxml fast path cannot decide this file; the MRPT tokenizer must."""


class NeedsHugeTree(FastPathUnavailable):
    """lxml stopped at its default size limit for one text: try again with ``huge``."""


# libxml2's messages for a text, name or comment past its default limits.
_HUGE_ERRORS = ("try XML_PARSE_HUGE", "too long", "too big")
#: libxml2's default limit on one text: below it no value needs checking.
LXML_TEXT_LIMIT = 10_000_000


def _alower(s: str) -> str:
    # MRPT compares names with strcasecmp: ASCII letters only.
    return s.lower() if s.isascii() else s.translate(_ASCII_LOWER)


def read_xml(
    data: bytes,
    path: str | os.PathLike[str] | None = None,
    *,
    fast: bool = True,
    limits: ReadLimits | None = None,
) -> LegacyDocument:
    """What MRPT's ``loadFromXML`` reads from ``data``, or an :class:`InputError`.

    ``fast=False`` forces our own tokenizer (the tests run both paths).
    """
    lim = resolve(limits)
    lim.check_size(path, len(data))
    if fast:
        try:
            return _read_lxml(data, path, lim)
        except FastPathUnavailable:
            pass
    return _read_mrpt(data, path, lim)


# -- fast path ----------------------------------------------------------------------


def _blocked(body: bytes) -> bool:
    """Whether lxml must not read ``body`` (BOM stripped): see the module doc.

    The body must open with the XML declaration itself: ``<?xml`` and a space.
    A processing instruction whose name only starts so (``<?xmlver ...?>``) is
    read by lxml as any PI, by MRPT as a tag (a ``</`` in it is an error).
    """
    return body[:5] != b"<?xml" or body[5:6] not in _DECL_SPACE or _contains_blocker(body, 5)


class FastPathScan:
    """Decides, chunk by chunk, whether a file may take the lxml fast path.

    Lets a caller that streams the file anyway (for its checksum) avoid holding
    it in memory: the fast path then parses it incrementally.
    """

    # Bytes carried over between chunks so a pattern split across them is found.
    _KEEP = max(len(p) for gate, patterns in _GATES for p in (gate, *patterns)) - 1

    def __init__(self) -> None:
        self._head = b""
        self._tail = b""
        self._started = False
        self.blocked = False

    def feed(self, chunk: bytes) -> None:
        if not self._started:
            self._head += chunk
            if len(self._head) < 9 and chunk:  # BOM, <?xml and one more byte
                return
            self._started = True
            body = self._head[3:] if self._head.startswith(_BOM) else self._head
            self.blocked = _blocked(body)
            self._tail = body[-self._KEEP :]
            return
        if self.blocked:
            return
        window = self._tail + chunk
        self.blocked = _contains_blocker(window)
        self._tail = window[-self._KEEP :]

    @property
    def fast(self) -> bool:
        if not self._started:
            self.feed(b"")
        return not self.blocked


def read_xml_file(
    path: str | os.PathLike[str], scan: FastPathScan, *, limits: ReadLimits | None = None
) -> LegacyDocument:
    """Read a file like :func:`read_xml`, streaming it through lxml when ``scan`` allows."""
    lim = resolve(limits)
    if scan.fast:
        try:
            return _streamed(path, path, lim)
        except FastPathUnavailable:
            pass
    return _read_mrpt(_read_all(path), path, lim)


def _streamed(
    source: str | os.PathLike[str] | IO[bytes],
    path: str | os.PathLike[str] | None,
    limits: ReadLimits,
) -> LegacyDocument:
    """The document lxml streams from ``source``, with the default text limit or, if
    a text is past it, without (``FastPathUnavailable`` when the tokenizer must decide)."""
    try:
        tables = list(stream_tables(source, Budget(limits, path)))
    except NeedsHugeTree:
        if not isinstance(source, (str, os.PathLike)):
            source.seek(0)
        tables = list(stream_tables(source, Budget(limits, path), huge=True))
    return LegacyDocument.from_tables(tables, utf8=True)


def _read_all(path: str | os.PathLike[str]) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def stream_tables(
    source: str | os.PathLike[str] | IO[bytes],
    budget: Budget | None = None,
    *,
    huge: bool = False,
) -> Iterator[LegacyTable]:
    """The file's tables in file order, by MRPT's rules, parsed incrementally by lxml.

    Each table's elements are dropped once read, so memory stays near the size of
    the content rather than of an lxml tree (about ten times more).  Raises
    :class:`FastPathUnavailable`, possibly after yielding some tables, when the
    file needs the MRPT tokenizer (:class:`NeedsHugeTree` when it only needs
    ``huge``, which lifts libxml2's 10 MB limit on a text; levels past libxml2's
    default 256 then still go to the tokenizer); only call it when
    :class:`FastPathScan` allows.  Records and cells are counted on ``budget``
    (None: the limits in force).  Duplicate names are yielded as they come (the
    last one wins for MRPT).
    """
    shapes: _Shapes = {}
    if budget is None:
        where = None if not isinstance(source, (str, os.PathLike)) else source
        budget = Budget(resolve(None), where)
    check = huge or budget.limits.max_value < LXML_TEXT_LIMIT
    context = safe_iterparse(source, tag="table", huge=huge)
    depth = 0
    try:
        for event, t in context:
            if huge:
                if event == "start":
                    depth += 1
                    if depth > DEFAULT_DEPTH:
                        raise FastPathUnavailable  # as libxml2 without huge: the tokenizer decides
                    continue
                depth -= 1
                if t.tag != "table":
                    continue
            parent = t.getparent()
            if parent is None or parent.getparent() is not None:
                continue  # a <table> below the root level: not a table for MRPT
            table = _table(t, shapes, budget)
            if check:
                _check_values(table, budget)
            yield table
            t.clear()
            while (prev := t.getprevious()) is not None:
                ptag = prev.tag
                if isinstance(ptag, str) and ptag != "table" and _alower(ptag) == "table":
                    raise FastPathUnavailable  # a <TABLE> in other case: the general walk decides
                del parent[0]
        root = context.root
    except etree.XMLSyntaxError as e:
        message = str(e)
        if not huge and any(m in message for m in _HUGE_ERRORS):
            raise NeedsHugeTree from None
        raise FastPathUnavailable from None
    if root is None or not isinstance(root.tag, str) or _alower(root.tag) != ROOT:
        raise FastPathUnavailable
    for c in root.iterchildren(etree.Element):
        if c.tag != "table" and _alower(c.tag) == "table":
            raise FastPathUnavailable


def _read_lxml(
    data: bytes, path: str | os.PathLike[str] | None, limits: ReadLimits
) -> LegacyDocument:
    body = data[3:] if data.startswith(_BOM) else data
    # Without the declaration MRPT cannot find its root (FORMAT.md §3.1); let
    # the tokenizer give MRPT's verdict for that and for every other oddity.
    if _blocked(body):
        raise FastPathUnavailable
    # Streamed like a file (a whole tree would be ten times the bytes).
    return _streamed(io.BytesIO(data), path, limits)


def _check_values(table: LegacyTable, budget: Budget) -> None:
    """Refuse a name or value past ``max_value`` bytes (only needed when lxml did not)."""
    limit = budget.limits.max_value
    quarter = limit // 4  # a string of at most this many characters is within it
    for s in (table.name, *table.fields):
        if len(s) > quarter:
            budget.value(len(s.encode("utf-8", "surrogateescape")), table.name)
    for r in table.records:
        for v in r:
            if len(v) > quarter:
                budget.value(len(v.encode("utf-8", "surrogateescape")), table.name)


def _table(t: etree._Element, shapes: _Shapes, budget: Budget) -> LegacyTable:
    """One ``<table>`` element by MRPT's rules (FORMAT.md §3.2).

    Most records are "plain": their children are exactly the field elements, in
    order, each holding text only.  Such a record is read directly; any other
    goes through the general rules (first matching element, first text run).
    """
    attrib = t.attrib
    name = attrib.get("name") if len(attrib) == 1 else _attribute_ci(t, "name")
    if name is None:
        # MRPT parses the whole file before it looks at tables, so a parse error
        # later in the file wins over this one: let the tokenizer decide.
        raise FastPathUnavailable
    if " " in name:
        # lxml turns TAB/LF in attribute values into spaces; MRPT keeps them.
        raise FastPathUnavailable
    kids = list(t)
    fields_el = kids[0] if kids and kids[0].tag == "fields" else _child_ci(kids, "fields")
    if fields_el is None:
        raise FastPathUnavailable  # as for a missing name: the tokenizer gives MRPT's verdict
    field_list = [c.tag for c in fields_el.iterchildren(etree.Element)]
    key = tuple(field_list)
    shape = shapes.get(key)
    if shape is None:
        if any(f.startswith("{") for f in key):
            raise FastPathUnavailable  # lxml resolved a prefix such as xml: (MRPT keeps "xml:lang")
        keys = [_alower(f) for f in key]
        shape = shapes[key] = (key, keys, len(set(keys)) == len(keys))
    fields, keys, unique = shape
    empty = ("",) * len(keys)
    records = []
    for r in kids:
        rtag = r.tag
        if rtag != "record" and (not isinstance(rtag, str) or _alower(rtag) != "record"):
            continue
        if unique:
            cells = list(r)
            # Comments and PIs are children too, so the tag list also rules them out.
            if [c.tag for c in cells] == field_list and not any(len(c) for c in cells):
                records.append(tuple([(c.text or "").strip(_WS) for c in cells]))
                continue
        first: dict[str, etree._Element] = {}
        for c in r.iterchildren(etree.Element):
            first.setdefault(_alower(c.tag), c)
        record = tuple([_first_text(first.get(k)) for k in keys])
        records.append(empty if record == empty else record)  # <record/>s share one tuple
    budget.take(len(records), len(fields), name)
    return LegacyTable(name, fields, tuple(records))


def _attribute_ci(e: etree._Element, name: str) -> str | None:
    # Its keys are linear; items() and values() look every attribute up by name
    # again (quadratic: 40,000 attributes took 52 s).  One get() is one lookup.
    for k in e.attrib:
        if _alower(str(k)) == name:
            v = e.get(k)
            return None if v is None else str(v)
    return None


def _child_ci(kids: list[etree._Element], name: str) -> etree._Element | None:
    for c in kids:
        if isinstance(c.tag, str) and _alower(c.tag) == name:
            return c
    return None


def _first_text(e: etree._Element | None) -> str:
    """XMLParser's getText(): the first text run after trimming and comment joining."""
    if e is None:
        return ""
    if len(e) == 0:
        return e.text.strip(_WS) if e.text else ""
    # order: ("t", text) | ("c", None) for a comment | ("e", None) for an element
    order: list[list[str | None]] = []

    def add_text(s: str | None) -> None:
        s = s.strip(_WS) if s else ""
        if not s:
            return
        if len(order) >= 2 and order[-1][0] == "c" and order[-2][0] == "t":
            order.pop()  # text, comment, text -> one text (removeCommentsInMiddleOfText)
            order[-1][1] = str(order[-1][1]) + s
        else:
            order.append(["t", s])

    add_text(e.text)
    for c in e:
        order.append(["c" if isinstance(c, etree._Comment) else "e", None])
        add_text(c.tail)
    for kind, value in order:
        if kind == "t":
            return str(value)
    return ""


# -- MRPT tokenizer path --------------------------------------------------------------


def _read_mrpt(
    data: bytes, path: str | os.PathLike[str] | None, limits: ReadLimits
) -> LegacyDocument:
    try:
        top = xmlparser.parse_file(data)
    except xmlparser.ParseError as e:
        message = e.message.split(": ", 1)[-1]
        hint = ""
        if e.message == xmlparser.ERR_ENTITY:
            hint = (
                " (only &amp; &lt; &gt; &quot; &apos; and &#N; are known; write a bare & as &amp;)"
            )
        elif e.message == xmlparser.ERR_WIDE:
            hint = " (UTF-16/UTF-32 files are not supported by MRPT; save it as UTF-8)"
        where = f"column {e.column}: " if e.line else ""
        raise InputError(path, f"{where}{message}{hint}", line=e.line or None) from None
    main = top.child(b"CSimpleDatabase-MRPT-Object")
    if main is None:
        raise InputError(
            path,
            "no <CSimpleDatabase-MRPT-Object> element where MRPT looks for it "
            "(MRPT needs the <?xml ...?> declaration before the root element)",
        )
    compact = xmltables.tables_of(main)
    assert compact is not None  # the compactor marks every node the root can be
    budget = Budget(limits, path)
    max_value = limits.max_value
    decoded: dict[tuple[bytes, ...], tuple[str, ...]] = {}  # shared field tuples
    tables = []
    compact.reverse()
    while compact:
        t = compact.pop()  # dropped once read: its bytes go as its strings come
        if t.raw_name is None:
            raise _missing_name(path, _line(data, t.pos))
        raw = xmlparser.c_str(t.raw_name)
        budget.value(len(raw))
        name = from_bytes(raw)
        raw_fields = t.fields
        if raw_fields is None:
            raise _missing_fields(path, name, _line(data, t.pos))
        for f in raw_fields:
            budget.value(len(f), name)
        budget.take(len(t.texts), len(raw_fields), name)
        fields = decoded.get(raw_fields)
        if fields is None:
            fields = decoded[raw_fields] = tuple(from_bytes(f) for f in raw_fields)
        lowered = tuple(f.lower() for f in raw_fields)
        records = []
        empty = ("",) * len(raw_fields)
        for keys, texts in zip(t.keys, t.texts, strict=True):
            if keys != lowered:
                # Not exactly one child per field, in order: look each field up.
                first = dict(zip(keys, texts, strict=True))
                texts = tuple(first.get(f) for f in lowered)
            values = []
            for text in texts:
                if text:
                    text = xmlparser.c_str(text)
                    if len(text) > max_value:
                        budget.value(len(text), name)
                values.append(from_bytes(text) if text else "")
            record = tuple(values)
            records.append(empty if record == empty else record)  # share the empty ones
        tables.append(LegacyTable(name, fields, tuple(records)))
    return LegacyDocument.from_tables(tables)


def _line(data: bytes, pos: int) -> int:
    """The line of ``pos`` in the parsed buffer (the file without its BOM)."""
    return xmlparser.line_of(data[3:] if data.startswith(_BOM) else data, pos)


def _missing_name(path: str | os.PathLike[str] | None, line: int | None) -> InputError:
    return InputError(path, "<table> has no name attribute", line=line)


def _missing_fields(
    path: str | os.PathLike[str] | None, table: str, line: int | None
) -> InputError:
    return InputError(path, "no <fields> element (MRPT rejects the file)", table=table, line=line)
