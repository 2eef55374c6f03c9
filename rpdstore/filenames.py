"""Robot names -> file names: the one place a name read from a file becomes a path.

Robot names come from legacy files and may hold anything MRPT accepts: ``/``,
``..``, ``:``, control bytes, a Windows device name.  :func:`deployment_names`
turns a set of names into distinct, safe file names that always stay inside the
target folder, deterministically (the same robots always get the same names).
"""

from __future__ import annotations

import hashlib
import unicodedata
from collections.abc import Iterable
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


def _tag(name: str) -> str:
    return hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:10]


def deployment_names(names: Iterable[str], suffix: str) -> dict[str, str]:
    """Robot name -> distinct safe file name ending in ``suffix``.

    Names that sanitise to the same stem (``a/b`` and ``a_b``), or stems equal
    but for case (case-insensitive file systems), or stems cut short, are told
    apart by a short hash of the robot name, so the outcome does not depend on
    the order of ``names``.
    """
    wanted = sorted(set(names))
    stems = {n: safe_stem(n) for n in wanted}
    count: dict[str, int] = {}
    for n in wanted:
        key = stems[n].lower()
        count[key] = count.get(key, 0) + 1
    out: dict[str, str] = {}
    for n in wanted:
        stem = stems[n]
        if count[stem.lower()] > 1 or stem != n:
            # Any stem that is not the name itself carries the hash too: then no
            # sanitised name can collide with another robot's verbatim one.
            stem = f"{stem}~{_tag(n)}"
        out[n] = stem + suffix
    return out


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
