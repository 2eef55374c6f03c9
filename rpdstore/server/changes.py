"""``GET /api/v1/changes``: wait until the store moves on."""

from __future__ import annotations

import asyncio
import time

from fastapi import FastAPI, Query
from fastapi.responses import Response

from rpdstore.server.names import JSON
from rpdstore.store import Store

API = "/api/v1"
#: The longest a /changes long-poll may wait, seconds.
MAX_WAIT = 60.0
#: How often a waiting long-poll looks at the store's revision, seconds.
POLL = 0.01


def add_change_routes(app: FastAPI, store: Store) -> None:
    """Mount ``/changes`` on ``app``."""

    @app.get(
        f"{API}/changes",
        summary="Wait (at most `wait` seconds) until the store moves past revision `since`",
    )
    async def changes(
        since: int = Query(default=0, ge=0),
        wait: float = Query(default=0.0, ge=0.0, le=MAX_WAIT),
    ) -> Response:
        deadline = time.monotonic() + wait
        rev = store.revision()
        while rev <= since and time.monotonic() < deadline:
            await asyncio.sleep(POLL)
            rev = store.revision()
        return JSON({"revision": rev, "changed": rev > since}, headers={"ETag": f'"r{rev}"'})
