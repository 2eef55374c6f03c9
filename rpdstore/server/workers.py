"""``rpdstore serve --workers N``: N uvicorn worker processes on one listening socket.

uvicorn's supervisor starts each worker with ``multiprocessing``'s *spawn*: a
new interpreter that unpickles its configuration, app included.  The app is
therefore :class:`WorkerApp`, a small picklable recipe (store URL, token,
limits) that opens the store and builds the real app in the worker, when the
worker starts (its lifespan startup), never in the supervisor.

Each worker has its own change feed (``rpdstore.server.changes``): a commit
made through one worker, or by any other process, wakes the waiters of every
worker, since each watches the store itself.  ``--max-waiters`` is per worker.
"""

from __future__ import annotations

import signal
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import uvicorn
from uvicorn.supervisors.multiprocess import Multiprocess

from rpdstore.server._asgi import ASGIApp, Receive, Scope, Send

if TYPE_CHECKING:
    from rpdstore.server.limits import Limits
    from rpdstore.server.running import Stop


@dataclass
class WorkerApp:
    """The served app, rebuilt in each worker process from what can be pickled."""

    url: str
    host: str
    port: int
    token: str | None
    max_waiters: int
    limits: Limits
    revoked: Path | None = None  # the editor's logouts, shared by the workers
    _app: ASGIApp | None = field(default=None, repr=False, compare=False)

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_app": None}  # the open store stays in its process

    def build(self) -> ASGIApp:
        from rpdstore.server.app import asgi
        from rpdstore.store import open_store

        store = open_store(self.url)
        store.robots()  # a store that cannot be read: fail at startup, not per request
        return asgi(
            store,
            self.host,
            self.port,
            self.token,
            limits=self.limits,
            max_waiters=self.max_waiters,
            revoked=self.revoked,
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self._app is None:
            self._app = self.build()  # the first scope is the lifespan's: at startup
        await self._app(scope, receive, send)


class Supervisor(Multiprocess):
    """uvicorn's supervisor of the workers, telling ``stop`` which signal ended it."""

    def __init__(self, config: uvicorn.Config, sockets: list[socket.socket], stop: Stop) -> None:
        super().__init__(config, sockets)
        self.stop = stop

    def handle_int(self) -> None:
        self.stop.received = self.stop.received or signal.SIGINT
        super().handle_int()

    def handle_term(self) -> None:
        self.stop.received = self.stop.received or signal.SIGTERM
        super().handle_term()
