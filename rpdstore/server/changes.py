"""``GET /api/v1/changes``: long-polls that cost nothing while they wait.

One :class:`ChangeFeed` per server process learns of commits, from any process
(``rpdstore param set`` in a shell, another server, this one), and wakes the
waiters those commits concern; a waiter never touches the database:

* SQLite: one background task reads ``PRAGMA data_version`` on a connection of
  its own every :data:`CADENCE` seconds (a few microseconds; the number moves
  when another connection commits), whatever the number of waiters.  A store in
  a folder this user cannot write is opened ``immutable`` (``db/direct.py``):
  there the file's signature is watched instead.
* PostgreSQL: every changeset sends ``NOTIFY`` in its own transaction
  (``rpdstore.db.notify``); the feed ``LISTEN``\\ s on one connection, and reads
  again every :data:`RESYNC` seconds in case a notification was lost with a
  connection.

Whichever way it learns, the feed reads the new revision and which robots the
new changesets touched (one indexed query), keeps every robot's revision in
memory, and wakes the waiters on the store and on those robots only: a robot
module waiting with ``robot=`` is not woken by edits of the rest of the fleet.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import re
import sqlite3
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field

from rpdstore.db import direct, notify
from rpdstore.db.engine import sqlite_path
from rpdstore.errors import RpdstoreError, StoreError
from rpdstore.query import ROBOT_NAME
from rpdstore.server._asgi import ASGIApp, Receive, Scope, Send
from rpdstore.server.names import JSON, exact_query, query_arg
from rpdstore.server.problems import problem, status_of
from rpdstore.store import Store

if TYPE_CHECKING:
    import psycopg

API = "/api/v1"
PATH = f"{API}/changes"
#: The longest a /changes long-poll may wait, seconds.
MAX_WAIT = 60.0
#: How often the SQLite feed looks for commits, seconds (the wake-up latency).
CADENCE = 0.02
#: PostgreSQL: read again this often even without a notification, seconds.
RESYNC = 5.0
#: The waiters one process holds at most (``serve --max-waiters``).
MAX_WAITERS = 10_000
#: What a refused waiter is told to wait before it asks again, seconds.
RETRY_AFTER = 2
#: PostgreSQL: how long the feed's LISTEN connection may take to connect, seconds.
CONNECT_TIMEOUT = 10
#: The longest pause between attempts to reach a store that failed, seconds.
MAX_BACKOFF = 5.0

log = logging.getLogger("rpdstore.server")

Touched = Iterable[tuple[str, int]]


class TooManyWaiters(StoreError):
    """The process holds ``serve --max-waiters`` long-polls already (answered 503)."""

    def __init__(self, limit: int) -> None:
        super().__init__(
            f"this server holds {limit} waiting /changes requests already "
            f"(serve --max-waiters); retry in {RETRY_AFTER} s"
        )


class _SqliteWatch:
    """Commits to a SQLite store, noticed on a read connection of the feed's own."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.conn = self._open()

    def _open(self) -> sqlite3.Connection:
        conn = direct.open_current(self.path)
        # An immutable connection never sees another's commit: watch the file.
        self.signature = direct.signature(self.path) if direct.immutable(self.path) else None
        self.version = self._version(conn)
        return conn

    @staticmethod
    def _version(conn: sqlite3.Connection) -> int:
        return int(conn.execute("PRAGMA data_version").fetchone()[0])

    def moved(self) -> bool:
        """Whether anything committed since the last call (read before the data)."""
        if self.signature is not None:
            if not direct.changed(self.path, self.signature):
                return False
            self.conn.close()
            self.conn = self._open()
            return True
        version = self._version(self.conn)
        if version == self.version:
            return False
        self.version = version
        return True

    def read(self, since: int) -> tuple[int, Touched]:
        revision = int(self.conn.execute(notify.REVISION).fetchone()[0])
        touched = notify.TOUCHED.format(scope="+scope", p="?")
        return revision, self.conn.execute(touched, (since,)).fetchall()

    def close(self) -> None:
        self.conn.close()


