"""'Did you mean' for names a user mistyped: robots, modules, parameters, reports."""

from __future__ import annotations

import difflib
from collections.abc import Iterable

#: How alike (difflib's ratio, 0..1) a candidate must be to be suggested.
CUTOFF = 0.6


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """``"; did you mean 'Sancho'?"`` for the candidate closest to ``name``, else ``""``.

    Compared case-insensitively (``sancho`` finds ``Sancho``), so it suits names
    MRPT matches exactly (robots) as well as those it folds (keys, modules).  A
    candidate equal to ``name`` is never suggested: the caller looked it up already.
    """
    by_folded: dict[str, str] = {}
    for c in candidates:
        if c != name:
            by_folded.setdefault(c.casefold(), c)
    found = difflib.get_close_matches(name.casefold(), by_folded, n=1, cutoff=CUTOFF)
    return f"; did you mean {by_folded[found[0]]!r}?" if found else ""
