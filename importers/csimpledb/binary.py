"""MRPT ``CSimpleDatabase`` binary streams (``f << db``) and their gzip container.

The layout is FORMAT.md section 4: per object a class header, a version, the
payload and an end flag; uint32 counts and lengths are little-endian; strings are
a uint32 byte length and raw bytes.  Reading follows MRPT's ``CArchive`` rules,
but every length and count is checked against what is left before it is used, so
a hostile stream gives an :class:`InputError`, never a huge allocation.

A gzip file is inflated in a stream that feeds the reader a few megabytes at a
time, never held whole, and refused as soon as it inflates past
``ReadLimits.max_size``; the records and cells of all tables together are
counted against ``max_records`` and ``max_cells`` before a table's records are
read (``limits.py``).
"""

from __future__ import annotations

import re
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from typing import Final, Literal, NoReturn

from rpdstore.errors import InputError

# Relative on purpose: at run time this is rpdstore.importers.csimpledb.document
# (package-dir mapping), and mypy, which cannot follow the editable install's
# import hook, resolves it as importers.csimpledb.document from the source tree.
from .document import LegacyDocument, LegacyTable, from_bytes, to_bytes
from .limits import Budget, ReadLimits, resolve

Format = Literal["xml", "binary", "gzip"]

DB_CLASS: Final = "CSimpleDatabase"
TABLE_CLASS: Final = "CSimpleDatabaseTable"
END_FLAG: Final = 0x88
# MRPT's internal_ReadObjectHeader refuses longer class names as "corrupted stream".
MAX_CLASS_NAME: Final = 120
# A zero-field table's records take no bytes, so the remaining size cannot bound
# their count: ReadLimits.max_records, counted over the whole file, does.  This
# per-table bound is kept for callers that name it.
MAX_EMPTY_RECORDS: Final = 10_000_000
# gunzip refuses to inflate more than this (a gzip bomb is not a database).
MAX_GUNZIP_SIZE: Final = 1 << 31
# What the inflater hands the reader at a time.
_CHUNK: Final = 1 << 22

_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_U32X2 = struct.Struct("<II")
_END = bytes([END_FLAG])
# An identifier ending in CSimpleDatabase, optionally namespaced (mrpt::db::...).
_DB_NAME = re.compile(rb"(?:[A-Za-z_][A-Za-z0-9_]*::)*CSimpleDatabase\Z")


def detect_format(data: bytes) -> Format:
    """Which codec ``data`` needs (FORMAT.md section 4.5)."""
    if data[:2] == b"\x1f\x8b":
        return "gzip"
    if data and data[0] & 0x80:
        # Current header: 0x80 | L, then L name bytes.  The UTF-8 BOM (EF) and a
        # UTF-16 BOM (FF FE) also have the high bit set; their "names" never match.
        n = data[0] & 0x7F
        if _DB_NAME.match(data[1 : 1 + n]):
            return "binary"
    elif data[1:4] == b"\0\0\0" and _DB_NAME.match(data[4 : 4 + data[0]]):
        # Pre-0.5.5 header: uint32 LE name length (top 3 bytes 0), then the name.
        return "binary"
    return "xml"


