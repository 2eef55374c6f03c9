"""A module's ``config`` text read as MRPT reads it: the entries of ``settings_entry``.

MRPT hands each module its settings block as a ``CConfigFileMemory``; that and
``CConfigFile`` load the text into SimpleIni's ``CSimpleIniA`` and read values
with ``readString`` (MRPT ``libs/config/src/CConfigFile.cpp``,
``CConfigFileMemory.cpp``, ``simpleini/SimpleIni.h``, ``MRPT_SimpleIni.h``).
What that gives, and what :func:`entries` follows:

* Lines end at LF, CR or CR LF (``IsNewLineChar``); nothing else ends a line.
* A backslash right before a line end joins the next line to it (MRPT's
  preprocessing in ``MRPT_IniFileParser`` / ``config_parser``).
* Leading spaces and tabs are skipped.  A line whose first character then is
  ``;`` or ``#`` is a comment (``IsComment``).  There are no inline comments
  at this level, and a ``//`` line is a comment only because it has no ``=``.
* ``[name]`` starts a section; spaces around the name are dropped, anything
  after ``]`` is ignored, ``[]`` is the section of keys before any header.
  After the ``[`` SimpleIni skips line ends as well as blanks (``IsSpace``), so
  a ``[`` with nothing after it takes its name from the next non-blank line,
  whatever that line starts with (``;``, ``#`` or ``[`` included).
* ``key = value``: the key is everything before the first ``=`` with trailing
  whitespace dropped; the value everything after it, trimmed.  A line without
  ``=``, or with nothing before it, is ignored.
* Keys before any section header belong to the section ``""``.
* Names compare ASCII-case-insensitively (``SI_GenericNoCase``): ``[GPS]`` and
  ``[gps]`` are one section, ``Baud_Rate`` and ``baud_rate`` one key.
* A repeated key is not a list (``CSimpleIniA`` is built without MultiKey):
  the last value wins, under the first spelling of the key and section.
* ``readString`` cuts the value at the first ``//`` if a whitespace character
  precedes it (``"9600 // bps"``; ``"http://x"`` stays whole).
* SimpleIni reads C strings: nothing after a NUL exists.  A leading UTF-8 BOM
  is *not* skipped: MRPT 2's copy of ``CSimpleIniTempl::Load`` has no BOM
  handling, and 1.x's skips it only in UTF-8 mode, which the default-built
  ``MRPT_CSimpleIni()`` of ``CConfigFileMemory`` never sets.  The BOM is then
  the first character of the first line: a ``[header]`` there is no header
  (no ``=``: ignored) and a key there is named with it.

Where we differ, on purpose:

* ``readString`` keeps the whitespace before a cut ``//`` (``"9600 "``); every
  typed read (``read_int``, ``read_double``…) ignores it.  We drop it, so equal
  values compare equal in SQL.
* MRPT 2's preprocessing also expands ``@define``, ``${var}``, ``$eval{}`` and
  ``$env{}``.  We keep such values as written: ``$env{}`` depends on the
  machine the module runs on, and the raw text is what a fleet report compares.
* A ``[`` line without ``]`` makes SimpleIni file the keys after it under a
  section whose name runs on into the next key (a pointer bug): no read can
  name it (it holds a line end), so we leave those keys out until the next
  valid header.
* ``number`` is set only when the whole value is a decimal number; MRPT's
  ``atof`` would also read the prefix of ``"9600 baud"``.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Iterable
from typing import NamedTuple


class Entry(NamedTuple):
    """One key as MRPT reads it: the value of its last assignment."""

    line: int  # 1-based line (of the config text) of the value that wins
    section: str  # as first spelled; "" for keys before any header
    key: str  # as first spelled
    value: str
    number: float | None  # the value as a number, when it is exactly one


_NEWLINE = re.compile(r"\r\n|\r|\n")
_NUMBER_START = frozenset("0123456789+-.")
_NUMBER_END = frozenset("0123456789.")
_ASCII_LOWER = str.maketrans("ABCDEFGHIJKLMNOPQRSTUVWXYZ", "abcdefghijklmnopqrstuvwxyz")
#: C's isspace(): the characters before a ``//`` that make it a comment.
_C_SPACE = " \t\n\v\f\r"


def fold(name: str) -> str:
    """``name`` as SimpleIni compares it: ASCII letters lowered, nothing else."""
    return name.lower() if name.isascii() else name.translate(_ASCII_LOWER)


def number(value: str) -> float | None:
    """``value`` as a float if it is exactly a (finite) decimal number, else None."""
    # float() alone would also take "inf", "nan", "1_000", non-ASCII digits, and
    # trailing whitespace the value keeps ("1\v": only spaces and tabs are trimmed).
    if (
        not value
        or value[0] not in _NUMBER_START
        or value[-1] not in _NUMBER_END
        or not value.isascii()
        or "_" in value
    ):
        return None
    try:
        n = float(value)
    except ValueError:
        return None
    return n if math.isfinite(n) else None


def _lines(config: str) -> Iterable[tuple[int, str]]:
    """(line number, logical line) pairs, continuation lines joined."""
    nul = config.find("\0")
    if nul >= 0:
        config = config[:nul]
    raw = _NEWLINE.split(config) if "\r" in config else config.split("\n")
    if "\\" not in config:
        return enumerate(raw, 1)
    out: list[tuple[int, str]] = []
    pending: str | None = None
    start = 0
    last = len(raw) - 1
    for i, line in enumerate(raw):
        if pending is None:
            start, pending = i + 1, line
        else:
            pending += line
        # A backslash joins only when a line end follows it (not at the end of text),
        # so it must end this physical line, not what was joined so far: of two
        # backslashes before a line end only the second joins the next line, and the
        # first stays, even when that next line is empty (MRPT reads the text once).
        if line.endswith("\\") and i < last:
            pending = pending[:-1]
            continue
        out.append((start, pending))
        pending = None
    return out


Row = tuple[int, str, str, str, float | None]


@functools.lru_cache(maxsize=8192)
def parsed(config: str) -> tuple[Row, ...]:
    """:func:`rows`, memoised: a fleet's robots share most of their texts (copies of a
    model's, a profile's), and every write derives the rows of each text it writes."""
    return tuple(rows(config))


def rows(config: str) -> list[Row]:
    """:func:`entries` as plain tuples (the import writes ~10^6 of them)."""
    found: dict[tuple[str, str], Row] = {}
    sections: dict[str, str] = {}  # folded -> first spelling
    section, folded = "", ""
    lost = False  # after a "[" line without "]": keys no read can reach
    pending = False  # after a "[" alone on its line: the name is on the next non-blank one
    starts, ends, isfinite = _NUMBER_START, _NUMBER_END, math.isfinite
    for n, line in _lines(config):
        s = line.lstrip(" \t")
        if not s:
            continue
        first = s[0]
        if pending or first == "[":
            # SimpleIni skips blanks and line ends after "[" (IsSpace), then reads the
            # name up to "]" on that line; a line it reads so is never a comment or a key.
            body = s if pending else s[1:].lstrip(" \t")
            if not body:
                pending = True
                continue
            pending = False
            end = body.find("]")
            if end < 0:
                lost = True
                continue
            lost = False
            name = body[:end].rstrip(" \t")
            folded = fold(name)
            section = sections.setdefault(folded, name)
            continue
        if first == ";" or first == "#":
            continue
        key, eq, value = s.partition("=")
        if not eq or lost:
            continue
        key = key.rstrip(" \t")
        if not key:
            continue
        value = value.strip(" \t")
        if "//" in value:
            cut = value.find("//")
            if cut > 0 and value[cut - 1] in _C_SPACE:
                value = value[:cut].rstrip(_C_SPACE)
        slot = (folded, key.lower() if key.isascii() else fold(key))
        num = None
        if value and value[0] in starts:  # number(), inlined: this loop is the import's hot path
            try:
                num = float(value)
            except ValueError:
                pass
            else:
                if not (
                    isfinite(num) and value[-1] in ends and value.isascii() and "_" not in value
                ):
                    num = None
        old = found.get(slot)
        found[slot] = (n, section, key if old is None else old[2], value, num)
    return list(found.values())


def entries(config: str) -> list[Entry]:
    """The keys MRPT can read from ``config``, in order of first appearance."""
    return [Entry._make(r) for r in rows(config)]


def lookup(config: str, key: str, section: str | None = None) -> list[Entry]:
    """The entries for ``key`` (in ``section`` if given), compared as MRPT does."""
    want = fold(key.strip(" \t"))
    where = None if section is None else fold(section.strip(" \t"))
    return [
        e
        for e in entries(config)
        if fold(e.key) == want and (where is None or fold(e.section) == where)
    ]
