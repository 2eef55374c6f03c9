"""The file boundary of the codec: bytes in, document out, and back.

Format detection (FORMAT.md §4.5), gzip, and the choice of reader or writer live
here and nowhere else.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from rpdstore.errors import InputError

from .binary import Format, detect_format, gunzip, read_binary, write_binary, write_gzip
from .document import LegacyDocument
from .reader import read_xml
from .writer import write_xml

FORMATS: tuple[Format, ...] = ("xml", "binary", "gzip")


@dataclass(frozen=True, slots=True)
class LegacyFile:
    """A legacy file as read: what MRPT would load from it, and where it came from."""

    path: str
    format: Format
    sha256: str
    size: int
    document: LegacyDocument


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
        raise InputError(p, "permission denied") from None
    except OSError as e:
        raise InputError(p, f"cannot read: {e.strerror}") from None


def decode(
    data: bytes, path: str | os.PathLike[str] | None = None
) -> tuple[Format, LegacyDocument]:
    """Detect the container and read it the way MRPT would."""
    fmt = detect_format(data)
    if fmt == "gzip":
        inner = gunzip(data, os.fspath(path) if path is not None else None)
        return fmt, read_binary(inner, os.fspath(path) if path is not None else None)
    if fmt == "binary":
        return fmt, read_binary(data, os.fspath(path) if path is not None else None)
    return fmt, read_xml(data, path)


def read_legacy(path: str | os.PathLike[str]) -> LegacyFile:
    data = read_bytes(path)
    fmt, doc = decode(data, path)
    return LegacyFile(os.fspath(path), fmt, hashlib.sha256(data).hexdigest(), len(data), doc)


def encode(doc: LegacyDocument, fmt: Format) -> bytes:
    """The bytes MRPT's writer for ``fmt`` produces (XML: see writer.py for our additions)."""
    if fmt == "xml":
        return write_xml(doc)
    if fmt == "binary":
        return write_binary(doc)
    if fmt == "gzip":
        return write_gzip(write_binary(doc))
    raise ValueError(f"unknown format {fmt!r}")