class _Reader:
    """An offset cursor over one stream; every read is bounds-checked first.

    ``data`` is what is at hand from offset ``base`` on; ``more`` (a gzip
    inflater) yields the rest of the stream, pulled in only when a read needs it.
    """

    __slots__ = ("base", "budget", "data", "more", "path", "pos", "table")

    def __init__(
        self,
        data: bytes,
        path: str | None,
        limits: ReadLimits,
        more: Iterator[bytes] | None = None,
    ) -> None:
        self.data = data
        self.path = path
        self.pos = 0
        self.base = 0
        self.more = more
        self.table: str | None = None
        self.budget = Budget(limits, path)

    def fail(self, problem: str) -> NoReturn:
        raise InputError(self.path, problem, table=self.table)

    def offset(self) -> int:
        return self.base + self.pos

    def fill(self, n: int) -> int:
        """Bring ``n`` bytes from ``pos`` on to hand if the stream has them; the bytes at hand."""
        left = len(self.data) - self.pos
        if left >= n or self.more is None:
            return left
        parts = [self.data[self.pos :]]
        for chunk in self.more:
            parts.append(chunk)
            left += len(chunk)
            if left >= n:
                break
        else:
            self.more = None
        self.base += self.pos
        self.data = b"".join(parts)
        self.pos = 0
        return left

    def need(self, n: int, what: str) -> None:
        left = len(self.data) - self.pos
        if n > left and (left := self.fill(n)) < n:
            at = self.offset()
            self.fail(f"truncated: {what} needs {n} bytes at offset {at}, only {left} left")

    def take(self, n: int, what: str) -> bytes:
        self.need(n, what)
        b = self.data[self.pos : self.pos + n]
        self.pos += n
        return b

    def u8(self, what: str) -> int:
        self.need(1, what)
        self.pos += 1
        return self.data[self.pos - 1]

    def u32(self, what: str) -> int:
        self.need(4, what)
        (v,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return int(v)

    def string(self, what: str) -> str:
        n = self.u32(f"{what} length")
        self.sized(n)
        return from_bytes(self.take(n, what))

    def sized(self, n: int) -> None:
        """Refuse a string of ``n`` bytes past ``max_value`` before pulling it in.

        A whole stream too short for it is "truncated" instead, as before limits.
        """
        if n > self.budget.limits.max_value and (
            self.more is not None or n <= len(self.data) - self.pos
        ):
            self.budget.value(n, self.table)

    def strings(self, count: int, what: str, names: tuple[str, ...] = ()) -> list[str]:
        """``count`` strings in a row (the hot loop: checks inlined, messages built lazily).

        With ``names`` the strings are record values, ``len(names)`` per record.
        """
        data, pos, end = self.data, self.pos, len(self.data)
        unpack = _U32.unpack_from
        max_value = self.budget.limits.max_value
        out: list[str] = []
        append = out.append
        for i in range(count):
            if end - pos < 4:
                self.pos = pos
                self.need(4, f"{self.what(what, i, names)} length")
                data, pos, end = self.data, self.pos, len(self.data)
            (n,) = unpack(data, pos)
            pos += 4
            if n > end - pos or n > max_value:  # never trust a length: check before slicing
                self.pos = pos
                self.sized(n)
                self.need(n, self.what(what, i, names))
                data, pos, end = self.data, self.pos, len(self.data)
            append(from_bytes(data[pos : pos + n]))
            pos += n
        self.pos = pos
        return out

    @staticmethod
    def what(what: str, i: int, names: tuple[str, ...]) -> str:
        if not names:
            return f"{what} {i}"
        return f"{what} of record {i // len(names)} field {names[i % len(names)]!r}"

    def header(self, expected: str) -> bool:
        """Read one object header of class ``expected``; True if it needs an end flag."""
        b0 = self.u8("class header")
        start = self.offset() - 1
        if b0 & 0x80:  # current header (MRPT >= 0.5.5)
            n, new = b0 & 0x7F, True
        else:  # pre-0.5.5 header: uint32 LE length; MRPT requires the top 3 bytes to be 0
            if self.take(3, "class name length") != b"\0\0\0":
                self.fail(f"corrupt class header at offset {start}: class name length too large")
            n, new = b0, False
        if n > MAX_CLASS_NAME:
            self.fail(f"corrupt class header at offset {start}: class name length {n} > 120")
        raw = self.take(n, "class name")
        # MRPT 2.5.8's registry retries a name without its "ns::" prefix (binary_ns_names).
        if raw.rpartition(b"::")[2] != expected.encode():
            found = from_bytes(raw)
            self.fail(f"unknown class name {found!r} at offset {start + 1}, expected {expected!r}")
        version = (
            self.u8("serialization version")
            if new
            else _I32.unpack(self.take(4, "serialization version"))[0]
        )
        if version != 0:
            self.fail(f"unknown serialization version {version} of class {expected!r}")
        return new

    def end(self, new: bool, cls: str) -> None:
        # Old (pre-0.5.5) objects have no end flag.
        if new and (flag := self.u8(f"end flag of class {cls!r}")) != END_FLAG:
            self.fail(
                f"end flag of class {cls!r} missing at offset {self.offset() - 1} "
                f"(found 0x{flag:02X})"
            )

    def read_table(self, name: str) -> LegacyTable:
        new = self.header(TABLE_CLASS)
        self.need(8, "record and field counts")
        at = self.offset()
        records, nfields = _U32X2.unpack_from(self.data, self.pos)
        self.pos += 8
        if nfields == 0 and records > MAX_EMPTY_RECORDS:
            self.fail(
                f"record count {records} at offset {at} with no fields exceeds {MAX_EMPTY_RECORDS}"
            )
        if self.more is None:  # the whole stream is at hand: its size bounds the counts
            left = len(self.data) - self.pos
            if (records + 1) * nfields * 4 > left:
                self.fail(
                    f"truncated: {records} records of {nfields} fields need at least "
                    f"{(records + 1) * nfields * 4} bytes at offset {self.offset()}, "
                    f"only {left} left"
                )
        # Before anything is read for them: a few bytes cannot claim millions of records.
        self.budget.take(records, nfields, self.table)
        fields = tuple(self.strings(nfields, "field name"))
        if nfields:
            flat = self.strings(records * nfields, "value", fields)
            empty = ("",) * nfields
            # Records of empty strings share one tuple: 4 bytes a field must not
            # cost a tuple each (a 400 MB stream of them was minutes and gigabytes).
            rows = tuple(
                empty if r == empty else r for r in zip(*[iter(flat)] * nfields, strict=True)
            )
            del flat
        else:
            rows = ((),) * records
        self.end(new, TABLE_CLASS)
        return LegacyTable(name, fields, rows)

    def read_db(self) -> LegacyDocument:
        new = self.header(DB_CLASS)
        count = self.u32("table count")
        tables: list[LegacyTable] = []
        for _ in range(count):
            self.table = name = self.string("table name")
            tables.append(self.read_table(name))
            self.table = None
        self.end(new, DB_CLASS)
        # Bytes after the outer end flag are ignored: MRPT never looks at them.
        return LegacyDocument.from_tables(tables)


def read_binary(
    data: bytes, path: str | None = None, *, limits: ReadLimits | None = None
) -> LegacyDocument:
    """Read an uncompressed ``CSimpleDatabase`` stream the way ``f >> db`` does.

    The whole database is replaced, so duplicate table names keep the last one
    (``std::map`` assignment) and tables come back in map order.
    """
    lim = resolve(limits)
    lim.check_size(path, len(data))
    return _Reader(bytes(data), path, lim).read_db()


def read_gzip(
    data: bytes, path: str | None = None, *, limits: ReadLimits | None = None
) -> LegacyDocument:
    """Read a gzip-wrapped stream, inflating it as the reader goes (see module doc)."""
    lim = resolve(limits)
    return _Reader(b"", path, lim, inflate(data, path, lim.max_size, option=True)).read_db()


def write_binary(doc: LegacyDocument) -> bytes:
    """Exactly what MRPT's ``CFileOutputStream f(path); f << db;`` writes.

    Current headers, version 0, an end flag after each table and after the
    database, tables in the document's order (already ``std::map`` order).
    """
    parts: list[bytes] = []
    write_binary_to(len(doc.tables), doc.tables, parts.append)
    return b"".join(parts)


#: Bytes gathered before one call of ``write``.
_FLUSH: Final = 1 << 20


def write_binary_to(
    count: int, tables: Iterable[LegacyTable], write: Callable[[bytes], object]
) -> None:
    """:func:`write_binary` of ``tables`` (in map order), handed to ``write`` a megabyte
    at a time.  The stream starts with the table count, so the caller says it
    (``count``); a different number of tables is a ``ValueError`` at the end.
    An :class:`InputError` may come after part of the output was written.
    """
    # One growing bytearray: far cheaper than millions of small parts to join.
    out = bytearray(bytes([0x80 | len(DB_CLASS)]) + DB_CLASS.encode() + b"\0")
    table_header = bytes([0x80 | len(TABLE_CLASS)]) + TABLE_CLASS.encode() + b"\0"
    pack = _U32.pack
    out += pack(count)
    written = 0
    for t in tables:
        width = len(t.fields)
        try:
            b = to_bytes(t.name)
            out += pack(len(b))
            out += b
            out += table_header
            out += _U32X2.pack(len(t.records), width)
            for f in t.fields:
                b = to_bytes(f)
                out += pack(len(b))
                out += b
            for i, rec in enumerate(t.records):
                if len(rec) != width:
                    problem = f"record {i} has {len(rec)} values for {width} fields"
                    raise InputError(None, problem, table=t.name)
                for v in rec:
                    b = to_bytes(v)
                    out += pack(len(b))
                    out += b
        except struct.error:  # a count or length beyond uint32: MRPT cannot hold it either
            raise InputError(None, "a string or count exceeds 4 GiB - 1", table=t.name) from None
        out += _END
        written += 1
        if len(out) > _FLUSH:
            write(bytes(out))
            out.clear()
    if written != count:
        raise ValueError(f"the stream announced {count} tables and holds {written}")
    out += _END
    write(bytes(out))


def inflate(
    data: bytes, path: str | None = None, limit: int = MAX_GUNZIP_SIZE, *, option: bool = False
) -> Iterator[bytes]:
    """Inflate a gzip file like zlib's ``gzread``, chunk by chunk, refusing more than ``limit``.

    Concatenated members are joined and trailing non-gzip bytes ignored, as
    ``gzread`` (hence MRPT's ``CFileGZInputStream``) does.  The error past
    ``limit`` comes as soon as the inflated bytes pass it; ``option`` names
    ``--max-size`` in it.
    """
    total = 0
    rest = data
    while True:
        d = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)  # gzip wrapper only
        tail = rest
        try:
            while not d.eof:
                chunk = d.decompress(tail, _CHUNK)
                tail = d.unconsumed_tail
                if not (chunk or tail or d.eof):  # zlib wants input that is not there
                    raise InputError(path, "not a valid gzip stream: unexpected end of file")
                total += len(chunk)
                if total > limit:
                    what = f"gzip stream inflates to more than {limit} bytes"
                    if option:
                        what += " (--max-size lifts the limit)"
                    raise InputError(path, what)
                if chunk:
                    yield chunk
        except zlib.error as e:
            raise InputError(path, f"not a valid gzip stream: {e}") from None
        rest = d.unused_data
        if rest[:2] != b"\x1f\x8b":
            return


