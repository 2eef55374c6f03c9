"""Who is editing: the name given at login, and the same-site addresses a login returns to.

A name is what history shows as a changeset's ``actor``.  The token is shared
by the team, so a name is what a person says they are, not proof of it; it
only has to be legible and unambiguous in one line of history: trimmed,
Unicode NFC, inner runs of white space made one space, no control or format
characters (no line breaks, nor bidirectional overrides or zero-width
characters that could make history read wrongly), at most :data:`MAX_NAME`
characters.  No name at all gives :data:`ANONYMOUS`, the actor of the editor's
writes before names existed.
"""

from __future__ import annotations

import unicodedata
from urllib.parse import quote, urlsplit

from fastapi import Request

from rpdstore.server.editor.forms import FormError

#: The actor of a login that gave no name.
ANONYMOUS = "editor"
#: The longest name kept (a longer one is refused, not cut).
MAX_NAME = 64
# Cc control, Cf format (bidi overrides, zero-width), Zl/Zp line and paragraph
# separators, Cs lone surrogates: none belongs in a one-line name.
_REFUSED = {"Cc", "Cf", "Zl", "Zp", "Cs"}


def clean_name(text: str) -> str:
    """The name to keep for ``text`` as typed (:data:`ANONYMOUS` for none); a name that
    cannot be kept is a :class:`FormError`."""
    text = unicodedata.normalize("NFC", text).strip()
    if len(text.splitlines()) > 1:
        raise FormError("your name: one line")
    name = " ".join(text.split())  # a tab too: white space
    if any(unicodedata.category(c) in _REFUSED for c in name):
        raise FormError("your name: no control or format characters")
    if len(name) > MAX_NAME:
        raise FormError(f"your name: at most {MAX_NAME} characters ({len(name)} typed)")
    return name or ANONYMOUS


def local_path(text: str | None, default: str = "/") -> str:
    """``text`` if it is a path on this site (``/...``, not ``//host`` or ``/\\host``), else
    ``default``: where a login may send the browser back to, never elsewhere."""
    if not text or not text.startswith("/") or text.startswith(("//", "/\\")) or len(text) > 4000:
        return default
    if any(c.isspace() or unicodedata.category(c) == "Cc" or c == "\\" for c in text):
        return default
    parts = urlsplit(text)
    if parts.scheme or parts.netloc:
        return default
    # A fragment is the browser's, never sent: dropped, so that the query the login
    # adds (its banner) is not taken into it.
    return text.partition("#")[0] or default


def target_of(request: Request) -> str:
    """The address ``request`` was sent to, as sent (``%2F`` in a robot's name kept)."""
    raw = request.scope.get("raw_path")
    path = raw.decode("latin-1") if isinstance(raw, bytes) else quote(request.url.path)
    query = request.scope.get("query_string", b"").decode("latin-1")
    return local_path(path + ("?" + query if query else ""))


def referer_path(request: Request) -> str | None:
    """The page of this site a form was sent from (None: unknown, or another site's)."""
    referer = request.headers.get("referer")
    if not referer:
        return None
    parts = urlsplit(referer)
    if (
        f"{parts.scheme}://{parts.netloc}"
        != f"{request.url.scheme}://{request.headers.get('host')}"
    ):
        return None
    path = local_path(parts.path + ("?" + parts.query if parts.query else ""), "")
    return path or None
