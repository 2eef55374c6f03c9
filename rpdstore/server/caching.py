"""The read routes' cache validators: which ETag an answer carries, and when 304 answers.

An answer's ETag moves exactly when the answer may have changed, so a fleet of
robots revalidating their settings costs one indexed lookup each and an edit
of one robot leaves every other robot's cached answers valid:

* ``"cN"``: an answer about a named robot (``?robot=NAME``): N is the newest
  changeset that touched the robot, the robot's write ETag (``GET
  /api/v1/robots/{robot}``, ``If-Match``);
* ``"sN"``: an answer about the selected robot (no ``?robot=``): N is the newest
  changeset that touched the selected robot or the selection, so a re-select
  moves it too; ``s`` keeps it from passing for a write ETag;
* ``"rN"``: the answers about the whole store (``/robots``, ``/history``,
  ``/changesets/N``): N is the store's revision.

The ``text/plain`` settings representation adds ``-text`` (``"c5-text"``): a
strong validator names one representation (RFC 9110 §8.8.3).  A compressed
answer's ETag is made weak on the way out (``rpdstore.server.transfer``).
"""

from __future__ import annotations

import re

#: What every run-time answer says to caches: keep it, but ask before using it.
NO_CACHE = "no-cache"
#: The suffix of the text/plain representation's validator.
TEXT = "-text"

# One element of an If-None-Match list: an entity-tag (RFC 9110 §8.8.3: etagc is
# %x21 / %x23-7E / obs-text, so a tag may hold a comma), or nothing, then a comma
# or the end.
_ELEMENT = re.compile(r'[ \t]*(?:(W/)?"([^"\x00-\x20\x7f]*)")?[ \t]*(?:,|\Z)')


def validator(revision: int, robot: str | None, *, text: bool = False) -> str:
    """The ETag of a run-time answer about ``robot`` (None: the selected robot)."""
    return f'"{"s" if robot is None else "c"}{revision}{TEXT if text else ""}"'


def entity_tags(header: str) -> list[tuple[bool, str]] | None:
    """The (weak, opaque-tag) pairs an If-None-Match lists; None for ``*``.

    A malformed list names nothing (an empty list): it matches no ETag, so the
    request is answered as if it had no condition.
    """
    if header.strip(" \t") == "*":
        return None
    out: list[tuple[bool, str]] = []
    pos = 0
    while pos < len(header):
        m = _ELEMENT.match(header, pos)
        if m is None or m.end() == pos:
            return []
        if m.group(2) is not None:
            out.append((m.group(1) is not None, f'"{m.group(2)}"'))
        pos = m.end()
    return out


def none_match(header: str | None, etag: str) -> str | None:
    """The ETag a 304 answers if ``If-None-Match: header`` matches ``etag``; None if not.

    Weak comparison (RFC 9110 §13.1.2): ``W/"c5"`` matches ``"c5"``.  The 304
    repeats the tag as the client holds it: a weak one is the compressed
    representation's, which the same content would be sent as again.  ``*``
    matches any current representation: the caller answers ``"*"`` only once
    it knows there is one.
    """
    if header is None:
        return None
    tags = entity_tags(header)
    if tags is None:
        return "*"
    opaque = etag.removeprefix("W/")
    for weak, tag in tags:
        if tag == opaque:
            return f"W/{opaque}" if weak else opaque
    return None
