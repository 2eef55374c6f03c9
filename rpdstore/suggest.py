"""'Did you mean' for names a user mistyped: robots, modules, parameters, reports."""

from __future__ import annotations

import bisect
import difflib
from collections.abc import Iterable

#: How alike (difflib's ratio, 0..1) a candidate must be to be suggested.
CUTOFF = 0.6


#: Past this many candidates only the nearest in sorted order are compared (see
#: :func:`_nearby`): difflib over a 20,000-robot fleet took a second per miss.
COMPARED = 400


def _nearby(name: str, folded: list[str]) -> list[str]:
    """The candidates next to ``name`` in sorted order, forwards and backwards.

    A typo keeps either the start of a name (the forward neighbours share it) or
    its end (the neighbours of the reversed strings share that), so a few hundred
    of each side hold the likely matches.
    """
    if len(folded) <= COMPARED:
        return folded
    half = COMPARED // 4
    forward = sorted(folded)
    at = bisect.bisect_left(forward, name)
    backward = sorted(folded, key=lambda c: c[::-1])
    back_at = bisect.bisect_left([c[::-1] for c in backward], name[::-1])
    near = (
        forward[max(0, at - half) : at + half] + backward[max(0, back_at - half) : back_at + half]
    )
    return list(dict.fromkeys(near))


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
    wanted = name.casefold()
    found = difflib.get_close_matches(wanted, _nearby(wanted, list(by_folded)), n=1, cutoff=CUTOFF)
    return f"; did you mean {by_folded[found[0]]!r}?" if found else ""
