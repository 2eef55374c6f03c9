"""Names as MRPT read them from legacy bytes: ``\\udcXX`` escapes, and what they stand for.

A legacy file's name that is not UTF-8 reaches Python as MRPT read it, each
byte that is not UTF-8 a ``\\udcXX`` surrogate (``surrogateescape``), and so
does such a name sent in a URL as its bytes.  The store never holds those
escapes (neither sqlite3 nor psycopg takes them): the importer decoded the
robot's bytes with the first of ``model.ENCODINGS`` that takes them all.
These functions map one to the other, and spell the escapes out for messages.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from rpdstore.model import ENCODINGS

_SURROGATE = re.compile(r"[\ud800-\udfff]")
#: How the importer decodes a robot's bytes that are not UTF-8 (model.ENCODINGS after it).
_LEGACY_CODECS = ENCODINGS[1:]


def has_surrogates(text: str) -> bool:
    """Whether ``text`` holds ``\\udcXX`` escapes: bytes that are not UTF-8 (surrogateescape)."""
    return not text.isascii() and _SURROGATE.search(text) is not None


def as_imported(params: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``params`` with their names holding bytes read as the importer read those bytes.

    A name holding ``\\udcXX`` escapes (as MRPT read it, or as it came in a URL)
    stands for bytes that are not UTF-8; the importer decoded such a robot's
    strings with the first of cp1252 and latin-1 that takes them all, so the
    store holds ``Café`` where MRPT read ``Caf\\udce9``.  One variant per codec
    that takes these bytes, in the importer's order, without repeats (none: a
    surrogate that is no byte).
    """
    out: list[dict[str, Any]] = []
    for codec in _LEGACY_CODECS:
        try:
            variant = {
                k: v.encode("utf-8", "surrogateescape").decode(codec)
                if isinstance(v, str) and has_surrogates(v)
                else v
                for k, v in params.items()
            }
        except UnicodeError:  # a byte cp1252 leaves undefined, or a lone surrogate
            continue
        if variant not in out:
            out.append(variant)
    return out


def printable(text: str) -> str:
    """``text`` with its ``\\udcXX`` escapes spelled out, as a message must be (it is
    printed, and sent as JSON); ``repr()`` does the same for the names a message quotes."""
    if not has_surrogates(text):
        return text
    return text.encode("utf-8", "backslashreplace").decode("utf-8")