class _PostgresWatch:
    """Commits to a PostgreSQL store, heard on one ``LISTEN`` connection."""

    def __init__(self, conn: psycopg.AsyncConnection[Any], schema: str, decode: Any) -> None:
        self.conn = conn
        self.schema = schema
        self.decode = decode

    @classmethod
    async def open(cls, store: Store) -> _PostgresWatch:
        import psycopg

        from rpdstore.db.engine import text_codec

        engine = store.engine()
        url = engine.url.set(drivername="postgresql").render_as_string(hide_password=False)
        conn = await psycopg.AsyncConnection.connect(
            url,
            autocommit=True,
            connect_timeout=CONNECT_TIMEOUT,
            # A connection cut without a word (a server's host gone) is found
            # within a minute, not after the kernel's retransmissions (~15 min).
            keepalives=1,
            keepalives_idle=30,
            keepalives_interval=10,
            keepalives_count=3,
        )
        # LISTEN before the first read: a commit in between is heard, not lost.
        await conn.execute(f"LISTEN {notify.CHANNEL}")
        cur = await conn.execute("SELECT current_schema()")
        row = await cur.fetchone()
        codec = text_codec(engine.dialect)
        return cls(conn, str(row[0]) if row else "", codec[1] if codec else None)

    async def wait(self, timeout: float) -> None:
        """Until this store's notification arrives (not another schema's), or ``timeout`` s."""
        async for n in self.conn.notifies(timeout=timeout):
            if n.payload.rpartition(":")[0] == self.schema:
                return

    async def read(self, since: int) -> tuple[int, Touched]:
        cur = await self.conn.execute(notify.REVISION)
        row = await cur.fetchone()
        revision = int(row[0]) if row else 0
        cur = await self.conn.execute(notify.TOUCHED.format(scope="scope", p="%s"), (since,))
        rows = await cur.fetchall()
        if self.decode is not None:
            return revision, [(self.decode(k), int(cs)) for k, cs in rows]
        return revision, [(k, int(cs)) for k, cs in rows]

    async def close(self) -> None:
        await self.conn.close()


