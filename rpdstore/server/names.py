"""Names in URLs exactly as the store holds them: any character, ``/`` and legacy bytes too.

A robot, module, alias or parameter name may hold ``/ ? # % & + ;``, spaces,
any Unicode, and (from a legacy file that is not UTF-8) bytes that only
``\\udcXX`` escapes represent (``surrogateescape``).  A client percent-encodes
every path segment and query value as UTF-8, with those bytes as themselves
(``%FF``).  Two things then stand between the request and the right answer:

- The ASGI server decodes the path before routing, ``%2F`` included, so
  ``/settings/a%2Fb/0`` would route as three segments; and it decodes bytes
  that are not UTF-8 to U+FFFD, so two legacy names could meet in one.
  :class:`ExactNames` re-decodes the path from ``raw_path``, leaving ``%2F``
  and ``%25`` escaped, and the ``name`` and ``rpath`` convertors decode those
  two inside the one parameter they belong to.
- Starlette parses the query string as UTF-8 with replacement: :func:`query_arg`
  parses it again, only when a value holds U+FFFD (a byte that was not UTF-8).

Answers carry such names out again: :class:`JSON` writes them as JSON's
``\\udcXX`` escapes (json.loads gives the same string back), :class:`Text`
as the original bytes.
"""

from __future__ import annotations

import json
import re
from typing import Any
from urllib.parse import parse_qsl, unquote

from fastapi import Request
from fastapi.responses import JSONResponse, PlainTextResponse
from starlette.convertors import Convertor, register_url_convertor

from rpdstore.server._asgi import ASGIApp, Receive, Scope, Send
from rpdstore.urlnames import quote_name as quote_name  # shared with the client; re-exported

#: A '%' not starting an escape stands for itself.
_LONE_PERCENT = re.compile(rb"%(?![0-9A-Fa-f]{2})")
#: Every escape but %2F ('/') and %25 ('%'), which stay escaped for the convertors.
_ESCAPE = re.compile(rb"%(?!2[fF]|25)([0-9A-Fa-f]{2})")
_SLASH = re.compile(r"%2f")


def exact_path(raw: bytes) -> str:
    """``raw_path`` decoded but for ``%2F`` and ``%25``; bytes not UTF-8 as ``\\udcXX``."""
    raw = _LONE_PERCENT.sub(b"%25", raw)
    decoded = _ESCAPE.sub(lambda m: bytes([int(m.group(1), 16)]), raw)
    return _SLASH.sub("%2F", decoded.decode("utf-8", "surrogateescape"))


class ExactNames:
    """Route on the path as sent: ``%2F`` inside a name is not a separator (pure ASGI)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            raw = scope.get("raw_path")
            if raw is not None and b"%" in raw:
                scope = dict(scope)
                scope["path"] = exact_path(raw.split(b"?", 1)[0])
        await self.app(scope, receive, send)


class _Name(Convertor[str]):
    """One path segment holding a name (``%2F`` and ``%25`` decoded here)."""

    regex = "[^/]+"

    def convert(self, value: str) -> str:
        return unquote(value, errors="surrogateescape") if "%" in value else value

    def to_string(self, value: str) -> str:
        return quote_name(value)


class _RestPath(_Name):
    """The rest of the path as one name: a robot whose name holds '/' sent unencoded too."""

    regex = ".*"


register_url_convertor("name", _Name())
register_url_convertor("rpath", _RestPath())


def exact_query(query: bytes) -> list[tuple[str, str]]:
    """A query string's (key, value) pairs as sent: UTF-8, other bytes as ``\\udcXX``."""
    text = query.decode("utf-8", "surrogateescape")
    return parse_qsl(text, keep_blank_values=True, errors="surrogateescape")


def query_arg(request: Request, name: str, value: str | None) -> str | None:
    """The query parameter ``name`` as sent (``value``: what Starlette parsed)."""
    if value is None or "\ufffd" not in value:
        return value
    # The last one, as Starlette's QueryParams (and so FastAPI) take it.
    return dict(exact_query(request.scope.get("query_string", b""))).get(name, value)


class JSON(JSONResponse):
    """JSON in ASCII: a name's ``\\udcXX`` bytes travel as JSON escapes, not as an error."""

    def render(self, content: Any) -> bytes:
        return json.dumps(
            content, ensure_ascii=True, allow_nan=False, separators=(",", ":")
        ).encode("ascii")


class Text(PlainTextResponse):
    """Text whose ``\\udcXX`` characters go out as the bytes they stand for."""

    def render(self, content: Any) -> bytes:
        if isinstance(content, str):
            return content.encode("utf-8", "surrogateescape")
        return bytes(super().render(content))