def gunzip(data: bytes, path: str | None = None, *, limit: int = MAX_GUNZIP_SIZE) -> bytes:
    """The whole of :func:`inflate` at once (the reader streams it instead)."""
    return b"".join(inflate(bytes(data), path, limit))


def write_gzip(payload: bytes) -> bytes:
    """Byte-identical to zlib ``gzopen(path, "wb1")`` + ``gzwrite`` (``CFileGZOutputStream``).

    zlib's own gzip wrapper writes mtime 0 and XFL 4 (fastest) at level 1; the OS
    byte is zlib's compile-time OS_CODE, so it is pinned to 3 (Unix) as on MRPT's
    Linux builds, whatever platform we run on.
    """
    parts: list[bytes] = []
    z = GzipWriter(parts.append)
    z.write(payload)
    z.close()
    return b"".join(parts)


class GzipWriter:
    """:func:`write_gzip` as a stream: bytes in by :meth:`write`, gzip out to ``sink``.

    deflate's output does not depend on how its input is cut into calls (no
    flush until :meth:`close`), so the bytes are those of the one-shot call.
    """

    __slots__ = ("_head", "_sink", "_z")

    def __init__(self, sink: Callable[[bytes], object]) -> None:
        self._sink = sink
        self._z = zlib.compressobj(
            1, zlib.DEFLATED, 16 + zlib.MAX_WBITS, 8, zlib.Z_DEFAULT_STRATEGY
        )
        self._head: bytearray | None = bytearray()  # until the 10-byte header is patched

    def _out(self, data: bytes) -> None:
        if self._head is not None:
            self._head += data
            if len(self._head) < 10:
                return
            data, self._head = bytes(self._head), None
            data = data[:4] + b"\0\0\0\0\x04\x03" + data[10:]
        if data:
            self._sink(data)

    def write(self, data: bytes) -> None:
        self._out(self._z.compress(data))

    def close(self) -> None:
        self._out(self._z.flush())
