"""Helpers shared by the HTTP benchmarks: servers on core 0, /proc readings, latency runs.

Linux only, as the benchmarks are: ``taskset`` pins the servers, ``/proc/PID``
gives their CPU time, RSS and open descriptors.
"""

from __future__ import annotations

import os
import random
import socket
import sqlite3
import statistics
import subprocess
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import IO

import httpx

#: The server's core and the clients' (the machine has two).
SERVER_CORE = 0
CLIENT_CORE = 1
#: What a server's log holds when it misbehaved.
TROUBLE = ("Too many open files", "Traceback", "ERROR", "Exception")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pinned(cmd: list[str], core: int) -> list[str]:
    """``cmd`` run on ``core`` only (with ``taskset`` where there is one)."""
    return ["taskset", "-c", str(core), *cmd] if Path("/usr/bin/taskset").exists() else cmd


def rpdstore_cli() -> str:
    """The ``rpdstore`` console script of the interpreter running the benchmark."""
    return str(Path(sys.executable).parent / "rpdstore")


def serve_cmd(db: str, port: int) -> list[str]:
    """The server under test: the real CLI, read-only (writes come from outside)."""
    return [rpdstore_cli(), "--db", db, "serve", "--port", str(port), "--read-only"]


def cpu_seconds(pid: int) -> float:
    """utime + stime of process ``pid``, seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_kb(pid: int) -> int:
    """VmRSS of process ``pid``, KiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for process {pid}")


def open_fds(pid: int) -> int:
    """How many file descriptors process ``pid`` holds (each client connection is one)."""
    return len(os.listdir(f"/proc/{pid}/fd"))


class Server:
    """A server process pinned to the server core, its output kept in ``log``.

    Ready once ``ready`` (a path) answers over HTTP, or, without one, once the
    port accepts a connection.  Stopped with SIGTERM on leaving the block.
    """

    def __init__(
        self,
        cmd: list[str],
        port: int,
        log: Path,
        ready: str | None = None,
        *,
        core: int | None = SERVER_CORE,
    ) -> None:
        self.cmd = cmd if core is None else pinned(cmd, core)
        self.port = port
        self.log = log
        self.ready = ready
        self.base = f"http://127.0.0.1:{port}"
        self._out: IO[bytes] | None = None
        self.proc: subprocess.Popen[bytes] | None = None
        #: SIGTERMs it took to stop (2: requests were still in flight after 3 s).
        self.signals = 0

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def __enter__(self) -> Server:
        self._out = self.log.open("wb")
        self.proc = subprocess.Popen(self.cmd, stdout=self._out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                self.stop()
                raise SystemExit(f"server exited with {self.proc.returncode}:\n{self.tail()}")
            try:
                if self.ready is None:
                    socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                else:
                    httpx.get(self.base + self.ready, timeout=2)
                return self
            except (OSError, httpx.HTTPError):
                time.sleep(0.1)
        self.stop()
        raise SystemExit(f"server {' '.join(self.cmd)} did not start:\n{self.tail()}")

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        """SIGTERM; a second one after a few seconds (rpdstore serve lets requests in flight
        finish, long-polls whose clients left included, unless signalled twice)."""
        if self.proc is not None and self.proc.poll() is None:
            for _ in range(2):
                self.proc.terminate()
                self.signals += 1
                try:
                    self.proc.wait(timeout=3)
                    break
                except subprocess.TimeoutExpired:
                    pass
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._out is not None:
            self._out.close()
            self._out = None

    def tail(self, lines: int = 30) -> str:
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        return "\n".join(text.splitlines()[-lines:])

    def trouble(self) -> str | None:
        """The end of the server's log, if it holds an error (EMFILE, a traceback ...)."""
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        return self.tail() if any(t in text for t in TROUBLE) else None


def settings_picks(db: Path, k: int, seed: int = 1) -> list[tuple[int, str, str, str]]:
    """``k`` random existing (robot id, robot, module, alias) of the SQLite store ``db``."""
    raw = sqlite3.connect(db)
    rows = raw.execute(
        "SELECT r.id, r.name, s.module, s.alias FROM module_settings s "
        "JOIN robot r ON r.id = s.robot_id"
    ).fetchall()
    raw.close()
    rnd = random.Random(seed)
    return [rnd.choice(rows) for _ in range(k)]


def settings_url(pick: tuple[int, str, str, str]) -> str:
    """rpdstore's settings route for a pick."""
    return f"/api/v1/settings/{pick[2]}/{pick[3]}?robot={pick[1]}"


def latency(client: httpx.Client, urls: list[str], pid: int) -> tuple[float, float, float]:
    """(p50 ms, p99 ms, server CPU ms per request) of sequential GETs of ``urls``."""
    for u in urls[:300]:
        client.get(u)
    times = []
    cpu0 = cpu_seconds(pid)
    for u in urls:
        t = time.perf_counter_ns()
        r = client.get(u)
        times.append(time.perf_counter_ns() - t)
        assert r.status_code == 200, (u, r.status_code, r.text)
    cpu = (cpu_seconds(pid) - cpu0) / len(urls)
    times.sort()
    return statistics.median(times) / 1e6, times[int(0.99 * len(times)) - 1] / 1e6, cpu * 1e3
