"""RPD_Server over HTTP: the run-time services as a read API (``rpdstore serve``).

One route per RPD_Server service, under ``/api/v1``; each takes ``?robot=NAME``
and answers for the selected robot without it, as RPD_Server did.  Every answer
carries an ``ETag`` made of the store's revision (its newest changeset), and a
request whose ``If-None-Match`` names the current one gets ``304 Not
Modified``.  ``GET /api/v1/changes?since=REV&wait=SECONDS`` returns as soon as
the store moves past ``REV`` (or after ``wait``): robots refresh their settings
without polling hard.

Handlers are ``async def`` and run the store's prepared queries inline: each is
tens of microseconds, less than a thread hop would cost.  The one middleware is
pure ASGI (:class:`HostCheck`).
"""

from __future__ import annotations

import asyncio
import errno
import signal
import socket
import threading
import time
from collections.abc import Awaitable, Callable, Iterable, Iterator, MutableMapping
from contextlib import contextmanager
from types import FrameType
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Query, Request
from fastapi.responses import JSONResponse, PlainTextResponse, Response

from rpdstore.errors import (
    ConflictError,
    ListenError,
    NotFoundError,
    RpdstoreError,
    ShapeError,
    StaleError,
    StoreError,
    UsageError,
)
from rpdstore.query import normal_alias
from rpdstore.server.auth import Auth
from rpdstore.server.editor import add_editor_routes
from rpdstore.server.writes import add_write_routes, robot_etag
from rpdstore.store import Store

if TYPE_CHECKING:
    import uvicorn

API = "/api/v1"
#: The longest a /changes long-poll may wait, seconds.
MAX_WAIT = 60.0
#: How often a waiting long-poll looks at the store's revision, seconds.
POLL = 0.01

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class HostCheck:
    """Refuse requests whose ``Host`` is not a name the server is bound as (DNS rebinding).

    Pure ASGI (no ``BaseHTTPMiddleware``): one header look-up per request.
    """

    def __init__(self, app: ASGIApp, hosts: Iterable[str]) -> None:
        self.app = app
        self.hosts = {h.lower().encode("latin-1") for h in hosts}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            host = next((v for k, v in scope["headers"] if k == b"host"), b"")
            if host.lower() not in self.hosts:
                body = b'{"error":"unexpected Host header (DNS rebinding is refused)"}'
                await send(
                    {
                        "type": "http.response.start",
                        "status": 421,
                        "headers": [
                            (b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                        ],
                    }
                )
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)


def allowed_hosts(host: str, port: int) -> list[str]:
    """The ``Host`` values a server bound to ``host``:``port`` answers to."""
    names = {host}
    if host in ("127.0.0.1", "localhost", "::1", "[::1]"):
        names |= {"127.0.0.1", "localhost", "[::1]"}
    out = []
    for n in names:
        if ":" in n and not n.startswith("["):
            n = f"[{n}]"  # an IPv6 literal, as browsers send it
        out.append(f"{n}:{port}")
        if port == 80:
            out.append(n)
    return out


def status_of(e: RpdstoreError) -> int:
    """The HTTP status of an error rpdstore raised on purpose."""
    if isinstance(e, StaleError):
        return 412
    if isinstance(e, NotFoundError):
        return 404
    if isinstance(e, ConflictError):
        return 409
    if isinstance(e, ShapeError):
        return 422
    if isinstance(e, StoreError):
        return 503
    return 400  # UsageError, EditError, InputError...


def _joints(values: list[str]) -> dict[int, float]:
    out: dict[int, float] = {}
    for v in values:
        dev, eq, value = v.partition("=")
        try:
            if not eq:
                raise ValueError
            out[int(dev)] = float(value)
        except ValueError:
            raise UsageError(f"joint {v!r}: expected DEVICE_ID=VALUE, e.g. joint=3=45") from None
    return out


