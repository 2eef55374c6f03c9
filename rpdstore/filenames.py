"""Robot names -> file names: the one place a name read from a file becomes a path.

Robot names come from legacy files and may hold anything MRPT accepts: ``/``,
``..``, ``:``, control bytes, a Windows device name.  :func:`deployment_names`
turns a set of names into distinct, safe file names that always stay inside the
target folder, deterministically (the same robots always get the same names).
"""

from __future__ import annotations

import hashlib
import unicodedata
from collections import Counter
from collections.abc import Iterable
from operator import itemgetter
from pathlib import Path

from rpdstore.errors import ExportError

# Windows device names, reserved with any extension and in any case.
_RESERVED = {
    "con", "prn", "aux", "nul",
    *(f"com{i}" for i in range(1, 10)),
    *(f"lpt{i}" for i in range(1, 10)),
}  # fmt: skip
_ALLOWED_PUNCT = set("-_.+@")
#: Bytes left for the stem, well under common 255-byte name limits with suffixes.
MAX_STEM_BYTES = 120


def safe_stem(name: str) -> str:
    """A file name stem for ``name``: letters, digits and ``-_.+@`` only, never empty.

    Anything else (separators, ``:``, spaces, control characters) becomes ``_``;
    leading dots and trailing dots or spaces go (no hidden files, no ``..``, and
    Windows would drop them); reserved device names get a trailing ``_``.
    """
    text = unicodedata.normalize("NFC", name)
    out = "".join(c if c.isalnum() or c in _ALLOWED_PUNCT else "_" for c in text)
    out = out.lstrip(".").rstrip(". ")
    if not out:
        out = "_"
    base, dot, rest = out.partition(".")
    if base.lower() in _RESERVED:
        out = f"{base}_{dot}{rest}"
    raw = out.encode("utf-8")
    if len(raw) > MAX_STEM_BYTES:
        out = raw[:MAX_STEM_BYTES].decode("utf-8", "ignore")
    return out


#: Hex digits of the first tag; a tag that still collides grows (order-independent).
_TAG = 10


def _tag(name: str, length: int) -> str:
    return hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:length]


def _simple_upper(s: str) -> str:
    """Per code point upper-casing, as NTFS's upcase table does (no ``ß`` -> ``SS``).

    Unicode's simple mapping: the full mapping where it is one character, else
    the titlecase one where that is (``ᾳ`` -> ``ᾼ``), else the character itself.
    """
    full = s.upper()
    if len(full) == len(s):  # no character maps to none: each mapped to one
        return full
    out = []
    for c in s:
        up = c.upper()
        if len(up) != 1:
            title = c.title()
            up = title if len(title) == 1 else c
        out.append(up)
    return "".join(out)


def _simple_lower(s: str) -> str:
    # Only U+0130 lowers to two characters; its simple mapping is the first, "i".
    full = s.lower()
    return full if len(full) == len(s) else "".join(c.lower()[0] for c in s)


def fold_keys(file_name: str) -> tuple[str, ...]:
    """The forms under which some file system takes two names for one file.

    Case-insensitive file systems compare case-folded or upper-cased names, the
    Windows ones code point by code point (NTFS's upcase table); macOS ones
    compare after normalising to NFD (APFS is normalisation-insensitive, HFS+
    stores NFD).  So: full case folding, full and simple upper-casing and simple
    lower-casing, each after NFC and after NFD, and NFKC case folding (``ﬁ``).
    Two names that agree in any of these are one file somewhere.
    """
    if file_name.isascii():  # every normal form is the name; simple and full case agree
        low, up = file_name.lower(), file_name.upper()
        return (low, up, up, low, low, up, up, low, low)
    keys = []
    for form in ("NFC", "NFD"):
        n = unicodedata.normalize(form, file_name)
        for fold in (str.casefold, str.upper, _simple_upper, _simple_lower):
            keys.append(unicodedata.normalize(form, fold(n)))
    nfkc = unicodedata.normalize("NFKC", file_name)
    keys.append(unicodedata.normalize("NFKC", nfkc.casefold()))
    return tuple(keys)


def _clashing(files: dict[str, str], cache: dict[str, tuple[str, ...]]) -> set[str]:
    """The robots whose file name is one file with another robot's under some key.

    ``cache`` holds the keys of names seen before (a name that did not change
    between rounds is not folded again).
    """
    robots = list(files)
    keys = []
    for r in robots:
        f = files[r]
        k = cache.get(f)
        if k is None:
            k = cache[f] = fold_keys(f)
        keys.append(k)
    out: set[str] = set()
    for i in range(len(keys[0]) if keys else 0):
        column = list(map(itemgetter(i), keys))
        if len(set(column)) == len(column):
            continue
        counts = Counter(column)
        out.update(r for r, k in zip(robots, column, strict=True) if counts[k] > 1)
    return out


def deployment_names(names: Iterable[str], suffix: str) -> dict[str, str]:
    """Robot name -> distinct safe file name ending in ``suffix``.

    Names that sanitise to the same stem (``a/b`` and ``a_b``), or to names one
    file system or another takes for one file (:func:`fold_keys`: ``s`` and
    ``ſ``, ``K`` and the Kelvin sign, NFC and NFD ``é``), or stems cut short,
    are told apart by a short hash of the robot name, so the outcome depends on
    the set of names only, never on their order.
    """
    wanted = sorted(set(names))
    stems = {n: safe_stem(n) for n in wanted}
    # Any stem that is not the name itself carries the hash: then no sanitised
    # name can be another robot's verbatim one.
    tags = {n: 0 if stems[n] == n else _TAG for n in wanted}
    cache: dict[str, tuple[str, ...]] = {}
    for n in _clashing({n: stems[n] + suffix for n in wanted}, cache):
        tags[n] = _TAG  # every one of a clash, not all but one: no name is favoured
    while True:
        out = {
            n: (f"{stems[n]}~{_tag(n, tags[n])}" if tags[n] else stems[n]) + suffix for n in wanted
        }
        clashing = _clashing(out, cache)
        if not clashing:
            return out
        if any(tags[n] >= 64 for n in clashing):  # two SHA-256 equal: never seen
            raise ExportError(f"robots {sorted(clashing)!r} get file names that collide")
        for n in clashing:
            tags[n] = min(64, tags[n] * 2) if tags[n] else _TAG


def inside(folder: Path, file_name: str) -> Path:
    """``folder / file_name``, refusing anything that would land elsewhere.

    A plain name only (no separators, not ``.`` or ``..``), and not a symbolic
    link: a deployment file is never written through a link out of ``folder``.
    """
    base = folder.resolve()
    target = base / file_name
    if target.parent != base or file_name in ("", ".", "..") or "/" in file_name:
        raise ExportError(f"{folder}: file name {file_name!r} would leave the folder")
    if target.is_symlink():
        raise ExportError(f"{target}: is a symbolic link; a deployment file must be a plain file")
    return target
