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


def _attr(table: LegacyTable) -> bytes:
    # Attribute values are not trimmed by XMLParser: whitespace stays raw.
    name = table.name
    if _SLOW.search(name) is None:
        return name.encode()
    return _encode(_escape(name, table, "table name"), table, "table name")


def _text_slow(v: str, table: LegacyTable, field: str) -> bytes:
    what = f"value of field {field!r}"
    body = v.lstrip(_WS)
    lead = v[: len(v) - len(body)]
    core = body.rstrip(_WS)
    trail = body[len(core) :]
    s = lead.translate(_WS_REFS) + _escape(core, table, what) + trail.translate(_WS_REFS)
    return _encode(s, table, what)


class _Layout:
    """What depends only on a table's field names: tags, and the checks to run."""

    __slots__ = ("fields_xml", "pre", "tags", "twins")

    def __init__(self, table: LegacyTable) -> None:
        seen: dict[bytes, int] = {}
        self.twins: list[tuple[int, int]] = []
        self.pre: int | None = None
        self.tags: list[tuple[bytes, bytes, str]] = []
        lines = [b"\t\t<fields>\n"]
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
            lines.append(b"\t\t\t<" + b + b"/>\n")
            self.tags.append((b"\t\t\t<" + b + b">", b"</" + b + b">\n", f))
        lines.append(b"\t\t</fields>\n")
        self.fields_xml = b"".join(lines) if table.fields else b"\t\t<fields/>\n"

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
    if not doc.tables:
        return _HEAD + b"<" + _ROOT + b"/>\n"
    out = [_HEAD, b"<" + _ROOT + b">\n"]
    append = out.append
    search = _SLOW.search
    layouts: dict[tuple[str, ...], _Layout] = {}
    for t in doc.tables:
        layout = layouts.get(t.fields)
        if layout is None:
            layout = layouts[t.fields] = _Layout(t)
        append(b'\t<table name="' + _attr(t) + b'">\n')
        append(layout.fields_xml)
        tags = layout.tags
        width = len(tags)
        for rec in t.records:
            if len(rec) != width:
                problem = f"a record has {len(rec)} values for {width} fields"
                raise InputError(None, problem, table=t.name)
            if not width:
                append(b"\t\t<record/>\n")
                continue
            append(b"\t\t<record>\n")
            for (open_tag, close_tag, field), v in zip(tags, rec, strict=True):
                append(open_tag)
                if search(v) is None and not (v and (v[0] in _WS or v[-1] in _WS)):
                    append(v.encode())
                else:
                    append(_text_slow(v, t, field))
                append(close_tag)
            append(b"\t\t</record>\n")
        if layout.twins or layout.pre is not None:
            layout.check(t)
        append(b"\t</table>\n")
    append(b"</" + _ROOT + b">\n")
    return b"".join(out)