def create_app(store: Store, token: str | None = None) -> FastAPI:
    """The HTTP app over ``store`` (an open :class:`~rpdstore.store.Store`).

    ``token``: the bearer token writes need (None: the server is read-only).
    """
    app = FastAPI(
        title="rpdstore",
        summary="RPD_Server over HTTP: robot descriptors from the fleet store",
        version="1",
        openapi_url=f"{API}/openapi.json",
        docs_url=None,
        redoc_url=None,
    )

    def tag() -> str:
        return f'"r{store.revision()}"'

    def answer(request: Request, make: Callable[[], Any], *, text: bool = False) -> Response:
        etag = tag()
        if request.headers.get("if-none-match") == etag:
            return Response(status_code=304, headers={"ETag": etag})
        try:
            body = make()
        except RpdstoreError as e:
            return JSONResponse({"error": str(e)}, status_code=status_of(e), headers={"ETag": etag})
        if text:
            return PlainTextResponse(body, headers={"ETag": etag})
        return JSONResponse(body, headers={"ETag": etag})

    Robot = Query(default=None, description="The robot; without it, the selected one.")
    read: dict[int | str, dict[str, Any]] = {
        304: {"description": "Not modified: the If-None-Match ETag is still current."},
        400: {"description": "A request that cannot be answered as asked (one line says why)."},
        404: {"description": "No such robot (or none selected), module, alias or parameter."},
        422: {"description": "A malformed request, or a malformed shape_2D."},
        503: {"description": "The store cannot be used (missing, behind head, busy)."},
    }

    @app.get(f"{API}/robot-name", summary="The selected robot (getRobotName)", responses=read)
    async def robot_name(request: Request) -> Response:
        return answer(request, lambda: {"robot": store.robot_name()})

    @app.get(f"{API}/robots", summary="The robots, in RPD_list order", responses=read)
    async def robots(request: Request) -> Response:
        return answer(request, lambda: {"robots": store.robots()})

    @app.get(
        f"{API}/params/{{name}}",
        summary="A global parameter or meta-parameter (getParam)",
        responses=read,
    )
    async def param(request: Request, name: str, robot: str | None = Robot) -> Response:
        return answer(
            request,
            lambda: {
                "robot": robot or store.robot_name(),
                "name": name,
                "value": store.get_param(name, robot),
            },
        )

    @app.get(
        f"{API}/settings/{{module}}/{{alias}}",
        summary="A module's settings block (getSettingsForModule); text/plain gives the .ini",
        responses=read,
    )
    async def settings(
        request: Request, module: str, alias: str, robot: str | None = Robot
    ) -> Response:
        if "text/plain" in request.headers.get("accept", ""):
            return answer(
                request, lambda: store.settings_for_module(module, alias, robot), text=True
            )
        return answer(
            request,
            lambda: {
                "robot": robot or store.robot_name(),
                "module": module,
                "alias": normal_alias(alias),
                "config": store.settings_for_module(module, alias, robot),
            },
        )

    @app.get(
        f"{API}/aliases/{{module}}",
        summary="A module's aliases (<module>:num_alias)",
        responses=read,
    )
    async def aliases(request: Request, module: str, robot: str | None = Robot) -> Response:
        def make() -> dict[str, Any]:
            names = store.aliases(module, robot)
            return {
                "robot": robot or store.robot_name(),
                "module": module,
                "num_alias": len(names),
                "aliases": names,
            }

        return answer(request, make)

    @app.get(f"{API}/shape", summary="The robot's 2D footprint (shape_2D)", responses=read)
    async def shape(request: Request, robot: str | None = Robot) -> Response:
        def make() -> dict[str, Any]:
            s = store.shape_2d(robot)
            return {"robot": robot or store.robot_name(), "x": list(s.x), "y": list(s.y)}

        return answer(request, make)

    @app.get(
        f"{API}/devices",
        summary="The robot's logical devices (all, or of one type)",
        responses=read,
    )
    async def devices(
        request: Request,
        robot: str | None = Robot,
        type: str | None = Query(default=None, description="Only devices of this type."),
    ) -> Response:
        def make() -> dict[str, Any]:
            found = (
                store.all_logical_devices(robot)
                if type is None
                else store.find_logical_devices_by_type(type, robot)
            )
            return {"robot": robot or store.robot_name(), "devices": [d.to_json() for d in found]}

        return answer(request, make)

    @app.get(
        f"{API}/devices/{{device_id}}/pose",
        summary="A device's pose in the robot frame, for joint values (joint=ID=VALUE)",
        responses=read,
    )
    async def pose(
        request: Request,
        device_id: int,
        robot: str | None = Robot,
        joint: list[str] = Query(default=[], description="ID=VALUE, repeatable."),  # noqa: B008
    ) -> Response:
        def make() -> dict[str, Any]:
            found = store.logical_device_pose(device_id, _joints(joint), robot)
            return {"robot": robot or store.robot_name(), **found.to_json()}

        return answer(request, make)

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
        return JSONResponse(
            {"revision": rev, "changed": rev > since}, headers={"ETag": f'"r{rev}"'}
        )

    @app.get(
        f"{API}/robots/{{robot:path}}",
        summary="Everything about one robot; its ETag is the robot's revision (for If-Match)",
        responses=read,
    )
    async def robot(request: Request, robot: str) -> Response:
        try:
            view = store.robot_view(robot)
        except RpdstoreError as e:
            return JSONResponse({"error": str(e)}, status_code=status_of(e))
        etag = robot_etag(view.revision)
        if request.headers.get("if-none-match") == etag:
            return Response(status_code=304, headers={"ETag": etag})
        return JSONResponse(view.to_json(), headers={"ETag": etag})

    @app.get(
        f"{API}/history",
        summary="Changesets, newest first (of one robot, if given)",
        responses=read,
    )
    async def history(
        request: Request,
        robot: str | None = Query(default=None, description="Only changesets touching it."),
        limit: int = Query(default=100, ge=1, le=10000),
    ) -> Response:
        return answer(
            request,
            lambda: {"changesets": [c.to_json() for c in store.history(robot)[:limit]]},
        )

    @app.get(
        f"{API}/changesets/{{changeset}}", summary="A changeset and what it changed", responses=read
    )
    async def changeset(request: Request, changeset: int) -> Response:
        def make() -> dict[str, Any]:
            shown = store.show(changeset)
            return {**shown.info.to_json(), "diff": shown.diff.lines()}

        return answer(request, make)

    auth = Auth(token) if token is not None else None
    add_write_routes(app, store, auth)
    add_editor_routes(app, store, auth)
    app.state.auth = auth
    return app


