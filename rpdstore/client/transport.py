"""Requests to ``rpdstore serve``: URLs, sending and retrying, remembered GETs, errors.

Names travel exactly (``rpdstore.server.names``): every path segment and query
value is percent-encoded here (``rpdstore.urlnames``), as UTF-8 with a legacy
name's ``\\udcXX`` bytes as themselves; httpx would encode query values as
strict UTF-8, and drop a ``.`` or ``..`` segment.

A GET that cannot reach the server is sent again (``retries`` times, after
``backoff`` seconds, doubling); a write is sent once.  GET answers are
remembered with their ``ETag`` (:mod:`rpdstore.client.cache`) and revalidated
with ``If-None-Match``: a 304 reuses the parsed answer.  An error answer is
rpdstore's error for its status (``NotFoundError`` for a 404...), one line.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any, Self

import httpx

from rpdstore.client.cache import Answer, AnswerCache
from rpdstore.errors import (
    ConflictError,
    NotFoundError,
    RpdstoreError,
    ShapeError,
    StaleError,
    StoreError,
    TokenError,
    UsageError,
)
from rpdstore.urlnames import quote_name

__all__ = ["API", "Transport", "query"]

API = "/api/v1"
_ERRORS: dict[int, type[RpdstoreError]] = {
    400: UsageError,
    401: TokenError,
    403: StoreError,  # a read-only server, as a store opened read_only=True
    404: NotFoundError,
    409: ConflictError,
    412: StaleError,
    422: ShapeError,
    428: UsageError,
    503: StoreError,
}


def query(params: Mapping[str, Any]) -> str:
    """``?k=v&...`` for the values that are not None (a list repeats its key)."""
    parts = []
    for key, value in params.items():
        for v in value if isinstance(value, list) else [value]:
            if v is not None:
                parts.append(f"{key}={quote_name(v) if isinstance(v, str) else v}")
    return "?" + "&".join(parts) if parts else ""


def _reason(e: httpx.TransportError, timeout: float | None) -> str:
    """Why a request got no answer, in a few lower-case words."""
    if isinstance(e, httpx.TimeoutException) and timeout is not None:
        return f"no answer within {timeout:g} s"
    text = (str(e).strip().splitlines() or [type(e).__name__])[0]
    if text.startswith("[Errno") and "]" in text:
        text = text.split("]", 1)[1].strip()
    return text[:1].lower() + text[1:]


class Transport:
    """The connection to the server at ``base_url`` (its options: :class:`RemoteStore`)."""

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8642",
        *,
        http: httpx.Client | None = None,
        token: str | None = None,
        timeout: float = 10.0,
        retries: int = 2,
        backoff: float = 0.25,
        max_backoff: float = 30.0,
        cache: int = 4096,
        actor: str | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._owned = http is None
        self.http = http if http is not None else httpx.Client(base_url=base_url, timeout=timeout)
        self.base_url = str(self.http.base_url).rstrip("/")
        self.token = token
        self.timeout = timeout
        self.retries = retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.actor = actor
        self.sleep = sleep
        self.cache = AnswerCache(cache)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._owned:
            self.http.close()

    def _send(
        self,
        method: str,
        url: str,
        *,
        headers: Mapping[str, str] | None = None,
        body: Mapping[str, Any] | None = None,
        timeout: float | None = None,
        retries: int = 0,
    ) -> httpx.Response:
        """One request; a connection error is sent again ``retries`` times, then one line.

        ``timeout``: this request's, when it is not the client's (a long-poll's).
        """
        wait = timeout if timeout is not None else self.timeout
        extra: dict[str, Any] = {} if timeout is None else {"timeout": timeout}
        sent = dict(headers or {})
        content = None
        if body is not None:  # JSON in ASCII: a name's \udcXX escapes travel as escapes
            content = json.dumps(body).encode("ascii")
            sent["Content-Type"] = "application/json"
        delay = self.backoff
        for attempt in range(retries + 1):
            try:
                return self.http.request(method, url, content=content, headers=sent, **extra)
            except httpx.TransportError as e:
                if attempt == retries:
                    raise StoreError(
                        f"cannot reach the rpdstore server at {self.base_url}: {_reason(e, wait)}"
                    ) from None
                self.sleep(delay)
                delay = min(delay * 2, self.max_backoff)
        raise AssertionError("unreachable")  # pragma: no cover

    def _error(
        self, status: int, message: str | None, url: str, bad_request: type[RpdstoreError]
    ) -> RpdstoreError:
        text = message or f"HTTP {status} from {self.base_url}{url}"
        cls = bad_request if status == 400 else _ERRORS.get(status, StoreError)
        # A 412 whose revisions cannot be read is still a conflict, if not a StaleError.
        return ConflictError(text) if cls is StaleError else cls(text)

    def _json(self, r: httpx.Response, url: str) -> Any:
        try:
            return r.json()
        except ValueError:  # a proxy's page, say: not the rpdstore server's answer
            raise StoreError(
                f"HTTP {r.status_code} from {self.base_url}{url}: the answer is not JSON"
            ) from None

    @staticmethod
    def _message(r: httpx.Response) -> str | None:
        try:
            return str(r.json()["error"])
        except (ValueError, KeyError, TypeError):
            return None

    def _get(self, path: str, *, cache: bool = True, timeout: float | None = None) -> Any:
        """The JSON answer to ``GET /api/v1{path}`` (remembered, revalidated by ETag)."""
        url = f"{API}{path}"
        known = self.cache.get(url) if cache else None
        headers = {"If-None-Match": known.etag} if known is not None else {}
        r = self._send("GET", url, headers=headers, timeout=timeout, retries=self.retries)
        if r.status_code == 304 and known is not None:
            answer = known
        else:
            value = self._json(r, url) if r.status_code == 200 else self._message(r)
            etag = r.headers.get("etag")
            answer = Answer(etag or "", r.status_code, value)
            if cache:
                self.cache.put(url, answer if etag else None)
        if answer.status != 200:
            raise self._error(answer.status, answer.value, url, UsageError)
        return answer.value
