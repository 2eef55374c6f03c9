"""A name as one URL path segment or query value: the encoding client and server share.

A robot, module, alias or parameter name may hold any character, ``/`` and
(from a legacy file that is not UTF-8) bytes that only ``\\udcXX`` escapes
represent (``surrogateescape``).  It travels percent-encoded as UTF-8, those
bytes as themselves (``%FF``), and the server decodes it back exactly
(``rpdstore.server.names``).  No web framework is imported here: a robot's
client (``rpdstore.client``) needs httpx alone, not FastAPI.
"""

from __future__ import annotations

from urllib.parse import quote

from rpdstore.errors import UsageError

__all__ = ["quote_name"]


def quote_name(name: str) -> str:
    """``name`` as one path segment or query value (what ``rpdstore.server.names`` decodes).

    ``.`` and ``..`` go as ``%2E``: clients (httpx, browsers) resolve those
    segments away (RFC 3986 5.2.4) before the request leaves.  A surrogate that
    stands for no byte (``\\ud800``) names nothing, and cannot be sent.
    """
    try:
        raw = name.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:
        raise UsageError(
            f"name {name!r} holds a surrogate that stands for no byte: it names nothing"
        ) from None
    return "%2E" * len(name) if name in (".", "..") else quote(raw, safe="")
