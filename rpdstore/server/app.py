"""The HTTP app: the read, change, write and editor routes over one store."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI

from rpdstore.server import problems
from rpdstore.server._asgi import ASGIApp
from rpdstore.server.auth import Auth
from rpdstore.server.changes import MAX_WAITERS, ChangeFeed, LongPolls, add_change_routes
from rpdstore.server.editor import add_editor_routes
from rpdstore.server.hosts import HostCheck, allowed_hosts
from rpdstore.server.limits import Limits, RequestLimits
from rpdstore.server.names import JSON, ExactNames
from rpdstore.server.profiles_api import add_profile_routes
from rpdstore.server.reads import add_read_routes
from rpdstore.server.transfer import Transfer
from rpdstore.server.writes import add_write_routes
from rpdstore.store import Store

API = "/api/v1"


def create_app(
    store: Store,
    token: str | None = None,
    *,
    max_waiters: int = MAX_WAITERS,
    revoked: Path | None = None,
) -> FastAPI:
    """The HTTP app over ``store`` (an open :class:`~rpdstore.store.Store`).

    ``token``: the bearer token writes need (None: the server is read-only);
    ``max_waiters``: the /changes long-polls it holds at once (more get 503);
    ``revoked``: the file where editor logouts are kept for every process and
    restart (None: in this process's memory).
    """
    feed = ChangeFeed(store, max_waiters=max_waiters)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        yield  # the feed starts with the first /changes request
        await feed.stop()

    app = FastAPI(
        title="rpdstore",
        summary="RPD_Server over HTTP: robot descriptors from the fleet store",
        version="1",
        openapi_url=f"{API}/openapi.json",
        docs_url=None,
        redoc_url=None,
        default_response_class=JSON,
        lifespan=lifespan,
        responses=problems.EVERY_ROUTE,
    )
    problems.install(app)
    app.add_middleware(ExactNames)
    app.add_middleware(Transfer)  # a HEAD drops the body gzip made
    # Outermost: a write wakes every long-poll at once, and each answer costs
    # what the layers in front of its route cost.
    app.add_middleware(LongPolls, feed=feed)
    auth = Auth(token, revoked=revoked) if token is not None else None
    # Before the reads: the robot resource /robots/{robot} takes the rest of the path.
    add_profile_routes(app, store, auth)
    add_read_routes(app, store)
    add_change_routes(app, feed)
    add_write_routes(app, store, auth)
    add_editor_routes(app, store, auth)
    app.state.auth = auth
    app.state.feed = feed
    return app


def asgi(
    store: Store,
    host: str,
    port: int,
    token: str | None = None,
    *,
    limits: Limits | None = None,
    max_waiters: int = MAX_WAITERS,
    revoked: Path | None = None,
) -> ASGIApp:
    """The app as served: wrapped in the Host check for ``host``:``port``, and outside
    that in the request ``limits`` (default :class:`Limits`), which answer first."""
    app = create_app(store, token, max_waiters=max_waiters, revoked=revoked)
    checked = HostCheck(app, allowed_hosts(host, port))
    return RequestLimits(checked, limits or Limits())
