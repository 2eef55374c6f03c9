"""How answers travel: gzip over 1 KB (their ETags made weak), and HEAD as GET without a body.

* Compression is Starlette's ``GZipMiddleware``.  A strong ETag names the exact
  bytes of one representation (RFC 9110 §8.8.3), and the gzip bytes are another
  one: so, as nginx does, a compressed answer's ETag becomes weak (``W/"c5"``),
  which ``If-None-Match`` still matches (weak comparison).  The robot resource
  and the writes under ``/api/v1/robots/`` go out uncompressed: their ETag is
  what ``If-Match`` sends back, and If-Match compares strongly (a weak tag
  would never match).
* FastAPI routes declare GET only; a HEAD runs the GET and sends its headers
  (Content-Length included) without the body, on every GET route.
"""

from __future__ import annotations

from starlette.datastructures import MutableHeaders
from starlette.middleware.gzip import GZipMiddleware

from rpdstore.server._asgi import ASGIApp, Message, Receive, Scope, Send

#: Smaller answers gain too little from gzip to pay for it.
MINIMUM_SIZE = 1000
#: Paths answered uncompressed: their strong ETags are the ones writes send back.
STRONG_ONLY = "/api/v1/robots/"


class Transfer:
    """Pure ASGI: gzip with weak ETags, and HEAD (see the module's docstring)."""

    def __init__(self, app: ASGIApp) -> None:
        self.plain = app
        self.gzip = GZipMiddleware(app, minimum_size=MINIMUM_SIZE, compresslevel=6)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.plain(scope, receive, send)
            return
        head = scope["method"] == "HEAD"
        if head:
            scope = dict(scope)
            scope["method"] = "GET"
        compress = _accepts_gzip(scope) and not str(scope.get("path", "")).startswith(STRONG_ONLY)
        if not compress and not head:
            await self.plain(scope, receive, send)  # the common case: nothing to change
            return

        async def sending(message: Message) -> None:
            if message["type"] == "http.response.start":
                if any(k == b"content-encoding" for k, _ in message.get("headers", ())):
                    _weaken(MutableHeaders(scope=message))
            elif head and message["type"] in ("http.response.body", "http.response.pathsend"):
                message = {"type": "http.response.body", "body": b"", **_more(message)}
            await send(message)

        await (self.gzip if compress else self.plain)(scope, receive, sending)


def _accepts_gzip(scope: Scope) -> bool:
    # As GZipMiddleware decides (it reads no q-values): it would compress.
    return any(k == b"accept-encoding" and b"gzip" in v for k, v in scope["headers"])


def _more(message: Message) -> dict[str, bool]:
    return {"more_body": True} if message.get("more_body") else {}


def _weaken(headers: MutableHeaders) -> None:
    """A compressed answer's headers: its ETag weak, ``Vary`` naming each header once."""
    etag = headers.get("etag")
    if etag is not None and not etag.startswith("W/"):
        headers["ETag"] = f"W/{etag}"
    vary = headers.getlist("vary")
    if vary:
        names = dict.fromkeys(v.strip() for line in vary for v in line.split(",") if v.strip())
        headers["Vary"] = ", ".join(names)
