"""The HTTP/1.1 protocol ``serve`` speaks: uvicorn's httptools protocol, its request head bounded.

httptools (llhttp, in C) parses requests, and uvicorn's protocol over it writes
answers, several times faster than h11 (pure Python): when a commit wakes a
fleet's long-polls, 1,000 answers went out in ~100 ms instead of ~200 ms
(``benchmarks/bench_fleet_http.py``).  But uvicorn's httptools protocol keeps
whatever request head it is sent: a client that never ends its headers would
grow the process without bound.  :class:`BoundedHttpTools` holds at most
:data:`HEAD_BUFFER` of an unfinished head, then answers 400 and closes, as
uvicorn does for h11 past ``h11_max_incomplete_event_size``.  A head that
ends within it but is over ``MAX_HEADER_BYTES``, or has too many headers, is
refused with 431 by ``limits.RequestLimits``.
"""

from __future__ import annotations

from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from rpdstore.server.limits import MAX_HEADER_BYTES

#: The most of an unfinished request head held, bytes: twice what RequestLimits
#: takes (MAX_HEADER_BYTES), so that a head just over it still ends, for its 431.
HEAD_BUFFER = 2 * MAX_HEADER_BYTES
TOO_LARGE = "Request line and headers too large."


class BoundedHttpTools(HttpToolsProtocol):
    """uvicorn's httptools protocol, holding at most HEAD_BUFFER of an unfinished head."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._in_head = True  # from a request's first byte to the end of its headers
        self._head = 0  # bytes of the current head received (over-counted, never under)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._in_head = True

    def on_headers_complete(self) -> None:
        self._in_head, self._head = False, 0
        super().on_headers_complete()

    def data_received(self, data: bytes) -> None:
        # Fed in pieces of at most HEAD_BUFFER (one, nearly always), so that a head
        # is measured within a piece of where it began, pipelined requests too.
        for start in range(0, len(data), HEAD_BUFFER):
            piece = data[start : start + HEAD_BUFFER]
            going = self._in_head  # a head was under way before this piece
            super().data_received(piece)
            if self.transport.is_closing():
                return
            if not self._in_head:
                continue
            # Still in a head: the one that was going, or one begun in this piece
            # (at most the piece's length of it).
            self._head = (self._head if going else 0) + len(piece)
            if self._head > HEAD_BUFFER:
                self.send_400_response(TOO_LARGE)
                return