class ChangeFeed:
    """The store's revision and every robot's, kept current by one task; the waiters."""

    def __init__(
        self, store: Store, *, cadence: float = CADENCE, max_waiters: int = MAX_WAITERS
    ) -> None:
        self.store = store
        self.cadence = cadence
        self.max_waiters = max_waiters
        self.revision = 0
        #: Robot name -> the newest changeset that touched it (absent: none).
        self.robots: dict[str, int] = {}
        #: Waiting futures by robot (None: any change of the store).
        self._waiting: dict[str | None, set[asyncio.Future[None]]] = {}
        self.waiters = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._task: asyncio.Task[None] | None = None
        #: What the task watches with (a connection of its own), once started.
        self.watch: _SqliteWatch | _PostgresWatch | None = None
        self._starting: asyncio.Lock | None = None

    # -- what the waiters see --------------------------------------------------------

    def current(self, robot: str | None) -> int:
        """The revision a waiter compares with ``since``: the store's, or ``robot``'s."""
        return self.revision if robot is None else self.robots.get(robot, 0)

    async def wait(self, since: int, timeout: float, robot: str | None = None) -> int:
        """The current revision (of ``robot``), once it is past ``since`` or after ``timeout``.

        An unknown ``robot`` raises NotFoundError, as every route does (a typo
        would otherwise wait forever); one removed while waiting wakes it.
        """
        await self.start()
        if robot is not None:
            # The robot as the store names it (a legacy name's \udcXX bytes
            # decoded as the importer did); one indexed query, before waiting.
            robot = self.store.get_param(ROBOT_NAME, robot)
        if self.current(robot) > since or timeout <= 0:
            return self.current(robot)
        if self.waiters >= self.max_waiters:
            raise TooManyWaiters(self.max_waiters)
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        bucket = self._waiting.setdefault(robot, set())
        bucket.add(future)
        self.waiters += 1
        try:
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(timeout):
                    await future
        finally:
            self.waiters -= 1
            bucket.discard(future)
            if not bucket and self._waiting.get(robot) is bucket:
                del self._waiting[robot]
        return self.current(robot)

    # -- learning of commits ---------------------------------------------------------

    def _apply(self, revision: int, touched: Touched) -> None:
        """Take in what moved; wake the waiters it concerns."""
        woken: list[str | None] = []
        moved = dict(touched)
        self.robots.update(moved)
        revision = max(revision, *moved.values()) if moved else revision
        if revision > self.revision:
            woken.append(None)
        self.revision = max(self.revision, revision)
        if len(moved) < len(self._waiting):
            woken += [r for r in moved if r in self._waiting]
        else:
            woken += [r for r in self._waiting if r is not None and r in moved]
        for key in woken:
            for future in self._waiting.pop(key, ()):
                if not future.done():
                    future.set_result(None)

    async def start(self) -> None:
        """Read the store once and start the watching task (once per event loop)."""
        loop = asyncio.get_running_loop()
        if self._loop is loop and self._task is not None and not self._task.done():
            return
        if self._starting is None or self._loop is not loop:
            self._starting, self._loop = asyncio.Lock(), loop
        async with self._starting:
            if self._task is not None and not self._task.done() and self._loop is loop:
                return
            try:
                watch = await self._open()
            except (sqlite3.Error, OSError, _postgres_errors()) as e:
                raise self._unusable(e) from None
            try:
                revision, touched = await self._read(watch, 0)
            except BaseException as e:
                await self._close(watch)
                if isinstance(e, sqlite3.Error | OSError | _postgres_errors()):
                    raise self._unusable(e) from None
                raise
            self.robots = {}
            self.revision = 0
            self._apply(revision, touched)
            self.watch = watch
            self._task = loop.create_task(self._run(watch), name="rpdstore change feed")

    def _unusable(self, e: Exception) -> StoreError:
        """The 503 for a store the feed cannot watch now (the route answers it)."""
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        return StoreError(f"store {self.store.display}: cannot watch it for changes: {reason}")

    async def stop(self) -> None:
        """Stop watching (the server is stopping)."""
        task, self._task = self._task, None
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def _open(self) -> _SqliteWatch | _PostgresWatch:
        path = sqlite_path(self.store.url)
        if path is not None:
            return _SqliteWatch(path)
        if self.store.engine().dialect.name == "postgresql":
            return await _PostgresWatch.open(self.store)
        raise StoreError(f"store {self.store.display}: /changes needs SQLite or PostgreSQL")

    @staticmethod
    async def _read(watch: _SqliteWatch | _PostgresWatch, since: int) -> tuple[int, Touched]:
        if isinstance(watch, _SqliteWatch):
            return watch.read(since)  # microseconds: not worth a thread hop
        return await watch.read(since)

    @staticmethod
    async def _close(watch: _SqliteWatch | _PostgresWatch) -> None:
        if isinstance(watch, _SqliteWatch):
            watch.close()
        else:
            await watch.close()

    async def _run(self, first: _SqliteWatch | _PostgresWatch) -> None:
        watch: _SqliteWatch | _PostgresWatch | None = first
        backoff = self.cadence
        try:
            while True:
                try:
                    if watch is None:
                        watch = self.watch = await self._open()
                        self._apply(*await self._read(watch, self.revision))
                    if isinstance(watch, _SqliteWatch):
                        await asyncio.sleep(self.cadence)
                        if not watch.moved():
                            continue
                    else:
                        await watch.wait(RESYNC)
                    self._apply(*await self._read(watch, self.revision))
                    backoff = self.cadence
                except (RpdstoreError, sqlite3.Error, OSError, _postgres_errors()) as e:
                    # The store went away for a moment (a PostgreSQL restart, a
                    # replaced file): try again, less and less often.
                    log.warning("change feed: %s (retrying in %.1f s)", e, backoff)
                    if watch is not None:
                        with contextlib.suppress(Exception):
                            await self._close(watch)
                    watch = None
                    await asyncio.sleep(backoff)
                    backoff = min(backoff * 2, MAX_BACKOFF)
        finally:
            if watch is not None:
                with contextlib.suppress(Exception):
                    await self._close(watch)


def _postgres_errors() -> type[Exception]:
    try:
        import psycopg
    except ImportError:
        return RpdstoreError
    return psycopg.Error


class Changes(BaseModel):
    revision: int = Field(
        description="The store's newest changeset; with robot: the newest that touched it."
    )
    changed: bool = Field(description="Whether revision is past since.")


