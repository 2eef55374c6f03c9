"""How much a request may send, and for how long: its headers, its body, the body's time.

:class:`RequestLimits` is the outermost layer of the app as served (``asgi()``), so
it answers before the Host check, the routes and authentication run:

* more than ``max_headers`` request headers, or a request line and headers over
  ``max_header_bytes``: 431 (uvicorn's h11 parser, set to the same size, answers
  400 and closes the connection when such a block arrives in pieces: it buffers
  no more than that);
* a ``Content-Length`` over the body limit: 413 at once, the body never read;
* a body (chunked, or shorter than it said) counted as it arrives: 413 as soon as
  it passes the limit, with only what uvicorn buffers (64 KiB) read past it;
* a body still arriving ``body_timeout`` seconds after the request's headers: 408.

Every refusal is ``{"error": "<one line>"}`` (never the request's bytes) with
``Connection: close``: the server reads no more of a body it refused.  An answer
the app gives before reading the whole body (a route that takes none, the Host
check) closes the connection too, rather than leaving uvicorn to read and drop
the rest of an unbounded body.

Starlette's ``RequestBodyLimitMiddleware`` is not used: it counts only what the
app reads, so a route refusing a request first (401) answers before the limit
does, and its 413 is plain text without ``Connection: close``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
from dataclasses import dataclass
from typing import NoReturn

from rpdstore.errors import UsageError
from rpdstore.server._asgi import ASGIApp, Message, Receive, Scope, Send

KiB = 1024
MiB = 1024 * KiB
GiB = 1024 * MiB

#: Every request body but a bulk edit's, bytes (``serve --max-body``): a robot's
#: settings document is a few KiB.
MAX_BODY = 1 * MiB
#: ``POST /api/v1/edits``, bytes (``serve --max-bulk-body``): one bulk edit may
#: carry a settings document for many robots.
MAX_BULK_BODY = 16 * MiB
#: Request headers: a browser sends about 15; more is refused with 431.
MAX_HEADERS = 100
#: The request line and headers, bytes: a browser's request with the editor's
#: cookie is under 2 KiB; more is refused with 431.  h11's own default buffer.
MAX_HEADER_BYTES = 16 * KiB
#: Seconds from a request's headers to the end of its body: a client that sends
#: a Content-Length and stalls gets 408 instead of holding the request forever.
#: 1 MiB in 30 s is 35 KB/s, slower than any link a robot is managed over.
BODY_TIMEOUT = 30.0

#: The route whose body is limited by ``max_bulk_body``.
BULK = ("POST", "/api/v1/edits")

_CLOSE = (b"connection", b"close")


@dataclass(frozen=True)
class Limits:
    """What :class:`RequestLimits` allows (``rpdstore serve`` sets the body limits)."""

    max_body: int = MAX_BODY
    max_bulk_body: int = MAX_BULK_BODY
    max_headers: int = MAX_HEADERS
    max_header_bytes: int = MAX_HEADER_BYTES
    body_timeout: float = BODY_TIMEOUT

    def body_limit(self, scope: Scope) -> tuple[int, str]:
        """The body limit of the request ``scope``, and the ``serve`` option that sets it."""
        if (scope["method"], scope["path"]) == BULK:
            return self.max_bulk_body, "--max-bulk-body"
        return self.max_body, "--max-body"


_UNITS = {"": 1, "b": 1, "kib": KiB, "mib": MiB, "gib": GiB, "kb": 10**3, "mb": 10**6, "gb": 10**9}
_SIZE = re.compile(r"\s*(\d+)\s*([a-z]*)\s*", re.IGNORECASE)


def parse_size(option: str, text: str) -> int:
    """``text`` as bytes: ``1048576``, ``512KiB``, ``1MiB``, ``1GiB`` (also kB, MB, GB).

    A size that is not one, or 0, is a :class:`UsageError` naming ``option``.
    """
    m = _SIZE.fullmatch(text)
    unit = _UNITS.get(m.group(2).lower()) if m else None
    if m is None or unit is None:
        raise UsageError(
            f"{option} {text!r}: not a size; give bytes, or a number and KiB, MiB, GiB"
        )
    size = int(m.group(1)) * unit
    if size < 1:
        raise UsageError(f"{option} {text!r}: the limit must be at least 1 byte")
    return size


def format_size(size: int) -> str:
    """``size`` bytes as the limit's messages say it: ``1 MiB``, ``512 KiB``, ``1000 bytes``."""
    for unit, name in ((GiB, "GiB"), (MiB, "MiB"), (KiB, "KiB")):
        if size % unit == 0:
            return f"{size // unit} {name}"
    return f"{size} bytes"


