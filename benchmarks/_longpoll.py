"""Many idle ``/changes`` long-polls, cheaply: the waiter client of the fleet-scale benchmark.

usage: python _longpoll.py PORT    (driven by :class:`Waiters`, one JSON object a line)

The benchmark starts this module as a process of its own on the client core
and speaks to it over a pipe.  The process holds W keep-alive connections to
``127.0.0.1:PORT``, each with one ``GET /api/v1/changes?since=REV&wait=60``
waiting, written by hand (no HTTP library: a waiter is a coroutine, a socket
and a few hundred bytes).  Each answer's complete arrival is stamped with
``time.time()`` before anything else is done with it, then the waiter asks
again with the revision it was given, as a robot's module would.

Connections are opened :data:`BATCH` at a time (far fewer than the server's
listen backlog), each batch once the last is connected and its requests sent.
Refusals (503 past ``serve --max-waiters``, with Retry-After), other statuses,
and broken connections are counted by kind and reported, never hidden.

Commands (JSON lines on stdin, one answer line each on stdout):

* ``{"op": "grow", "total": W, "since": REV}``: open waiters up to W in all;
* ``{"op": "woken", "revision": R, "timeout": S}``: once every waiter has an
  answer at revision R or later (or after S seconds), the arrival time of each
  waiter's first such answer;
* ``{"op": "stats"}``: waiters, requests waiting, errors, this process's CPU;
* ``{"op": "close"}``: close every connection and exit.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import resource
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from types import TracebackType
from typing import IO, Any

HOST = "127.0.0.1"
#: Each long-poll's wait, seconds (the server's most).
WAIT = 60
#: Connections opened at once while growing the crowd, and the pause between batches.
BATCH = 100
PAUSE = 0.02
#: Descriptors kept beside the waiters' (the interpreter, pipes, the store).
FD_MARGIN = 200


def raise_nofile() -> int:
    """Raise the soft RLIMIT_NOFILE to the hard limit (children inherit it); the new soft."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = hard if hard != resource.RLIM_INFINITY else max(soft, 65536)
    if soft != resource.RLIM_INFINITY and soft < want:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))
            soft = want
        except (ValueError, OSError):
            pass
    return int(soft)


def check_nofile(waiters: int) -> None:
    """Exit with a clear line if this process cannot hold ``waiters`` connections."""
    soft = raise_nofile()
    if soft != resource.RLIM_INFINITY and soft < waiters + FD_MARGIN:
        raise SystemExit(
            f"RLIMIT_NOFILE is {soft} (hard limit included): {waiters} waiters need "
            f"> {waiters + FD_MARGIN}; raise it (ulimit -Hn, LimitNOFILE=)"
        )


# -- the waiter process -------------------------------------------------------------------


class _Waiter:
    __slots__ = ("answers", "since")

    def __init__(self, since: int) -> None:
        self.since = since
        #: (arrival time.time(), revision) of every answer saying changed.
        self.answers: list[tuple[float, int]] = []


Answer = tuple[int, dict[bytes, bytes], bytes]
Conn = tuple[asyncio.StreamReader, asyncio.StreamWriter]


async def read_answer(reader: asyncio.StreamReader) -> Answer:
    """One HTTP/1.1 response: (status, headers with lower-case names, body)."""
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split(b" ", 2)[1])
    headers = {}
    for line in lines[1:]:
        if line:
            name, _, value = line.partition(b":")
            headers[name.strip().lower()] = value.strip()
    body = await reader.readexactly(int(headers.get(b"content-length", b"0")))
    return status, headers, body


