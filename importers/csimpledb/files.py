"""The file boundary of the codec: bytes in, document out, and back.

Format detection (FORMAT.md §4.5), gzip, and the choice of reader or writer live
here and nowhere else.  Every read takes a :class:`ReadLimits` (None: the ones
in force, ``limits.current()``) and refuses a file past one with a one-line
:class:`InputError`.
"""

from __future__ import annotations

import hashlib
import os
import shlex
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from rpdstore.errors import InputError
from rpdstore.model import Fleet

from .binary import (
    Format,
    GzipWriter,
    detect_format,
    read_binary,
    read_gzip,
    write_binary,
    write_binary_to,
    write_gzip,
)
from .document import LegacyDocument, LegacyTable
from .limits import Budget, ReadLimits, resolve
from .mapping import FleetBuilder, document_to_fleet
from .reader import (
    FastPathScan,
    FastPathUnavailable,
    NeedsHugeTree,
    read_xml,
    read_xml_file,
    stream_tables,
)
from .writer import write_xml, write_xml_to

FORMATS: tuple[Format, ...] = ("xml", "binary", "gzip")
#: The first 16 bytes of every SQLite 3 database, an rpdstore store among them.
SQLITE_MAGIC = b"SQLite format 3\0"


@dataclass(frozen=True, slots=True)
class LegacySource:
    """Where legacy content came from: the file, its container and checksum."""

    path: str
    format: Format
    sha256: str
    size: int


@dataclass(frozen=True, slots=True)
class LegacyFile:
    """A legacy file as read: what MRPT would load from it, and where it came from."""

    source: LegacySource
    document: LegacyDocument

    @property
    def format(self) -> Format:
        return self.source.format

    @property
    def sha256(self) -> str:
        return self.source.sha256


def read_bytes(path: str | os.PathLike[str]) -> bytes:
    """The file's bytes, or a one-line InputError for a missing path, a folder, etc."""
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise InputError(p, "no such file") from None
    except IsADirectoryError:
        raise InputError(p, "is a directory, not a legacy RPD file") from None
    except PermissionError:
        if p.is_dir():  # opening a folder we may not read fails before EISDIR
            raise InputError(p, "folder cannot be listed: permission denied") from None
        raise InputError(p, "cannot be read: permission denied") from None
    except OSError as e:
        raise InputError(p, f"cannot read: {e.strerror}") from None


def container(head: bytes, path: str | os.PathLike[str] | None = None) -> Format:
    """The format of a file that starts with ``head``; an InputError for a SQLite database.

    A store passed where a legacy file belongs would otherwise be read as XML and
    fail on its binary bytes with MRPT's "WideChar" message, which says nothing.
    """
    if head.startswith(SQLITE_MAGIC):
        db = f"--db {shlex.quote(os.fspath(path))}" if path is not None else "--db"
        raise InputError(
            path,
            "is a SQLite database (an rpdstore store?), not a legacy CSimpleDatabase "
            f"file; open a store with {db}",
        )
    return detect_format(head)


def decode(
    data: bytes,
    path: str | os.PathLike[str] | None = None,
    *,
    limits: ReadLimits | None = None,
) -> tuple[Format, LegacyDocument]:
    """Detect the container and read it the way MRPT would (gzip inflated as it is read)."""
    lim = resolve(limits)
    fmt = container(data, path)
    where = os.fspath(path) if path is not None else None
    if fmt == "gzip":
        return fmt, read_gzip(data, where, limits=lim)
    if fmt == "binary":
        return fmt, read_binary(data, where, limits=lim)
    return fmt, read_xml(data, path, limits=lim)


_CHUNK = 1 << 22


def scan_file(path: str | os.PathLike[str]) -> tuple[LegacySource, FastPathScan]:
    """One streaming pass: checksum, container, and whether lxml may stream it."""
    p = Path(path)
    digest = hashlib.sha256()
    scan = FastPathScan()
    head = b""
    size = 0
    try:
        with p.open("rb") as f:
            while chunk := f.read(_CHUNK):
                if len(head) < 64:
                    head += chunk[:64]
                digest.update(chunk)
                scan.feed(chunk)
                size += len(chunk)
    except OSError:
        read_bytes(p)  # raises the one-line InputError for this kind of failure
        raise
    fmt = container(head, p) if size else "xml"
    return LegacySource(os.fspath(path), fmt, digest.hexdigest(), size), scan


def read_legacy(path: str | os.PathLike[str], *, limits: ReadLimits | None = None) -> LegacyFile:
    """Read a legacy file the way MRPT would; plain XML is streamed, not held in memory."""
    lim = resolve(limits)
    source, scan = scan_file(path)
    if source.format != "gzip":
        lim.check_size(path, source.size)
    if source.format == "xml" and source.size:
        return LegacyFile(source, read_xml_file(path, scan, limits=lim))
    _fmt, doc = decode(read_bytes(path), path, limits=lim)
    return LegacyFile(source, doc)


def read_fleet(
    path: str | os.PathLike[str],
    *,
    scanned: tuple[LegacySource, FastPathScan] | None = None,
    limits: ReadLimits | None = None,
) -> tuple[LegacySource, Fleet]:
    """Read a legacy file straight into the domain (the import path).

    Plain XML streams from lxml into a :class:`FleetBuilder`, so no document or
    tree of the whole file is ever held; anything else is read whole first.
    ``scanned`` is :func:`scan_file`'s result when the caller already has it.
    """
    lim = resolve(limits)
    source, scan = scanned or scan_file(path)
    if source.format != "gzip":
        lim.check_size(path, source.size)
    if source.format == "xml" and source.size and scan.fast:
        for huge in (False, True):
            builder = FleetBuilder(utf8=True)
            try:
                for table in stream_tables(path, Budget(lim, path), huge=huge):
                    builder.add(table)
                return source, builder.finish()
            except NeedsHugeTree:
                continue  # a text over libxml2's default limit: once more without it
            except FastPathUnavailable:
                break
    return source, document_to_fleet(read_legacy(path, limits=lim).document)


def encode(doc: LegacyDocument, fmt: Format) -> bytes:
    """The bytes MRPT's writer for ``fmt`` produces (XML: see writer.py for our additions)."""
    if fmt == "xml":
        return write_xml(doc)
    if fmt == "binary":
        return write_binary(doc)
    if fmt == "gzip":
        return write_gzip(write_binary(doc))
    raise ValueError(f"unknown format {fmt!r}")


def encode_to(
    tables: Iterable[LegacyTable], count: int, fmt: Format, write: Callable[[bytes], object]
) -> None:
    """:func:`encode` as a stream: ``count`` tables in map order, bytes handed to ``write``.

    ``count`` is what the binary formats announce up front (XML ignores it).
    """
    if fmt == "xml":
        write_xml_to(tables, write)
    elif fmt == "binary":
        write_binary_to(count, tables, write)
    elif fmt == "gzip":
        z = GzipWriter(write)
        write_binary_to(count, tables, z.write)
        z.close()
    else:
        raise ValueError(f"unknown format {fmt!r}")