def too_large(limit: int, option: str) -> str:
    """The 413's one line: the limit, and how the server's operator raises it."""
    what = "a bulk edit's body" if option == "--max-bulk-body" else "the request body"
    return f"{what} is larger than {format_size(limit)} (rpdstore serve {option})"


async def answer(send: Send, status: int, error: str) -> None:
    """Send ``{"error": error}`` with ``status``, and close the connection after it."""
    body = json.dumps({"error": error}).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        _CLOSE,
    ]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def _header_bytes(scope: Scope) -> int:
    """The size of the request line and headers as sent (give or take the version)."""
    line = len(scope["method"]) + len(scope.get("raw_path", b"")) + len(scope["query_string"])
    return line + 12 + sum(len(name) + len(value) + 4 for name, value in scope["headers"])


def _framing(headers: list[tuple[bytes, bytes]]) -> tuple[int | None, bool]:
    """(Content-Length, whether the body is chunked), as h11 has already checked them."""
    length: int | None = None
    chunked = False
    for name, value in headers:
        if name == b"content-length" and value.strip().isdigit():
            length = int(value)
        elif name == b"transfer-encoding":
            chunked = True  # h11 accepts only chunked; it wins over a Content-Length
    return (None if chunked else length), chunked


class RequestLimits:
    """Refuse headers and bodies over :class:`Limits` before the app sees them (pure ASGI)."""

    def __init__(self, app: ASGIApp, limits: Limits) -> None:
        self.app = app
        self.limits = limits

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = scope["headers"]
        if len(headers) > self.limits.max_headers:
            await answer(send, 431, f"more than {self.limits.max_headers} request headers")
            return
        if _header_bytes(scope) > self.limits.max_header_bytes:
            size = format_size(self.limits.max_header_bytes)
            await answer(send, 431, f"the request line and headers are larger than {size}")
            return
        limit, option = self.limits.body_limit(scope)
        length, chunked = _framing(headers)
        if length is not None and length > limit:
            await answer(send, 413, too_large(limit, option))
            return
        if not chunked and not length:
            await self.app(scope, receive, send)  # no body: nothing to count or wait for
            return
        deadline = asyncio.get_running_loop().time() + self.limits.body_timeout
        body = _Body(receive, send, limit, too_large(limit, option), deadline, self.limits)
        # _Refused: the 413 or 408 is sent; or the app had started its own answer,
        # which uvicorn cuts short, closing the connection.
        with contextlib.suppress(_Refused):
            await self.app(scope, body.receive, body.send)


class _Refused(Exception):
    """Raised into the app from ``receive``: the body is refused (the answer is sent)."""


class _Body:
    """One request's body as the app receives it: counted, timed, refused past its limits."""

    def __init__(
        self,
        receive: Receive,
        send: Send,
        limit: int,
        too_large: str,
        deadline: float,
        limits: Limits,
    ) -> None:
        self._receive = receive
        self._send = send
        self.limit = limit
        self.too_large = too_large
        self.deadline = deadline
        self.timeout = limits.body_timeout
        self.received = 0
        self.complete = False  # the last of the body has arrived
        self.started = False  # the app's answer has started
        self.refused = False  # our 413 or 408 went out: the app's answer is dropped

    async def receive(self) -> Message:
        if self.refused:
            return {"type": "http.disconnect"}
        if self.complete:  # a long-poll waiting for the client to go: no deadline
            return await self._receive()
        try:
            async with asyncio.timeout_at(self.deadline):
                message = await self._receive()
        except TimeoutError:
            await self._refuse(408, f"the request body did not arrive within {self.timeout:g} s")
        if message["type"] == "http.request":
            self.received += len(message.get("body", b""))
            if self.received > self.limit:
                await self._refuse(413, self.too_large)
            self.complete = not message.get("more_body", False)
        return message

    async def send(self, message: Message) -> None:
        if self.refused:
            return  # the app answering the exception it got from receive()
        if message["type"] == "http.response.start":
            self.started = True
            if not self.complete:
                # Answered before the body was read: close rather than let uvicorn
                # read (and drop) the rest of it, however long it is.
                headers = list(message.get("headers", []))
                if _CLOSE not in headers:
                    message = {**message, "headers": [*headers, _CLOSE]}
        await self._send(message)

    async def _refuse(self, status: int, error: str) -> NoReturn:
        if not self.started:
            self.refused = True
            await answer(self._send, status, error)
        raise _Refused(error)