class Crowd:
    """The waiters of one process, all on one event loop."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.waiters: list[_Waiter] = []
        self.tasks: set[asyncio.Task[None]] = set()
        self.writers: set[asyncio.StreamWriter] = set()
        self.errors: Counter[str] = Counter()
        #: Requests sent whose answer has not arrived.
        self.waiting = 0

    def request(self, since: int) -> bytes:
        return (
            f"GET /api/v1/changes?since={since}&wait={WAIT} HTTP/1.1\r\n"
            f"Host: {HOST}:{self.port}\r\n\r\n"
        ).encode()

    async def connect(self) -> Conn:
        reader, writer = await asyncio.open_connection(HOST, self.port)
        self.writers.add(writer)
        return reader, writer

    def drop(self, writer: asyncio.StreamWriter | None) -> None:
        if writer is not None:
            self.writers.discard(writer)
            writer.close()

    async def grow(self, total: int, since: int) -> None:
        failures = 0
        while len(self.waiters) < total and failures < max(total, BATCH):
            n = min(BATCH, total - len(self.waiters))
            conns = await asyncio.gather(
                *(self.connect() for _ in range(n)), return_exceptions=True
            )
            for conn in conns:
                if isinstance(conn, BaseException):
                    self.errors[f"connect: {type(conn).__name__}: {conn}"] += 1
                    failures += 1
                    continue
                waiter = _Waiter(since)
                self.waiters.append(waiter)
                task = asyncio.create_task(self.run(waiter, conn))
                self.tasks.add(task)
                task.add_done_callback(self.tasks.discard)
            await asyncio.sleep(PAUSE)

    async def run(self, waiter: _Waiter, conn: Conn | None) -> None:
        while True:
            try:
                if conn is None:
                    conn = await self.connect()
                reader, writer = conn
                writer.write(self.request(waiter.since))
                self.waiting += 1
                try:
                    status, headers, body = await read_answer(reader)
                finally:
                    self.waiting -= 1
                at = time.time()
            except (OSError, EOFError, asyncio.LimitOverrunError, ValueError) as e:
                self.errors[f"connection: {type(e).__name__}: {e}"] += 1
                self.drop(conn[1] if conn else None)
                conn = None
                await asyncio.sleep(1)
                continue
            if status == 200:
                answer = json.loads(body)
                revision = int(answer["revision"])
                if answer["changed"]:
                    waiter.answers.append((at, revision))
                waiter.since = revision
            else:
                self.errors[f"HTTP {status}: {body[:200].decode(errors='replace')}"] += 1
                await asyncio.sleep(float(headers.get(b"retry-after", b"1")))
            if headers.get(b"connection", b"").lower() == b"close":
                self.drop(conn[1])
                conn = None

    async def woken(self, revision: int, timeout: float) -> list[float]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(w.answers and w.answers[-1][1] >= revision for w in self.waiters):
                break
            await asyncio.sleep(0.005)
        times = []
        for w in self.waiters:
            first = next((at for at, rev in w.answers if rev >= revision), None)
            if first is not None:
                times.append(first)
        return times

    def stats(self) -> dict[str, Any]:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return {
            "waiters": len(self.waiters),
            "waiting": self.waiting,
            "errors": dict(self.errors),
            "cpu": usage.ru_utime + usage.ru_stime,
        }

    async def handle(self, cmd: dict[str, Any]) -> dict[str, Any]:
        op = cmd["op"]
        if op == "grow":
            await self.grow(int(cmd["total"]), int(cmd["since"]))
        elif op == "woken":
            return {"times": await self.woken(int(cmd["revision"]), float(cmd["timeout"]))}
        elif op == "close":
            for task in list(self.tasks):
                task.cancel()
            for writer in list(self.writers):
                self.drop(writer)
        return self.stats()


async def _serve(port: int) -> None:
    raise_nofile()
    crowd = Crowd(port)
    while True:
        line = await asyncio.to_thread(sys.stdin.readline)
        if not line:
            return
        cmd = json.loads(line)
        reply = await crowd.handle(cmd)
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()
        if cmd["op"] == "close":
            return


# -- the benchmark's side -----------------------------------------------------------------


class Waiters:
    """The waiter process (on ``core``), as the benchmark drives it."""

    def __init__(self, port: int, core: int | None = None) -> None:
        cmd = [sys.executable, str(Path(__file__).resolve()), str(port)]
        if core is not None and Path("/usr/bin/taskset").exists():
            cmd = ["taskset", "-c", str(core), *cmd]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.last: dict[str, Any] = {"waiters": 0, "waiting": 0, "errors": {}, "cpu": 0.0}

    def _ask(self, **cmd: Any) -> dict[str, Any]:
        stdin, stdout = self._pipes()
        stdin.write(json.dumps(cmd) + "\n")
        stdin.flush()
        line = stdout.readline()
        if not line:
            raise SystemExit(f"the waiter process ended (exit {self.proc.wait()})")
        reply: dict[str, Any] = json.loads(line)
        return reply

    def _pipes(self) -> tuple[IO[str], IO[str]]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        return self.proc.stdin, self.proc.stdout

    def grow(self, total: int, since: int) -> dict[str, Any]:
        """Waiters up to ``total`` in all, the new ones from revision ``since``; the stats."""
        self.last = self._ask(op="grow", total=total, since=since)
        return self.last

    def woken(self, revision: int, timeout: float = 10.0) -> list[float]:
        """Arrival times (``time.time()``) of each waiter's first answer at ``revision`` on."""
        times: list[float] = self._ask(op="woken", revision=revision, timeout=timeout)["times"]
        return times

    def stats(self) -> dict[str, Any]:
        self.last = self._ask(op="stats")
        return self.last

    def close(self) -> None:
        if self.proc.poll() is None:
            with contextlib.suppress(OSError, SystemExit):
                self.last = self._ask(op="close")
            self.proc.wait(timeout=30)

    def __enter__(self) -> Waiters:
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


if __name__ == "__main__":
    asyncio.run(_serve(int(sys.argv[1])))
