"""``rpdstore serve`` as a real process: a port in use, and stopping on SIGINT / SIGTERM."""

from __future__ import annotations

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


class Server:
    """``rpdstore serve --port 0`` in a child process, answering HTTP."""

    def __init__(self, db: Path, token_file: Path) -> None:
        self.proc = subprocess.Popen(
            serve_cmd(db, token_file, "--port", "0"),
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
