"""Waiting for changes: ``wait_for_change`` and ``watch()``, long-polls of ``/changes``.

A robot's module watches its robot and reads its settings again when a
revision comes.  In ``watch()``, a server that cannot be reached, or that
answers 502, 503 or 504 (a proxy, a busy or restarting server), is asked again
after its ``Retry-After``, else after ``backoff`` seconds, doubling up to
``max_backoff``: a module keeps watching.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from email.utils import parsedate_to_datetime
from typing import Any

from rpdstore.client.reads import ReadMethods
from rpdstore.client.transport import API, query
from rpdstore.errors import StoreError, UsageError

__all__ = ["MAX_WAIT", "WatchMethods"]

#: The longest a ``/changes`` long-poll may wait (the server's limit), seconds.
MAX_WAIT = 60.0
#: Statuses a proxy or a restarting server answers for a while: wait and ask again.
_TRANSIENT = frozenset({502, 503, 504})


def _retry_after(value: str | None) -> float | None:
    """A ``Retry-After`` header's wait in seconds (seconds or an HTTP date), None if unreadable."""
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        return max(0.0, parsedate_to_datetime(value).timestamp() - time.time())
    except (TypeError, ValueError):
        return None


class WatchMethods(ReadMethods):
    """The store's changes as they commit (:class:`RemoteStore`)."""

    def wait_for_change(self, since: int, wait: float = 30.0) -> int:
        """Block until the store moves past revision ``since`` (or ``wait`` s); the revision."""
        return int(self._changes(since, min(wait, MAX_WAIT), None)["revision"])

    def _changes(self, since: int, wait: float, robot: str | None) -> Any:
        path = "/changes" + query({"since": since, "wait": wait, "robot": robot})
        return self._get(path, cache=False, timeout=self._poll_timeout(wait))

    def _poll_timeout(self, wait: float) -> float | None:
        """A long-poll's timeout: its wait on top of the usual one (None: the usual)."""
        return wait + self.timeout if wait > 0 else None

    def watch(
        self, robot: str | None = None, *, since: int | None = None, wait: float = 30.0
    ) -> Iterator[int]:
        """Each new revision of ``robot`` (of the store, without one) as it commits.

        Long-polls ``/changes`` (``wait`` seconds a request, at most 60); from
        ``since``, else from the revision now (read here, before the first
        ``next()``).  A busy server's 503 waits its ``Retry-After``; a server
        that cannot be reached (restarting) is asked again after ``backoff``
        seconds, doubling up to ``max_backoff``: a module keeps watching.
        """
        if since is not None and since < 0:
            raise UsageError(f"since {since}: a revision is 0 or more")
        wait = max(0.0, min(wait, MAX_WAIT))
        robot = None if robot is None else self._as_stored(robot)  # the name /changes knows
        start = since if since is not None else int(self._changes(0, 0.0, robot)["revision"])
        return self._watching(robot, start, wait)

    def _watching(self, robot: str | None, since: int, wait: float) -> Iterator[int]:
        delay = self.backoff
        while True:
            url = f"{API}/changes" + query({"since": since, "wait": wait, "robot": robot})
            try:
                r = self._send("GET", url, timeout=self._poll_timeout(wait))
            except StoreError:  # no connection: the server may be restarting
                self.sleep(delay)
                delay = min(delay * 2, self.max_backoff)
                continue
            if r.status_code in _TRANSIENT:
                after = _retry_after(r.headers.get("retry-after"))
                self.sleep(delay if after is None else after)
                if after is None:
                    delay = min(delay * 2, self.max_backoff)
                continue
            if r.status_code != 200:
                raise self._error(r.status_code, self._message(r), url, UsageError)
            delay = self.backoff
            revision = int(self._json(r, url)["revision"])
            if revision != since:  # past it, or behind it: a store put back from a backup
                since = revision
                yield revision