def add_change_routes(app: FastAPI, feed: ChangeFeed) -> None:
    """Mount ``/changes`` on ``app``, answered from ``feed``."""

    @app.get(
        PATH,
        summary="Wait (at most `wait` seconds) until the store, or one robot, moves past `since`",
        response_model=Changes,
        responses={
            404: problem("No such robot."),
            503: problem("Too many waiters (see Retry-After), or the store cannot be used."),
        },
    )
    async def changes(
        request: Request,
        since: int = Query(default=0, ge=0, description="The revision the caller has."),
        wait: float = Query(default=0.0, ge=0.0, le=MAX_WAIT, description="Seconds, at most."),
        robot: str | None = Query(
            default=None, description="Wake only for changesets that touch this robot."
        ),
    ) -> Response:
        robot = query_arg(request, "robot", robot)
        try:
            revision = await feed.wait(since, wait, robot)
        except TooManyWaiters as e:
            return JSON(
                {"error": str(e)}, status_code=503, headers={"Retry-After": str(RETRY_AFTER)}
            )
        except RpdstoreError as e:
            return JSON({"error": str(e)}, status_code=status_of(e))
        return JSON(
            {"revision": revision, "changed": revision > since},
            headers={"Cache-Control": "no-store"},
        )


# -- the long-poll's own path ---------------------------------------------------------

_DIGITS = re.compile(r"[0-9]{1,18}")


def _plain_query(query: bytes) -> tuple[int, float, str | None] | None:
    """(since, wait, robot) of a /changes query FastAPI would accept as is; else None."""
    since, wait, robot = 0, 0.0, None
    seen: set[str] = set()
    for key, value in exact_query(query):
        if key in seen:
            return None
        seen.add(key)
        if key == "since" and _DIGITS.fullmatch(value):
            since = int(value)
        elif key == "wait" and value.isascii():
            try:
                wait = float(value)
            except ValueError:
                return None
            if not (math.isfinite(wait) and 0.0 <= wait <= MAX_WAIT):
                return None
        elif key == "robot" and value:
            robot = value
        else:
            return None  # for FastAPI to refuse (or take) as it does
    return since, wait, robot


class LongPolls:
    """Pure ASGI: ``GET /api/v1/changes`` answered straight from the feed.

    A write wakes every waiter at once, and each answer then costs what the
    stack in front of the route costs (FastAPI's parameter validation, the
    middleware): here it is a few lines.  A query FastAPI would refuse, or take
    differently, goes to the route (which has the spec and the 422s).  While it
    waits, a waiter also listens for its client leaving: a robot that went away
    does not hold a place (``--max-waiters``) for the rest of its ``wait``.
    """

    def __init__(self, app: ASGIApp, feed: ChangeFeed) -> None:
        self.app = app
        self.feed = feed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        asked = None
        if scope["type"] == "http" and scope["method"] == "GET" and scope["path"] == PATH:
            asked = _plain_query(scope.get("query_string", b""))
        if asked is None:
            await self.app(scope, receive, send)
            return
        since, wait, robot = asked
        # The wait runs in this task (a task of its own, and asyncio.wait, cost
        # two more loop turns per answer); a client leaving cancels it.
        this = asyncio.current_task()
        state = {"waiting": True, "left": False}

        def on_leaving(task: asyncio.Future[None]) -> None:
            if task.cancelled() or task.exception() is not None:
                return  # the request was refused meanwhile (RequestLimits): no disconnect
            if state["waiting"] and this is not None:
                state["left"] = True
                this.cancel()

        leaving = asyncio.ensure_future(_disconnected(receive))
        leaving.add_done_callback(on_leaving)
        error: RpdstoreError | None = None
        revision = 0
        try:
            revision = await self.feed.wait(since, wait, robot)
        except asyncio.CancelledError:
            if not state["left"]:
                raise  # the server cancels it: not ours to swallow
            return  # the client left: nobody to answer
        except RpdstoreError as e:
            error = e
        finally:
            state["waiting"] = False
            leaving.cancel()
        headers = [(b"content-type", b"application/json")]
        body: dict[str, object]
        if isinstance(error, TooManyWaiters):
            status, body = 503, {"error": str(error)}
            headers.append((b"retry-after", str(RETRY_AFTER).encode()))
        elif error is not None:
            status, body = status_of(error), {"error": str(error)}
        else:
            status, body = 200, {"revision": revision, "changed": revision > since}
            headers.append((b"cache-control", b"no-store"))
        data = json.dumps(body, separators=(",", ":")).encode("ascii")
        headers.append((b"content-length", str(len(data)).encode()))
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": data})


async def _disconnected(receive: Receive) -> None:
    """Until the client disconnects (a GET's empty body is read first)."""
    while (await receive())["type"] != "http.disconnect":
        pass
