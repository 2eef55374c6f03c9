"""Starting and stopping the server (``rpdstore serve``): the socket, signals, uvicorn."""

from __future__ import annotations

import asyncio
import errno
import logging
import signal
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import TYPE_CHECKING

from rpdstore.errors import ListenError
from rpdstore.server._asgi import ASGIApp, Message, Receive, Scope, Send

if TYPE_CHECKING:
    import uvicorn

log = logging.getLogger("rpdstore.server")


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
    # IPPROTO_TCP, not 0: asyncio sets TCP_NODELAY on the sockets it accepts
    # only when the listener's protocol says TCP (base_events._set_nodelay).
    # Without it, Nagle's algorithm held every answer ~40 ms for the client's
    # delayed ACK (benchmarks/bench_http.py: settings p50 44 ms -> 2 ms).
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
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


#: Seconds an idle keep-alive connection stays open.
KEEP_ALIVE = 5
#: Connections the kernel queues before they are accepted (uvicorn's default).
BACKLOG = 2048
#: File descriptors kept for everything but client connections: the store's files
#: or PostgreSQL connections, logs, the event loop's own.
FD_RESERVE = 64


def max_connections() -> int | None:
    """How many connections the server takes at once: the descriptor limit less FD_RESERVE.

    None where there is no such limit (unlimited, or Windows, which has no
    RLIMIT_NOFILE).  Raise it with ``ulimit -n`` or systemd's ``LimitNOFILE=``.
    """
    try:
        import resource
    except ImportError:  # Windows
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return None
    return max(soft - FD_RESERVE, soft // 2)


def raise_fd_limit(wanted: int) -> int | None:
    """Raise this process's file-descriptor soft limit towards ``wanted`` (never past hard).

    The soft limit is 1024 on most systems: a server holding thousands of
    /changes long-polls needs one descriptor for each.  Raising it to the hard
    limit needs no privilege (nginx's worker_rlimit_nofile, Go's runtime do the
    same); the workers of ``--workers`` inherit it.  Returns the soft limit now
    (None: no limit, or none to read, as on Windows).
    """
    try:
        import resource
    except ImportError:  # Windows: no such limit
        return None
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return None
    if soft >= wanted:
        return int(soft)
    target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
    if target > soft:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        except (ValueError, OSError):  # macOS caps it lower (kern.maxfilesperproc)
            return int(soft)
        return int(target)
    return int(soft)


def reserve_descriptors(connections: int, *, warn: bool = True) -> None:
    """Raise the descriptor limit for ``connections`` clients; say so if the hard limit holds fewer.

    ``serve`` calls it before it prints "serving": the warning then comes
    before anything else, however soon a signal follows.
    """
    wanted = connections + 2 * FD_RESERVE
    limit = raise_fd_limit(wanted)
    if warn and limit is not None and limit < wanted:
        log.warning(
            "rpdstore serve: the open-file limit (%d) holds fewer connections than "
            "--max-waiters asks (%d); past it clients get 503: raise the hard limit "
            "(ulimit -Hn, systemd's LimitNOFILE=)",
            limit,
            connections,
        )


def run(
    app: ASGIApp,
    sock: socket.socket,
    stop: Stop,
    *,
    workers: int = 1,
    connections: int = 0,
) -> None:
    """Serve ``app`` on the bound ``sock`` until a signal stops it (see :class:`Stop`).

    ``workers`` > 1: that many worker processes (``app`` must then be a
    picklable :class:`~rpdstore.server.workers.WorkerApp`); ``connections``:
    the connections each should be able to hold (the descriptor limit is raised
    to allow them, where the hard limit lets it).
    """
    import uvicorn

    from rpdstore.server.protocol import BoundedHttpTools

    if stop.received is not None:
        return  # a signal came while starting: do not start
    reserve_descriptors(connections, warn=False)  # serve said it already, before "serving"
    config = uvicorn.Config(
        # A worker's own uvicorn handles its signals; _forced_stop_is_503 is
        # for the one process that holds ``stop``.
        app if workers > 1 else _forced_stop_is_503(app, stop),
        workers=workers,
        # A worker whose store cannot be opened (WorkerApp builds the app at
        # startup) must fail its startup, not be taken for an app without one.
        lifespan="on",
        log_level="warning",
        # httptools (C), an unfinished request head bounded as h11 bounds it
        # (protocol.py); a finished one is measured by RequestLimits (431), as
        # is the header count.
        http=BoundedHttpTools,
        # An idle keep-alive connection is closed after KEEP_ALIVE seconds
        # (uvicorn's default, stated): reconnecting is cheap, idle sockets pile up.
        timeout_keep_alive=KEEP_ALIVE,
        # Connections (or requests) at once; past it a request gets 503.  Kept
        # under the process's file-descriptor limit, so that a crowd of clients
        # meets a 503 rather than the store failing to open its files.  uvicorn
        # has no timeout on reading a request's headers: a connection that never
        # finishes them holds its place until it closes (a proxy in front, such
        # as nginx's client_header_timeout, where clients are not trusted).
        limit_concurrency=max_connections(),
        # Connections the kernel queues before accept(): a fleet reconnecting at
        # once after a restart (Linux caps it at net.core.somaxconn).
        backlog=BACKLOG,
        # Requests in flight at SIGINT/SIGTERM finish however long they take:
        # each is bounded already (a /changes long-poll by its wait, a body by
        # RequestLimits' timeout), a second Ctrl-C cuts them short with a 503,
        # and uvicorn's deadline would cancel them with tracebacks instead.
        timeout_graceful_shutdown=None,
        # One process serves until stopped: never exit after N requests.
        limit_max_requests=None,
        # X-Forwarded-* are not read: nothing here uses the client's address,
        # and each request would pay for the middleware that rewrites it.
        proxy_headers=False,
    )
    if workers > 1:
        from rpdstore.server.workers import Supervisor

        Supervisor(config, [sock], stop).run()
        return
    server = uvicorn.Server(config)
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
