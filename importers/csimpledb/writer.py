"""Write a :class:`LegacyDocument` as the XML that MRPT's ``CSimpleDatabase::saveAsXML`` writes.

The layout is FORMAT.md section 2, byte for byte: BOM, declaration, one TAB per
level, ``<fields/>`` / ``<record/>`` / ``<v></v>`` for the empty cases, values
inline, the five entities in text and in the ``name`` attribute, LF only.

Where ``saveAsXML`` would write something that real MRPT's ``loadFromXML`` does
not read back as written (FORMAT.md 3.3, 3.4), we deviate in the one way MRPT
itself decodes, or refuse:

* leading/trailing space, TAB, CR, LF of a value become ``&#32;`` ``&#9;``
  ``&#13;`` ``&#10;``: XMLParser trims text *before* decoding entities, so the
  references survive (quirk ``whitespace_via_char_refs``);
* a byte that is not valid UTF-8 (a lone surrogate here) becomes ``&#N;``, which
  XMLParser decodes to that one raw byte.  Written raw, a lead byte 0xC2-0xF4
  makes MRPT's reader skip the next 1-3 bytes (markup included) and makes its
  writer leak heap bytes after a trailing one (quirks ``iso_8859_1_before_tag``,
  ``written_latin1_trailing``);
* NUL bytes, field names that are not XML names, case-insensitive field-name
  twins holding different values and a ``PRE`` field with values raise
  :class:`InputError`: no XML file carries them through MRPT.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from itertools import chain
from typing import Final

from rpdstore.errors import InputError

# Relative like binary.py: mypy cannot follow the editable install's remapping of
# importers/ to rpdstore.importers, and resolves this from the source tree.
from .document import LegacyDocument, LegacyTable

_HEAD: Final = b'\xef\xbb\xbf<?xml version="1.0" encoding="utf-8"?>\n'
_ROOT: Final = b"CSimpleDatabase-MRPT-Object"
_ADVICE: Final = "cannot be written as XML; export with --format binary"

# The bytes XMLParser's dropWhiteSpace trims from both ends of every text run.
_WS: Final = " \t\r\n"
# One scan decides the slow path: something to escape, a NUL, any surrogate.
_SLOW: Final = re.compile("[&<>\"'\x00\ud800-\udfff]")
# XMLParser's XMLEntities (the five it writes and reads), and the surrogateescape
# bytes 0x80-0xFF as decimal references (fromXMLString makes each one raw byte).
_ESCAPE: Final = str.maketrans(
    {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&apos;"}
    | {chr(0xDC00 + b): f"&#{b};" for b in range(0x80, 0x100)}
)
_WS_REFS: Final = str.maketrans({c: f"&#{ord(c)};" for c in _WS})

# XML 1.0 (fifth edition) Name.  saveAsXML writes element names raw; anything
# else reads back as a different field, an attribute, or nothing (FORMAT.md 2.9).
_START = (
    ":A-Z_a-z\xc0-\xd6\xd8-\xf6\xf8-\u02ff\u0370-\u037d\u037f-\u1fff\u200c\u200d"
    "\u2070-\u218f\u2c00-\u2fef\u3001-\ud7ff\uf900-\ufdcf\ufdf0-\ufffd\U00010000-\U000effff"
)
_NAME: Final = re.compile(f"[{_START}][{_START}\\-.0-9\xb7\u0300-\u036f\u203f\u2040]*")


def _fail(table: LegacyTable, problem: str) -> InputError:
    return InputError(None, f"{problem}; {_ADVICE}", table=table.name)


def _escape(s: str, table: LegacyTable, what: str) -> str:
    if "\x00" in s:
        # MRPT hands every string to XMLParser as a C string: it ends at the NUL.
        raise _fail(table, f"{what} contains a NUL byte, which MRPT would cut off there")
    return s.translate(_ESCAPE)


def _encode(s: str, table: LegacyTable, what: str) -> bytes:
    try:
        return s.encode("utf-8")
    except UnicodeEncodeError:
        # Only \udc80-\udcff stand for bytes (surrogateescape); other surrogates are
        # no byte string at all, in any format, so there is no export to suggest.
        problem = f"{what} holds a lone surrogate that is not a byte"
        raise InputError(None, problem, table=table.name) from None


def _checked(s: str, table: LegacyTable, what: str) -> str:
    _encode(s, table, what)  # the InputError for a surrogate that is no byte
    return s


def _attr(table: LegacyTable) -> str:
    # Attribute values are not trimmed by XMLParser: whitespace stays raw.
    name = table.name
    if _SLOW.search(name) is None:
        return name
    return _checked(_escape(name, table, "table name"), table, "table name")


def _text_slow(v: str, table: LegacyTable, field: str) -> str:
    what = f"value of field {field!r}"
    body = v.lstrip(_WS)
    lead = v[: len(v) - len(body)]
    core = body.rstrip(_WS)
    trail = body[len(core) :]
    s = lead.translate(_WS_REFS) + _escape(core, table, what) + trail.translate(_WS_REFS)
    return _checked(s, table, what)


class _Layout:
    """What depends only on a table's field names: tags, and the checks to run.

    ``seps`` are the markup between a record's values: ``seps[0]`` before the
    first, ``seps[i]`` between values ``i - 1`` and ``i``, ``seps[-1]`` after the last.
    """

    __slots__ = ("fields_xml", "pre", "seps", "twins")

    def __init__(self, table: LegacyTable) -> None:
        seen: dict[bytes, int] = {}
        self.twins: list[tuple[int, int]] = []
        self.pre: int | None = None
        lines = ["\t\t<fields>\n"]
        seps = ["\t\t<record>\n"]
        for i, f in enumerate(table.fields):
            if "\x00" in f:
                raise _fail(table, f"field name {f!r} contains a NUL byte")
            if _NAME.fullmatch(f) is None:
                raise _fail(table, f"field name {f!r} is not an XML name")
            b = f.encode()
            # loadFromXML finds a field's element with strcasecmp (ASCII only) and
            # takes the first one, so a later twin reads the earlier one's value.
            first = seen.setdefault(b.lower(), i)
            if first != i:
                self.twins.append((first, i))
            if f == "PRE":
                # "<PRE>" (case-sensitive) is one of XMLParser's clear tags: its
                # content is not text, and the field reads back empty.
                self.pre = i
            lines.append(f"\t\t\t<{f}/>\n")
            seps[-1] += f"\t\t\t<{f}>"
            seps.append(f"</{f}>\n")
        seps[-1] += "\t\t</record>\n"
        lines.append("\t\t</fields>\n")
        self.fields_xml = "".join(lines) if table.fields else "\t\t<fields/>\n"
        self.seps = seps

    def check(self, table: LegacyTable) -> None:
        f = table.fields
        for n, rec in enumerate(table.records):
            for i, j in self.twins:
                if rec[i] != rec[j]:
                    problem = (
                        f"fields {f[i]!r} and {f[j]!r} differ only in case and hold different"
                        f" values in record {n}, which MRPT reads back as one"
                    )
                    raise _fail(table, problem)
            if self.pre is not None and rec[self.pre]:
                problem = f"field 'PRE' holds a value in record {n}, which MRPT reads back empty"
                raise _fail(table, problem)


def write_xml(doc: LegacyDocument) -> bytes:
    """The bytes ``saveAsXML`` writes for ``doc``, with the deviations of the module doc."""
    parts: list[bytes] = []
    write_xml_to(doc.tables, parts.append)
    return b"".join(parts)


#: Parts gathered before one call of ``write``: few calls, little memory.
_FLUSH: Final = 1024


def write_xml_to(tables: Iterable[LegacyTable], write: Callable[[bytes], object]) -> None:
    """:func:`write_xml` of the tables of ``tables``, in that order, handed to ``write``
    a few hundred kilobytes at a time (a streaming export never holds the document).

    ``tables`` must already be in MRPT's map order, names unique (as a document's).
    An :class:`InputError` may come after part of the output was written.
    The markup is built as text and encoded a chunk at a time: one encode of
    many values is far cheaper than one each, and every value that could fail
    to encode (a surrogate) takes the slow path, which checks it.
    """
    it = iter(tables)
    first = next(it, None)
    if first is None:
        write(_HEAD + b"<" + _ROOT + b"/>\n")
        return
    write(_HEAD)
    out = ["<CSimpleDatabase-MRPT-Object>\n"]
    append = out.append
    search = _SLOW.search
    ws = _WS
    layouts: dict[tuple[str, ...], _Layout] = {}
    for t in chain((first,), it):
        layout = layouts.get(t.fields)
        if layout is None:
            layout = layouts[t.fields] = _Layout(t)
        append('\t<table name="' + _attr(t) + '">\n' + layout.fields_xml)
        seps = layout.seps
        width = len(seps) - 1
        if width == 1:  # the usual table, config: one value a record
            pre, post = seps
            for rec in t.records:
                if len(rec) != 1:
                    raise _width(t, rec, 1)
                v = rec[0]
                if search(v) is not None or (v and (v[0] in ws or v[-1] in ws)):
                    v = _text_slow(v, t, t.fields[0])
                append(pre)
                append(v)
                append(post)
        elif width:
            for rec in t.records:
                if len(rec) != width:
                    raise _width(t, rec, width)
                append(seps[0])
                for i, v in enumerate(rec, 1):
                    if search(v) is not None or (v and (v[0] in ws or v[-1] in ws)):
                        v = _text_slow(v, t, t.fields[i - 1])
                    append(v)
                    append(seps[i])
        else:
            for rec in t.records:
                if rec:
                    raise _width(t, rec, 0)
                append("\t\t<record/>\n")
        if layout.twins or layout.pre is not None:
            layout.check(t)
        append("\t</table>\n")
        if len(out) > _FLUSH:
            write("".join(out).encode())
            out.clear()
    append("</CSimpleDatabase-MRPT-Object>\n")
    write("".join(out).encode())


def _width(t: LegacyTable, rec: tuple[str, ...], width: int) -> InputError:
    return InputError(None, f"a record has {len(rec)} values for {width} fields", table=t.name)
