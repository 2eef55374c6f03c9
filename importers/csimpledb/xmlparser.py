"""MRPT's XML reading rules, byte for byte: our own tokenizer for what lxml cannot read.

MRPT (0.9.0 to its 2.0 development branch) reads ``CSimpleDatabase`` XML with
Frank Vanden Berghen's XMLParser v2.39 in its default UTF-8 mode.  That parser is
not an XML parser in the standard sense: it steps through the bytes with a UTF-8
"bytes per character" table without checking continuation bytes, treats
``<![CDATA[``, ``<!DOCTYPE``, ``<!--`` and ``<PRE>`` as opaque "clear" nodes,
decodes ``&#N;`` to one raw byte, knows five case-insensitive entities, trims
every text run, merges text runs separated by a comment, and reports an unmatched
end tag as an error.  This module reproduces those rules (FORMAT.md §3, pinned by
``tests/fixtures/legacy/quirks``) so that the fast lxml path in ``reader.py`` can
fall back to it for NUL bytes, raw Latin-1 bytes, character references, CDATA and
anything else lxml rejects or reads differently.

Everything here works on ``bytes`` and is linear in the input size: text between
tags is skipped with one precompiled regular expression per run.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .xmltables import Compactor

# XMLParser's UTF-8 byte table: how far getNextChar() steps from a byte.  NUL
# stops (0), 0xC2-0xDF step 2, 0xE0-0xEF step 3, 0xF0-0xF4 step 4, anything
# else 1.  Continuation bytes are never checked, so a lead byte swallows
# whatever follows it, markup included (FORMAT.md §3.1, iso_8859_1_before_tag).
_STEP = bytes([0] + [1] * 0xC1 + [2] * 30 + [3] * 16 + [4] * 5 + [1] * 11)
_SPACE = frozenset(b" \t\r\n")
_PAD = b"\0" * 8  # parseFile appends NULs; lead bytes near the end step into them

# One "character" as getNextChar sees it.
_LEAD = rb"[\xc2-\xdf][\x00-\xff]|[\xe0-\xef][\x00-\xff]{2}|[\xf0-\xf4][\x00-\xff]{3}"
# Each pattern below is "runs of plain bytes or one stepped character, as many as
# there are": the quantifiers are possessive (``++``, ``*+``), so the regex
# engine keeps no backtracking state per repetition.  A plain ``(?:a|b)*`` kept
# ~115 bytes per byte matched (a 16 MB value took 2 GB); these keep none.
# Skip to the next '<' or NUL that the stepping actually lands on.
_TO_MARKUP = re.compile(rb"(?:[^\x00<\xc2-\xf4]++|" + _LEAD + rb")*+")
# The body of a text token: stops at NUL, whitespace, '<', '>', '=' or "/>".
_TEXT_BODY = re.compile(rb"(?:[^\x00\t\n\r /<>=\xc2-\xf4]++|" + _LEAD + rb"|/(?!>))*+")
_QUOTED_BODY = {
    q: re.compile(rb"(?:[^\x00<" + bytes([q]) + rb"\xc2-\xf4]++|" + _LEAD + rb")*+") for q in b"\"'"
}
_ONE_STEP_RUN = re.compile(rb"[\x01-\xc1\xf5-\xff]*+")
_STEPS_EXACTLY = re.compile(rb"(?:[^\x00\xc2-\xf4]++|" + _LEAD + rb")*+")

_CLEAR_TAGS: tuple[tuple[bytes, bytes], ...] = (
    (b"<![CDATA[", b"]]>"),
    (b"<!DOCTYPE", b">"),
    (b"<!--", b"-->"),
    (b"<PRE>", b"</PRE>"),
)
_COMMENT = b"<!--"
_ENTITIES = ((b"&amp;", 38), (b"&lt;", 60), (b"&gt;", 62), (b"&quot;", 34), (b"&apos;", 39))

# Token types (GetNextToken's enum).
TEXT, QUOTED, TAG_START, TAG_END, CLOSE, EQUALS, DECL, SHORT_CLOSE, CLEAR, END = range(10)

# XMLParser's messages for the errors MRPT can report from parseFile.
ERR_MISSING_END_TAG = "Warning: Unmatched end tag"
ERR_NO_TAG = "Warning: No XML tag found"
ERR_EMPTY = "Error: No XML data"
ERR_MISSING_TAG_NAME = "Error: Missing start tag name"
ERR_MISSING_END_TAG_NAME = "Error: Missing end tag name"
ERR_UNMATCHED_END_TAG = "Error: Unmatched end tag"
ERR_UNMATCHED_CLEAR = "Error: Unmatched clear tag end"
ERR_UNEXPECTED = "Error: Unexpected token found"
ERR_ENTITY = "Error: Unknown character entity"
ERR_ABOVE_255 = "Error: Character code above 255 is forbidden in MultiByte char mode."
ERR_WIDE = "Error: unable to convert between WideChar and MultiByte chars"


def c_str(b: bytes) -> bytes:
    """What a C string holds: everything up to the first NUL."""
    n = b.find(0)
    return b if n < 0 else b[:n]


@dataclass(eq=False, slots=True)
class Node:
    """An XMLParser node: element children, attributes, texts and clears in order."""

    name: bytes | None
    decl: bool = False
    parent: Node | None = None
    pos: int = 0
    children: list[Node] = field(default_factory=list)
    attrs: list[tuple[bytes, bytes | None]] = field(default_factory=list)
    # order entries: (0, text) / (1, clear-open-tag) / _CHILD (only its kind is read)
    order: list[tuple[int, bytes | None]] = field(default_factory=list)
    n_text: int = 0
    n_clear: int = 0
    compact: object = None  # xmltables' mark and data (parse_file with compact)

    def first_text(self) -> bytes | None:
        for kind, value in self.order:
            if kind == 0:
                assert isinstance(value, bytes)
                return value
        return None

    def n_element(self) -> int:
        return len(self.children) + self.n_text + self.n_clear + len(self.attrs)

    def child(self, name: bytes) -> Node | None:
        """getChildNode(name): the first element child named ``name``, ASCII case-insensitively."""
        want = name.lower()
        for c in self.children:
            if c.name is not None and c_str(c.name).lower() == want:
                return c
        return None

    def children_named(self, name: bytes) -> list[Node]:
        want = name.lower()
        return [c for c in self.children if c.name is not None and c_str(c.name).lower() == want]

    def attribute(self, name: bytes) -> tuple[bool, bytes | None]:
        """getAttribute(name): (found, value); an unvalued attribute has value None."""
        want = name.lower()
        for k, v in self.attrs:
            if c_str(k).lower() == want:
                return True, v
        return False, None


# A child's entry in Node.order: a Node per element keeps its memory small (slots,
# tuples, one shared entry for children) for files that must take this path.
_CHILD: tuple[int, bytes | None] = (2, None)


class ParseError(Exception):
    """XMLParser reported ``message`` at ``line``:``column`` (1-based, as MRPT prints)."""

    def __init__(self, message: str, line: int, column: int) -> None:
        self.message = message
        self.line = line
        self.column = column
        super().__init__(f"{message} at line {line}:{column}")


class _Parser:
    def __init__(self, buf: bytes, compactor: Compactor | None = None) -> None:
        self.buf = buf
        self.compactor = compactor
        self.i = 0
        self.error: str | None = None
        self.text_at: int | None = None  # pXML->lpszText
        self.end_tag_at = 0
        self.end_tag_len = 0
        self.missing_end_at = 0
        self.first = True
        self.depth = 0

    # -- GetNextToken ------------------------------------------------------------

    def next_token(self) -> tuple[int, int, int, int]:
        """(start, length, type, clear-tag index); ``type`` END at a NUL."""
        buf = self.buf
        i = self.i
        while buf[i] in _SPACE:
            i += 1
        ch = buf[i]
        start = i
        if ch == 0:
            self.i = i
            return start, 0, END, -1
        if ch == 0x3C:  # '<'
            for k, (open_tag, _close) in enumerate(_CLEAR_TAGS):
                if buf.startswith(open_tag, i):
                    self.i = i + len(open_tag)
                    return start, len(open_tag), CLEAR, k
            nxt = buf[i + 1]
            if nxt == 0x2F:  # '/'
                self.i = i + 2
                return start, 2, TAG_END, -1
            if nxt == 0x3F:  # '?'
                self.i = i + 2
                return start, 2, DECL, -1
            self.i = i + 1
            return start, 1, TAG_START, -1
        if ch == 0x3D:
            self.i = i + 1
            return start, 1, EQUALS, -1
        if ch == 0x3E:
            self.i = i + 1
            return start, 1, CLOSE, -1
        if ch == 0x2F and buf[i + 1] == 0x3E:
            self.i = i + 2
            return start, 2, SHORT_CLOSE, -1
        if ch in (0x22, 0x27):
            m = _QUOTED_BODY[ch].match(buf, i + 1)
            assert m is not None
            j = m.end()
            if buf[j] == ch:
                self.i = j + 1
                return start, j + 1 - start, QUOTED, -1
            # No matching quote before '<' or NUL: XMLParser re-reads it as text
            # starting just after the quote.
            return self._text(start, i + 1)
        return self._text(start, i + _STEP[ch])

    def _text(self, start: int, j: int) -> tuple[int, int, int, int]:
        m = _TEXT_BODY.match(self.buf, j)
        assert m is not None
        j = m.end()
        stop = self.buf[j]
        # A whitespace byte is consumed but not part of the token; '<', '>', '=',
        # "/>" and NUL are left for the next token.
        self.i = j + 1 if stop in _SPACE else j
        return start, j - start, TEXT, -1

    # -- helpers -------------------------------------------------------------------

    def tag_compare(self, name: bytes | None, at: int) -> bool:
        """myTagCompare(): does the name at ``at`` close element ``name``?"""
        if name is None:
            return False
        n = c_str(name)
        if self.buf[at : at + len(n)].lower() != n.lower():
            return False
        return self.buf[at + len(n)] in b" \t\r\n/<>="

    def from_xml_string(self, s: int, lo: int) -> bytes | None:
        """fromXMLString(): decode entities in buf[s:s+lo] (None and self.error on failure)."""
        buf = self.buf
        chunk = buf[s : s + lo]
        if 0x26 not in chunk and 0 not in chunk:
            # The common case: no entity, and the byte stepping ends exactly at the
            # end of the text.  A trailing lead byte makes the C copy overrun into
            # the trimmed whitespace; _decode_slow reproduces that.
            m = _STEPS_EXACTLY.match(buf, s, s + lo)
            assert m is not None
            if m.end() == s + lo:
                return chunk
        return self._decode_slow(s, lo)

    def _decode_slow(self, s: int, lo: int) -> bytes | None:
        buf = self.buf
        # First pass: validate and count, exactly like the C code (it may step
        # past ``lo`` on a trailing lead byte; the copy then takes those bytes).
        p, n, out_len = s, lo, 0
        while n > 0 and buf[p]:
            if buf[p] == 0x26:
                if n > 2 and buf[p + 1] == 0x23:
                    p += 2
                    n -= 2
                    if buf[p] in b"xX":
                        p += 1
                        n -= 1
                    while buf[p] and buf[p] != 0x3B:
                        n -= 1
                        if n < 0:
                            break
                        p += 1
                    if buf[p] != 0x3B:
                        self.error = ERR_ENTITY
                        return None
                    p += 1
                    n -= 1
                else:
                    for ent, _c in _ENTITIES:
                        if n >= len(ent) and buf[p : p + len(ent)].lower() == ent:
                            p += len(ent)
                            n -= len(ent)
                            break
                    else:
                        self.error = ERR_ENTITY
                        return None
            else:
                j = _STEP[buf[p]]
                p += j
                n -= j
                out_len += j - 1
            out_len += 1
        # Second pass: copy out_len characters.
        out = bytearray()
        p = s
        remaining = out_len
        while remaining > 0:
            remaining -= 1
            if buf[p] == 0x26:
                if buf[p + 1] == 0x23:
                    p += 2
                    value = 0
                    if buf[p] in b"xX":
                        p += 1
                        while buf[p] != 0x3B:
                            d = bytes([buf[p]]).lower()
                            if not d.isdigit() and d not in b"abcdef":
                                self.error = ERR_ENTITY
                                return None
                            value = (value << 4) + int(d, 16)
                            p += 1
                    else:
                        while buf[p] != 0x3B:
                            if not 0x30 <= buf[p] <= 0x39:
                                self.error = ERR_ENTITY
                                return None
                            value = value * 10 + buf[p] - 0x30
                            p += 1
                    if value > 255:
                        self.error = ERR_ABOVE_255
                        return None
                    out.append(value)
                    p += 1
                else:
                    for ent, c in _ENTITIES:
                        if buf[p : p + len(ent)].lower() == ent:
                            out.append(c)
                            p += len(ent)
                            break
            else:
                j = _STEP[buf[p]]
                if j == 0:
                    break  # the C copy stalls on a NUL; the value ends there anyway
                out += buf[p : p + j]
                p += j
                remaining -= j - 1
        return bytes(out)

    def maybe_add_text(self, node: Node, token_at: int) -> bool:
        """maybeAddTxT(): add the trimmed text before ``token_at``; True on error."""
        t = self.text_at
        if t is None:
            return False
        buf = self.buf
        while buf[t] in _SPACE and t != token_at:
            t += 1
        n = token_at - t
        if n <= 0:
            self.text_at = None
            return False
        n -= 1
        while n and buf[t + n] in _SPACE:
            n -= 1
        n += 1
        value = self.from_xml_string(t, n)
        if value is None:
            return True
        self.text_at = None
        order = node.order
        # removeCommentsInMiddleOfText: text, comment, text -> one text.
        if (
            node.n_text
            and node.n_clear
            and order[-1][0] == 1
            and order[-2][0] == 0
            and order[-1][1] == _COMMENT
        ):
            order.pop()
            node.n_clear -= 1
            prev = order[-1][1]
            assert isinstance(prev, bytes)
            order[-1] = (0, c_str(prev) + value)
            return False
        order.append((0, value))
        node.n_text += 1
        return False

    def parse_clear(self, node: Node, k: int) -> bool:
        """parseClearTag(); True on error."""
        buf = self.buf
        open_tag, close = _CLEAR_TAGS[k]
        at = self.i
        found = -1
        if open_tag == b"<!DOCTYPE":
            # A DOCTYPE with an internal subset ends at "]>", otherwise at '>'.
            p = at
            while buf[p]:
                if buf[p] == 0x3C:
                    close = b"]>"
                    found = _c_find(buf, close, at)
                    break
                if buf[p] == 0x3E:
                    found = p
                    break
                p += _STEP[buf[p]]
        else:
            found = _c_find(buf, close, at)
        if found < 0:
            self.error = ERR_UNMATCHED_CLEAR
            return True
        self.i = found + len(close)
        node.order.append((1, open_tag))
        node.n_clear += 1
        return False

    # -- ParseXMLElement -----------------------------------------------------------

    def parse_element(self, node: Node) -> bool:
        self.depth += 1
        if self.depth > 400:
            raise ParseError("elements nested more than 400 deep", *self.line_col(self.i))
        try:
            return self._parse_element(node)
        finally:
            self.depth -= 1

    def _parse_element(self, node: Node) -> bool:
        buf = self.buf
        if self.first:
            self.first = False
            inside = False
        else:
            inside = True
        attrib = 0  # 0 name, 1 equals, 2 value
        name_at, name_len = 0, 0
        while True:
            if not inside:
                # Outside a tag only tokens starting with '<' matter; text, quotes,
                # '=' and '>' are skipped, and they never consume a '<' that the
                # byte stepping lands on.
                m = _TO_MARKUP.match(buf, self.i)
                assert m is not None
                self.i = m.end()
            start, length, typ, clear = self.next_token()
            if typ == END:
                if not node.decl and node.parent is not None:
                    self.error = ERR_MISSING_END_TAG
                    self.missing_end_at = self.i
                self.maybe_add_text(node, self.i)
                return False
            if not inside:
                if typ in (TAG_START, DECL):
                    if self.maybe_add_text(node, start):
                        return False
                    start, length, t2, _ = self.next_token()
                    if t2 != TEXT:
                        self.error = ERR_MISSING_TAG_NAME
                        return False
                    new = Node(buf[start : start + length], typ == DECL, node, start)
                    node.children.append(new)
                    node.order.append(_CHILD)
                    comp = self.compactor
                    if comp is None:
                        if not self.parse_element(new):
                            return False
                    else:
                        # Only a child of the document, of its first child or of a
                        # marked node can be marked (cells skip both calls).
                        marked = node.compact is not None or self.depth <= 2
                        record = marked and comp.start(node, new)
                        ok = self.parse_element(new)
                        if record or new.compact is not None:
                            comp.end(node, new, record)
                        if not ok:
                            return False
                    if self.end_tag_len:
                        if node.name is None:
                            self.error = ERR_UNMATCHED_END_TAG
                            return False
                        if self.tag_compare(node.name, self.end_tag_at):
                            self.end_tag_len = 0
                        return True
                elif typ == TAG_END:
                    if self.maybe_add_text(node, start):
                        return False
                    tag_at, tag_len, t2, _ = self.next_token()
                    if t2 != TEXT:
                        self.error = ERR_MISSING_END_TAG_NAME
                        return False
                    _s, _l, t3, _ = self.next_token()
                    if t3 != CLOSE:
                        self.error = ERR_MISSING_END_TAG_NAME
                        return False
                    self.text_at = self.i
                    if not self.tag_compare(node.name, tag_at):
                        self.error = ERR_MISSING_END_TAG
                        self.missing_end_at = self.i
                        self.end_tag_at = tag_at
                        self.end_tag_len = tag_len
                    return True
                elif typ == CLEAR:
                    if self.maybe_add_text(node, start):
                        return False
                    if self.parse_clear(node, clear):
                        return False
                    self.text_at = self.i
                continue
            # Inside a start tag: attributes.
            if attrib == 0:
                if typ == TEXT:
                    name_at, name_len, attrib = start, length, 1
                elif typ == CLOSE:
                    inside = False
                    self.text_at = self.i
                elif typ == SHORT_CLOSE:
                    self.text_at = self.i
                    return True
                else:
                    self.error = ERR_UNEXPECTED
                    return False
            elif attrib == 1:
                if typ == TEXT:
                    node.attrs.append((buf[name_at : name_at + name_len], None))
                    name_at, name_len = start, length
                elif typ in (SHORT_CLOSE, CLOSE):
                    self.text_at = self.i
                    if node.decl and buf[name_at + name_len - 1] == 0x3F:
                        name_len -= 1
                        if node.parent is not None and node.parent.parent is not None:
                            typ = SHORT_CLOSE
                    if name_len:
                        node.attrs.append((buf[name_at : name_at + name_len], None))
                    if typ == SHORT_CLOSE:
                        return True
                    inside = False
                elif typ == EQUALS:
                    attrib = 2
                else:
                    self.error = ERR_UNEXPECTED
                    return False
            else:
                if typ in (TEXT, QUOTED):
                    if node.decl and buf[start + length - 1] == 0x3F:
                        length -= 1
                    if name_len:
                        if typ == QUOTED:
                            start += 1
                            length -= 2
                        value = self.from_xml_string(start, length)
                        if value is None:
                            return False
                        node.attrs.append((buf[name_at : name_at + name_len], value))
                    attrib = 0
                else:
                    self.error = ERR_UNEXPECTED
                    return False

    def line_col(self, upto: int) -> tuple[int, int]:
        """CountLinesAndColumns(): 1-based, stepping with the byte table."""
        buf = self.buf
        line, col, i = 1, 1, 0
        while i < upto:
            # A run of bytes that step by one is counted at C speed (a byte loop
            # over a 72 MB file took half a minute for one error message).
            j = _ONE_STEP_RUN.match(buf, i, upto).end()  # type: ignore[union-attr]
            if j > i:
                newlines = buf.count(b"\n", i, j)
                if newlines:
                    line += newlines
                    col = j - buf.rfind(b"\n", i, j)
                else:
                    col += j - i
                i = j
                continue
            ch = buf[i]
            i += _STEP[ch]
            if ch == 0:
                break
            if ch == 0x0A:
                line += 1
                col = 1
            else:
                col += 1
        return line, col


def _c_find(buf: bytes, needle: bytes, start: int) -> int:
    """strstr() on a C string: a match after the first NUL does not count."""
    end = buf.find(0, start)
    return buf.find(needle, start, end if end >= 0 else len(buf))


def _is_wide_char_text(data: bytes) -> bool:
    """myIsTextWideChar() on Linux, where wchar_t is 4 bytes (FORMAT.md §3.1)."""
    n = len(data)
    if n < 4 or n & 1:
        return False
    words = min(256, n // 4)
    head = data + _PAD
    if head[:2] in (b"\xfe\xff", b"\xff\xfe"):
        return True
    vals = [int.from_bytes(head[4 * k : 4 * k + 4], "little") for k in range(words)]
    if sum(1 for v in vals if v <= 255) > words // 2:
        return True
    return any(v == 0 for v in vals)


def parse_file(data: bytes, compact: bool = True) -> Node:
    """parseFile() with no tag: the node loadFromXML looks into, or ParseError.

    With ``compact`` (what the reader needs), each ``<table>`` where MRPT may look
    is read as it ends and leaves the tree: ``xmltables.tables_of(main)`` has
    them.  Without, the whole tree is kept (about fifteen times the file).
    """
    from . import xmltables  # it builds on this module

    compactor = xmltables.Compactor() if compact else None
    if not data:
        raise ParseError(ERR_EMPTY, 0, 0)
    if _is_wide_char_text(data):
        # XMLParser "converts" the buffer from 4-byte wchar_t with wcsrtombs in
        # the C locale, which fails for any code above 0x7F.
        skip = 2 if data[:2] == b"\xff\xfe" else 0
        raw = data[skip:] + _PAD
        chars = bytearray()
        for k in range(0, len(raw) - 3, 4):
            v = int.from_bytes(raw[k : k + 4], "little")
            if v == 0:
                break
            if v > 0x7F:
                raise ParseError(ERR_WIDE, 0, 0)
            chars.append(v)
        data = bytes(chars)
        if not data:
            raise ParseError(ERR_NO_TAG, 1, 1)
    head = 3 if data.startswith(b"\xef\xbb\xbf") else 0
    # One copy of a big file, not two (data[3:] + _PAD would make both).
    parser = _Parser(b"".join((memoryview(data)[head:], _PAD)), compactor)
    doc = Node(None)
    try:
        parser.parse_element(doc)
    except RecursionError:
        raise ParseError("elements nested too deep", 0, 0) from None
    error = parser.error
    if not doc.children:
        error = ERR_NO_TAG
    result = doc
    if len(doc.children) == 1 and doc.n_element() == 1:
        # parseString "skips the empty node": with no declaration, comment or
        # text beside it, the root element itself is returned (FORMAT.md §3.1).
        result = doc.children[0]
    if error is not None and error != ERR_NO_TAG:
        at = parser.missing_end_at if error == ERR_MISSING_END_TAG else parser.i
        line, col = parser.line_col(at)
        raise ParseError(error, line, col)
    if error == ERR_NO_TAG:
        line, col = parser.line_col(parser.i)
        raise ParseError(error, line, col)
    return result


def line_of(data: bytes, pos: int) -> int:
    """1-based line of byte offset ``pos`` in the (BOM-stripped) parsed buffer."""
    return data.count(b"\n", 0, pos) + 1
