"""``rpdstore serve`` as a real process: a port in use, and stopping on SIGINT / SIGTERM."""

from __future__ import annotations

import asyncio
import signal
import socket
import subprocess
import sys
import threading
import time
from importlib.resources import files
from pathlib import Path

import httpx
import pytest

from rpdstore import open_store
from rpdstore.errors import ListenError
from rpdstore.server import listen

SAMPLE = Path(str(files("rpdstore.data").joinpath("sample.db")))
IN_USE = "address already in use; stop the server on it or choose another --port (0: any free port)"


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "s.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
    return path


def serve_cmd(db: Path, token_file: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "rpdstore", "--db", str(db), "serve",
            "--token-file", str(token_file), *args]  # fmt: skip


def held_port(family: socket.AddressFamily, host: str) -> tuple[socket.socket, int]:
    """A port somebody listens on (as another server would)."""
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.bind((host, 0))
    sock.listen()
    return sock, sock.getsockname()[1]


def test_a_port_in_use_is_one_line_before_anything_else(db: Path, tmp_path: Path) -> None:
    token_file = tmp_path / "token"
    held, port = held_port(socket.AF_INET, "127.0.0.1")
    with held:
        done = subprocess.run(
            serve_cmd(db, token_file, "--port", str(port)),
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert done.returncode == 1, done
    assert done.stdout == ""
    assert done.stderr.splitlines() == [f"error: cannot listen on 127.0.0.1:{port}: {IN_USE}"]
    assert not token_file.exists()


def test_a_port_in_use_on_ipv6_names_the_address_in_brackets(db: Path, tmp_path: Path) -> None:
    try:
        held, port = held_port(socket.AF_INET6, "::1")
    except OSError:
        pytest.skip("no IPv6 loopback here")
    with held:
        done = subprocess.run(
            serve_cmd(db, tmp_path / "token", "--host", "::1", "--port", str(port)),
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert done.returncode == 1, done
    assert done.stderr.splitlines() == [f"error: cannot listen on [::1]:{port}: {IN_USE}"]


def test_listen_binds_as_uvicorn_does() -> None:
    with listen("127.0.0.1", 0) as sock:
        assert sock.family == socket.AF_INET
        assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR)
        port = sock.getsockname()[1]
        sock.listen()
        with pytest.raises(ListenError) as info:
            listen("127.0.0.1", port)
        assert (info.value.host, info.value.port) == ("127.0.0.1", port)
        assert info.value.reason == "address already in use"
    try:
        six = listen("::1", 0)
    except ListenError:
        return  # no IPv6 loopback here
    with six:
        assert six.family == socket.AF_INET6


def test_accepted_connections_send_at_once() -> None:
    """asyncio (so uvicorn) sets TCP_NODELAY on what the listener accepts only when it
    is an IPPROTO_TCP socket; without it every answer waited ~40 ms (Nagle)."""

    async def accepted_nodelay() -> int:
        seen: list[int] = []

        def accept(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            sock = writer.get_extra_info("socket")
            seen.append(sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        with listen("127.0.0.1", 0) as sock:
            server = await asyncio.start_server(accept, sock=sock)
            port = sock.getsockname()[1]
            _, writer = await asyncio.open_connection("127.0.0.1", port)
            while not seen:
                await asyncio.sleep(0.01)
            writer.close()
            server.close()
        return seen[0]

    assert asyncio.run(accepted_nodelay()) != 0


class Server:
    """``rpdstore serve --port 0`` in a child process, answering HTTP."""

    def __init__(self, db: Path, token_file: Path, *args: str) -> None:
        self.proc = subprocess.Popen(
            serve_cmd(db, token_file, "--port", "0", *args),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert self.proc.stdout is not None
        self.first = self.proc.stdout.readline()
        assert self.first.startswith("serving "), (self.first, self.proc.stderr)
        # "serving S on http://127.0.0.1:PORT/api/v1 (Ctrl-C stops)": the port bound
        self.base = self.first.split(" on ", 1)[1].split("/api/v1", 1)[0]
        deadline = time.monotonic() + 30
        while True:
            try:
                httpx.get(f"{self.base}/api/v1/robots").raise_for_status()
                return
            except httpx.TransportError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def stopped(self) -> tuple[int, str, str]:
        """(exit code, the rest of stdout, stderr) once it ends."""
        try:
            out, err = self.proc.communicate(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode, out, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_it_in_one_line_with_exit_0(
    db: Path, tmp_path: Path, sig: signal.Signals
) -> None:
    server = Server(db, tmp_path / "token")
    server.proc.send_signal(sig)
    code, out, err = server.stopped()
    assert "Traceback" not in out + err
    assert err == ""
    assert out.splitlines()[-1] == f"rpdstore serve: stopped ({sig.name})"
    assert code == 0


def long_poll(base: str, got: list[httpx.Response], wait: float) -> threading.Thread:
    """A /changes long-poll waiting in the server (the store will not move)."""

    def ask() -> None:
        got.append(httpx.get(f"{base}/api/v1/changes?since=999&wait={wait}", timeout=30))

    thread = threading.Thread(target=ask, daemon=True)
    thread.start()
    time.sleep(0.3)  # let it reach the server
    return thread


def test_sigterm_lets_a_request_in_flight_finish(db: Path, tmp_path: Path) -> None:
    server = Server(db, tmp_path / "token")
    got: list[httpx.Response] = []
    thread = long_poll(server.base, got, wait=1.5)
    server.proc.send_signal(signal.SIGTERM)
    code, out, err = server.stopped()
    thread.join(10)
    assert [r.status_code for r in got] == [200]
    assert got[0].json()["changed"] is False
    assert (code, err) == (0, "")
    assert out.splitlines()[-1] == "rpdstore serve: stopped (SIGTERM)"


def test_a_second_ctrl_c_cuts_requests_short_with_a_503_and_no_traceback(
    db: Path, tmp_path: Path
) -> None:
    server = Server(db, tmp_path / "token")
    got: list[httpx.Response] = []
    thread = long_poll(server.base, got, wait=30)
    server.proc.send_signal(signal.SIGINT)
    time.sleep(0.3)
    server.proc.send_signal(signal.SIGINT)  # do not wait for the long-poll
    code, out, err = server.stopped()
    thread.join(10)
    assert [r.status_code for r in got] == [503]
    assert got[0].json() == {"error": "the server was stopped"}
    assert "Traceback" not in out + err
    assert (code, err) == (0, "")
    assert out.splitlines()[-1] == "rpdstore serve: stopped (SIGINT)"


def children(pid: int) -> list[int]:
    """The processes ``pid`` started (Linux)."""
    return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc (Linux)")
def test_workers_each_wake_their_waiters_on_a_commit_from_another_process(
    db: Path, tmp_path: Path
) -> None:
    server = Server(db, tmp_path / "token", "--workers", "2")
    workers = [c for c in children(server.proc.pid) if "spawn_main" in _cmdline(c)]
    assert len(workers) == 2
    since = httpx.get(f"{server.base}/api/v1/changes").json()["revision"]
    got: list[httpx.Response] = []

    def ask() -> None:
        # A new connection each: the kernel hands them to both workers.
        got.append(httpx.get(f"{server.base}/api/v1/changes?since={since}&wait=30", timeout=40))

    threads = [threading.Thread(target=ask) for _ in range(12)]
    for thread in threads:
        thread.start()
    time.sleep(1.0)
    cli = [sys.executable, "-m", "rpdstore", "--db", str(db), "param", "set", "wheels", "4",
           "-r", "Sancho"]  # fmt: skip
    subprocess.run(cli, check=True, capture_output=True)
    for thread in threads:
        thread.join(40)
    assert [r.json() for r in got] == [{"revision": since + 1, "changed": True}] * 12
    server.proc.send_signal(signal.SIGTERM)
    code, out, err = server.stopped()
    assert "Traceback" not in out + err
    assert code == 0 and out.splitlines()[-1] == "rpdstore serve: stopped (SIGTERM)"
    assert not any(Path(f"/proc/{w}").exists() and _cmdline(w) for w in workers)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return ""


def test_max_waiters_answers_503_and_leaves_the_other_routes_alone(
    db: Path, tmp_path: Path
) -> None:
    server = Server(db, tmp_path / "token", "--max-waiters", "2")
    got: list[httpx.Response] = []
    held = [long_poll(server.base, got, wait=3) for _ in range(2)]
    refused = httpx.get(f"{server.base}/api/v1/changes?since=999&wait=3")
    assert refused.status_code == 503
    assert int(refused.headers["retry-after"]) > 0
    assert "serve --max-waiters" in refused.json()["error"]
    assert httpx.get(f"{server.base}/api/v1/robot-name").status_code == 200
    for thread in held:
        thread.join(10)
    assert [r.status_code for r in got] == [200, 200]
    server.proc.send_signal(signal.SIGINT)
    assert server.stopped()[0] == 0


@pytest.mark.skipif(not Path("/proc/self/limits").exists(), reason="reads /proc (Linux)")
def test_serve_raises_its_descriptor_limit_for_its_waiters(db: Path, tmp_path: Path) -> None:
    import resource

    _soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    wanted = 5000
    if hard != resource.RLIM_INFINITY and hard < wanted + 128:
        pytest.skip(f"the hard descriptor limit ({hard}) leaves nothing to raise")
    server = Server(db, tmp_path / "token", "--max-waiters", str(wanted))
    line = next(
        x for x in Path(f"/proc/{server.proc.pid}/limits").read_text().splitlines()
        if x.startswith("Max open files")
    )  # fmt: skip
    assert int(line.split()[3]) >= wanted
    server.proc.send_signal(signal.SIGINT)
    assert server.stopped()[0] == 0


def test_help_does_not_import_the_server() -> None:
    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from rpdstore.cli import app\n"
        "for args in (['--help'], ['serve', '--help']):\n"
        "    assert CliRunner().invoke(app, args).exit_code == 0\n"
        "print(sorted({'fastapi', 'starlette', 'uvicorn', 'rpdstore.server'} & set(sys.modules)))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"


def test_a_long_poll_whose_client_left_frees_its_place(db: Path, tmp_path: Path) -> None:
    server = Server(db, tmp_path / "token", "--max-waiters", "1")
    host, port = server.base.removeprefix("http://").split(":")
    gone = socket.create_connection((host, int(port)))
    gone.sendall(f"GET /api/v1/changes?since=999&wait=60 HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n"
                 .encode())  # fmt: skip
    time.sleep(0.3)
    assert httpx.get(f"{server.base}/api/v1/changes?since=999&wait=1").status_code == 503
    gone.close()  # the robot went away: its place is free, not held for 60 s
    deadline = time.monotonic() + 10
    while (r := httpx.get(f"{server.base}/api/v1/changes?since=999&wait=0.2")).status_code == 503:
        assert time.monotonic() < deadline, "the gone client's place was never freed"
        time.sleep(0.1)
    assert r.status_code == 200
    server.proc.send_signal(signal.SIGTERM)
    code, _out, err = server.stopped()
    assert (code, err) == (0, "")


@pytest.mark.skipif(not Path("/proc/self/limits").exists(), reason="sets RLIMIT_NOFILE (Linux)")
def test_a_hard_descriptor_limit_below_max_waiters_is_said(db: Path, tmp_path: Path) -> None:
    import resource

    def low_limit() -> None:
        resource.setrlimit(resource.RLIMIT_NOFILE, (512, 512))

    proc = subprocess.Popen(
        serve_cmd(db, tmp_path / "token", "--port", "0", "--max-waiters", "5000"),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=low_limit,
    )  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().startswith("serving ")
        # No wait: the warning comes before "serving" (it lost a race with this
        # SIGINT on a loaded CI machine when it came as uvicorn started).
        proc.send_signal(signal.SIGINT)
        _out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
    assert "the open-file limit (512) holds fewer connections than --max-waiters" in err
    assert "Traceback" not in err