def asgi(store: Store, host: str, port: int, token: str | None = None) -> ASGIApp:
    """The app as served: wrapped in the Host check for ``host``:``port``."""
    return HostCheck(create_app(store, token), allowed_hosts(host, port))


# Starting and stopping (``rpdstore serve``).

#: The signals that stop the server: Ctrl-C, and what kill and systemd send.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def listen(host: str, port: int) -> socket.socket:
    """A socket bound to ``host``:``port`` (port 0: any free one), bound as uvicorn binds.

    ``serve`` binds before it prints anything or creates the token file, so a
    port in use is one line and nothing else; handing this very socket to
    uvicorn leaves no moment in which another process could take the port.
    """
    # As uvicorn's Config.bind_socket: IPv6 for an address with ':', and
    # SO_REUSEADDR so that a restart need not wait out the old connections'
    # TIME_WAIT (a port somebody listens on is still refused).
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
    except OSError as e:  # socket.gaierror too: a name that does not resolve
        sock.close()
        reason = e.strerror or str(e)
        fix = None
        if e.errno == errno.EADDRINUSE:
            fix = "stop the server on it or choose another --port (0: any free port)"
        raise ListenError(host, port, reason[:1].lower() + reason[1:], fix) from None
    return sock


class Stop:
    """What stopped the server: the first SIGINT or SIGTERM (:func:`stop_on_signals`)."""

    def __init__(self) -> None:
        self.received: signal.Signals | None = None
        self.server: uvicorn.Server | None = None

    def handle(self, signum: int, frame: FrameType | None) -> None:
        if self.received is None:
            self.received = signal.Signals(signum)
        if self.server is not None:
            self.server.should_exit = True


@contextmanager
def stop_on_signals() -> Iterator[Stop]:
    """Inside, SIGINT and SIGTERM stop the server (or keep it from starting), not the process.

    Python's defaults would end ``serve`` with a KeyboardInterrupt traceback
    (SIGINT) or kill it without a word (SIGTERM).  While uvicorn serves, its own
    handlers take over: it finishes the requests in flight, then raises the
    signal again, which lands here and is recorded.

    On leaving, the previous handlers come back, unless a signal was received:
    then the process is stopping, and these signals are ignored from there on,
    so that a second Ctrl-C pressed while it exits cannot kill it halfway (at
    interpreter shutdown Python puts SIGINT back to "kill", exit status 130).
    """
    stop = Stop()
    if threading.current_thread() is not threading.main_thread():
        yield stop  # only the main thread may set handlers (and gets signals)
        return
    previous = {s: signal.signal(s, stop.handle) for s in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if stop.received is None else signal.SIG_IGN)


def run(app: ASGIApp, sock: socket.socket, stop: Stop) -> None:
    """Serve ``app`` on the bound ``sock`` until a signal stops it (see :class:`Stop`)."""
    import uvicorn

    if stop.received is not None:
        return  # a signal came while starting: do not start
    server = uvicorn.Server(uvicorn.Config(_forced_stop_is_503(app, stop), log_level="warning"))
    stop.server = server
    server.run(sockets=[sock])
    if not server.started and stop.received is None:
        # Only a signal ends uvicorn's loop; this is a failure it has logged.
        raise RuntimeError("uvicorn stopped before it started serving (see its log above)")


_STOPPING = b'{"error":"the server was stopped"}'


def _forced_stop_is_503(app: ASGIApp, stop: Stop) -> ASGIApp:
    """``app``, whose requests cut short by a forced stop (a second Ctrl-C) end in a 503.

    asyncio then cancels every task still running: requests (a /changes
    long-poll), which uvicorn would log as 'Exception in ASGI application'
    tracebacks, and the lifespan task, which Starlette would report as a failed
    shutdown, with a traceback.  Neither is a failure: the stop was asked for.
    """

    def forced() -> bool:
        return stop.server is not None and stop.server.force_exit

    async def wrapped(scope: Scope, receive: Receive, send: Send) -> None:
        started = False

        async def tracked(message: Message) -> None:
            nonlocal started
            if message["type"] == "lifespan.shutdown.failed" and forced():
                return  # the cancellation below, not a failure of the app
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await app(scope, receive, tracked)
        except asyncio.CancelledError:
            if not forced():
                raise
            if scope["type"] == "http" and not started:
                headers = [(b"content-type", b"application/json"), (b"connection", b"close")]
                await send({"type": "http.response.start", "status": 503, "headers": headers})
                await send({"type": "http.response.body", "body": _STOPPING})

    return wrapped
