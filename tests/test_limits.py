"""Bounded requests: what ``rpdstore serve`` refuses (413, 431, 408) and what that costs it.

Against real servers over raw sockets: ``rpdstore serve`` processes (the 1 GB
bodies, whose memory is read from /proc), and for the body timeout the same
``run()`` in a thread with a short timeout (30 s would be a slow test).
"""

from __future__ import annotations

import itertools
import json
import select
import socket
import subprocess
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import httpx
import pytest
from helpers import RPDSTORE, usage_error
from typer.testing import CliRunner

from rpdstore import open_store
from rpdstore.cli import app
from rpdstore.errors import UsageError
from rpdstore.server import asgi, listen, run
from rpdstore.server.limits import MAX_BODY, Limits, format_size, parse_size
from rpdstore.server.running import Stop

SAMPLE = Path(str(files("rpdstore.data").joinpath("sample.db")))
GB = 1 << 30
PIECE = bytes(64 * 1024)
#: /proc/PID/status: the resident set (VmRSS) and its peak (VmHWM), Linux only.
PROC = Path("/proc/self/status").exists()
WRITE = "/api/v1/robots/Sancho/params/wheels"
TOO_LARGE = "the request body is larger than 1 MiB (rpdstore serve --max-body)"
NEEDS_TOKEN = (
    "writes need 'Authorization: Bearer TOKEN' (rpdstore serve prints which file holds it)"
)


@dataclass
class Answer:
    """What came back on a raw connection, and how much of the request went out first."""

    status: int
    headers: dict[str, str]
    body: bytes
    sent: int  # bytes of body sent before the server answered or closed
    closed: bool  # the server closed the connection after answering

    def error(self) -> str:
        assert self.headers["content-type"] == "application/json"
        got = json.loads(self.body)
        assert list(got) == ["error"]
        return str(got["error"])


def parsed(got: bytes, closed: bool, sent: int) -> Answer | None:
    """The answer in ``got``, once it is all there (to the close, if it says it closes)."""
    head, end, body = got.partition(b"\r\n\r\n")
    if not end:
        return None
    lines = head.decode("latin-1").split("\r\n")
    headers = dict(line.lower().split(": ", 1) for line in lines[1:])
    answer = Answer(int(lines[0].split()[1]), headers, body, sent, closed)
    complete = len(body) >= int(headers.get("content-length", "0"))
    return answer if closed or (complete and headers.get("connection") != "close") else None


def exchange(port: int, head: bytes, body: Iterable[bytes] = ()) -> Answer:
    """Send ``head``, then ``body`` piece by piece until the server answers or closes.

    Reading comes first whenever there is something to read, so the body stops
    as soon as the answer starts; an answer that says ``Connection: close`` is
    read to the connection's end.  ``body`` is a generator: 1 GB is never held.
    """
    pieces = iter(body)
    pending = memoryview(b"")
    writing, sent, got = True, 0, b""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
        sock.sendall(head)
        sock.setblocking(False)
        while True:
            readable, writable, _ = select.select([sock], [sock] if writing else [], [], 30)
            assert readable or writable, "the server neither answered nor read for 30 s"
            if readable:
                try:
                    data = sock.recv(1 << 16)
                except ConnectionResetError:  # the close after a refusal, with body unread
                    data = b""
                answer = parsed(got := got + data, not data, sent)
                if answer is not None:
                    return answer
                assert data, f"closed without a whole answer: {got!r}"
                continue
            if not pending:
                piece = next(pieces, None)
                if piece is None:
                    writing = False
                    continue
                pending = memoryview(piece)
            try:
                n = sock.send(pending)
            except (BrokenPipeError, ConnectionResetError):
                writing = False  # closed: what it answered may still be there to read
                continue
            sent += n
            pending = pending[n:]


def request_head(port: int, method: str, path: str, *headers: str) -> bytes:
    lines = [f"{method} {path} HTTP/1.1", f"Host: 127.0.0.1:{port}", *headers, "", ""]
    return "\r\n".join(lines).encode()


def zeros(size: int) -> Iterator[bytes]:
    """``size`` bytes in 64 KiB pieces (one buffer, sent again and again)."""
    for _ in range(size // len(PIECE)):
        yield PIECE
    yield bytes(size % len(PIECE))


def chunked(pieces: Iterable[bytes]) -> Iterator[bytes]:
    """``pieces`` as a chunked body, its last chunk included."""
    for piece in pieces:
        if piece:
            yield b"%x\r\n" % len(piece) + piece + b"\r\n"
    yield b"0\r\n\r\n"


def sent_body(port: int, method: str, path: str, size: int, framing: str, *headers: str) -> Answer:
    """``size`` bytes of body, with a Content-Length or chunked."""
    if framing == "length":
        head = request_head(port, method, path, *headers, f"Content-Length: {size}")
        return exchange(port, head, zeros(size))
    head = request_head(port, method, path, *headers, "Transfer-Encoding: chunked")
    return exchange(port, head, chunked(zeros(size)))


class Served:
    """``rpdstore serve --port 0`` in a child process."""

    def __init__(self, db: Path, token_file: Path, *args: str) -> None:
        cmd = [str(RPDSTORE), "--db", str(db), "serve", "--port", "0",
               "--token-file", str(token_file), *args]  # fmt: skip
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        first = self.proc.stdout.readline()
        assert first.startswith("serving "), (first, self.proc.stderr)
        # "serving S on http://127.0.0.1:PORT/api/v1 (Ctrl-C stops)": the port bound
        self.base = first.split(" on ", 1)[1].split("/api/v1", 1)[0]
        self.port = int(self.base.rsplit(":", 1)[1])
        up(self.base)

    def memory(self) -> tuple[int, int]:
        """(VmRSS, VmHWM) in bytes: the server's resident memory now, and its peak."""
        status = Path(f"/proc/{self.proc.pid}/status").read_text()
        fields = dict(line.split(":", 1) for line in status.splitlines())
        rss, peak = (int(fields[k].split()[0]) * 1024 for k in ("VmRSS", "VmHWM"))
        return rss, peak

    def reset_peak(self) -> None:
        """Make VmHWM the current VmRSS (Linux: 5 to /proc/PID/clear_refs)."""
        Path(f"/proc/{self.proc.pid}/clear_refs").write_text("5")

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.communicate(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()


def up(base: str) -> None:
    """Wait until the server at ``base`` answers (it binds before it serves)."""
    deadline = time.monotonic() + 30
    while True:
        try:
            httpx.get(f"{base}/api/v1/robots").raise_for_status()
            return
        except httpx.TransportError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def still_serves(port: int) -> None:
    r = httpx.get(f"http://127.0.0.1:{port}/api/v1/robots")
    assert r.status_code == 200
    assert "Sancho" in r.json()["robots"]


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("limits") / "s.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
    return path


@pytest.fixture(scope="module")
def server(db: Path) -> Iterator[Served]:
    """One ``rpdstore serve`` with the default limits, for the whole module."""
    served = Served(db, db.parent / "token")
    yield served
    served.stop()


@pytest.mark.skipif(not PROC, reason="reads the server's memory from /proc (Linux)")
@pytest.mark.parametrize("framing", ["length", "chunked"])
def test_a_1_gb_unauthenticated_post_is_refused_and_leaves_memory_where_it_was(
    server: Served, framing: str
) -> None:
    # Once, so that what a first refusal loads or allocates is in the baseline.
    assert sent_body(server.port, "POST", "/api/v1/robots", 2 * MAX_BODY, framing).status == 413
    before, _ = server.memory()
    server.reset_peak()
    answer = sent_body(server.port, "POST", "/api/v1/robots", GB, framing)
    after, peak = server.memory()
    assert answer.status == 413
    assert answer.error() == TOO_LARGE
    assert answer.headers["connection"] == "close"
    assert answer.closed
    # Refused within the first MiB: what went out is what socket buffers hold.
    assert answer.sent < 64 * 1024 * 1024
    assert after - before < 50_000_000, (before, after)
    assert peak - before < 50_000_000, (before, peak)
    still_serves(server.port)


@pytest.mark.parametrize("framing", ["length", "chunked"])
def test_a_body_over_the_limit_without_authorization_is_413_not_401(
    server: Served, framing: str
) -> None:
    answer = sent_body(server.port, "PUT", WRITE, MAX_BODY + 1, framing,
                       "Content-Type: application/json")  # fmt: skip
    assert (answer.status, answer.error()) == (413, TOO_LARGE)
    assert answer.closed
    assert b"\0" not in answer.body  # never the request's bytes
    still_serves(server.port)


def test_a_content_length_over_the_limit_is_refused_before_any_body_is_sent(
    server: Served,
) -> None:
    head = request_head(server.port, "PUT", WRITE, f"Content-Length: {GB}", "Expect: 100-continue")
    answer = exchange(server.port, head)  # the client waits for 100 Continue: none comes
    assert (answer.status, answer.error(), answer.sent) == (413, TOO_LARGE, 0)


@pytest.mark.parametrize("framing", ["length", "chunked"])
def test_a_body_under_the_limit_reaches_authentication(server: Served, framing: str) -> None:
    body = json.dumps({"value": "x" * (MAX_BODY - 100)}).encode()
    assert len(body) < MAX_BODY
    pieces = [body] if framing == "length" else chunked([body[:1000], body[1000:]])
    framed = f"Content-Length: {len(body)}" if framing == "length" else "Transfer-Encoding: chunked"
    head = request_head(server.port, "PUT", WRITE, "Content-Type: application/json", framed)
    answer = exchange(server.port, head, pieces)
    assert (answer.status, answer.error()) == (401, NEEDS_TOKEN)


def test_a_bulk_edit_may_be_larger_up_to_its_own_limit(server: Served) -> None:
    edit = {"op": "set_param", "name": "x", "value": "1", "all": True, "message": "m" * MAX_BODY}
    body = json.dumps(edit).encode()
    head = request_head(server.port, "POST", "/api/v1/edits", "Content-Type: application/json",
                        f"Content-Length: {len(body)}")  # fmt: skip
    answer = exchange(server.port, head, [body])
    assert (answer.status, answer.error()) == (401, NEEDS_TOKEN)  # over --max-body, still read
    head = request_head(server.port, "POST", "/api/v1/edits", f"Content-Length: {16 * 2**20 + 1}")
    answer = exchange(server.port, head)
    assert answer.status == 413
    assert (
        answer.error()
        == "a bulk edit's body is larger than 16 MiB (rpdstore serve --max-bulk-body)"
    )


def test_an_answer_given_before_the_body_is_read_closes_the_connection(server: Served) -> None:
    # DELETE takes no body: the app answers 401 without reading a chunked body
    # that would never end, and the connection closes instead of draining it.
    head = request_head(
        server.port, "DELETE", "/api/v1/robots/Sancho", "Transfer-Encoding: chunked"
    )
    answer = exchange(server.port, head, chunked(itertools.repeat(PIECE)))
    assert (answer.status, answer.error()) == (401, NEEDS_TOKEN)
    assert answer.closed
    assert answer.sent < 64 * 1024 * 1024


def headers(n: int) -> list[str]:
    return [f"X-Header-{i}: {i}" for i in range(n)]


def test_more_than_100_headers_are_431(server: Served) -> None:
    # Host, Connection and 98 more: 100 headers
    hundred = request_head(server.port, "GET", "/api/v1/robots", "Connection: close", *headers(98))
    assert exchange(server.port, hundred).status == 200
    answer = exchange(
        server.port, request_head(server.port, "GET", "/api/v1/robots", *headers(100))
    )
    assert (answer.status, answer.error()) == (431, "more than 100 request headers")
    assert answer.closed


def test_a_header_block_over_16_kib_is_431(server: Served) -> None:
    def big(size: int) -> bytes:
        return request_head(server.port, "GET", "/api/v1/robots", f"X-Big: {'a' * size}",
                            "Connection: close")  # fmt: skip

    assert exchange(server.port, big(16 * 1024 - 200)).status == 200
    answer = exchange(server.port, big(16 * 1024))
    assert (answer.status, answer.error()) == (
        431,
        "the request line and headers are larger than 16 KiB",
    )
    assert answer.closed


def test_a_header_block_that_keeps_coming_is_cut_off_by_the_parser(server: Served) -> None:
    # Never finished: the protocol holds 32 KiB of it (server/protocol.py), then answers
    # 400 and closes.
    head = request_head(server.port, "GET", "/api/v1/robots").removesuffix(b"\r\n")
    answer = exchange(server.port, head + b"X-Big: ", itertools.repeat(b"a" * 1024))
    assert answer.status == 400
    assert answer.closed
    assert answer.sent < 64 * 1024 * 1024
    still_serves(server.port)


def test_a_head_and_a_large_body_in_one_piece_are_not_taken_for_an_endless_head(
    server: Served,
) -> None:
    """The protocol bounds only the head: 40 KiB of body in the head's own packet is a body."""
    body = b'{"value": "' + b"a" * 40_000 + b'"}'
    head = request_head(server.port, "PUT", "/api/v1/robots/Sancho/params/x",
                        "Content-Type: application/json", f"Content-Length: {len(body)}",
                        "Connection: close")  # fmt: skip
    answer = exchange(server.port, head + body)
    assert answer.status == 401  # read whole, and refused for want of a token


def test_serve_takes_the_body_limits_as_sizes(db: Path) -> None:
    served = Served(db, db.parent / "token", "--max-body", "512KiB", "--max-bulk-body", "600000")
    try:
        answer = sent_body(served.port, "PUT", WRITE, 512 * 1024 + 1, "chunked")
        assert (
            answer.error() == "the request body is larger than 512 KiB (rpdstore serve --max-body)"
        )
        answer = sent_body(served.port, "POST", "/api/v1/edits", 600_001, "length")
        assert answer.error() == (
            "a bulk edit's body is larger than 600000 bytes (rpdstore serve --max-bulk-body)"
        )
    finally:
        served.stop()


@pytest.mark.parametrize(
    ("text", "size"),
    [("1048576", 1048576), ("512KiB", 512 * 1024), ("1MiB", 1 << 20), ("2 gib", 2 << 30),
     ("10kB", 10_000), ("1MB", 1_000_000), ("100b", 100)],
)  # fmt: skip
def test_sizes(text: str, size: int) -> None:
    assert parse_size("--max-body", text) == size


@pytest.mark.parametrize("text", ["", "1.5MiB", "1 MiBs", "-1", "0", "0KiB", "MiB"])
def test_what_is_not_a_size_is_a_usage_error(text: str) -> None:
    with pytest.raises(UsageError, match=r"^--max-body '.*': "):
        parse_size("--max-body", text)


def test_a_bad_size_on_the_command_line_is_a_usage_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["serve", "--db", str(tmp_path / "none.sqlite"),
                                      "--max-body", "1XB"])  # fmt: skip
    assert usage_error(result) == (
        "error: --max-body '1XB': not a size; give bytes, or a number and KiB, MiB, GiB"
    )
    assert not (tmp_path / "none.sqlite").exists()


def test_sizes_as_the_messages_say_them() -> None:
    assert [format_size(n) for n in (1 << 20, 512 * 1024, 3 << 30, 1000)] == [
        "1 MiB", "512 KiB", "3 GiB", "1000 bytes"
    ]  # fmt: skip


@pytest.fixture
def quick_timeout(db: Path) -> Iterator[int]:
    """The app as ``serve`` runs it (``run()``), with a body timeout of 0.5 s, in a thread."""
    stop = Stop()
    with open_store(db) as store, listen("127.0.0.1", 0) as sock:
        port = sock.getsockname()[1]
        served = asgi(store, "127.0.0.1", port, "t" * 43, limits=Limits(body_timeout=0.5))
        thread = threading.Thread(target=run, args=(served, sock, stop), daemon=True)
        thread.start()
        up(f"http://127.0.0.1:{port}")
        try:
            yield port
        finally:
            assert stop.server is not None
            stop.server.should_exit = True
            thread.join(30)


@pytest.mark.parametrize("framing", ["length", "chunked"])
def test_a_body_that_stalls_gets_408(quick_timeout: int, framing: str) -> None:
    port = quick_timeout
    framed = "Content-Length: 100" if framing == "length" else "Transfer-Encoding: chunked"
    head = request_head(port, "PUT", WRITE, "Content-Type: application/json", framed)
    first = b"{" if framing == "length" else b"1\r\n{\r\n"
    answer = exchange(port, head + first)  # and nothing more
    assert (answer.status, answer.error()) == (408, "the request body did not arrive within 0.5 s")
    assert answer.closed
    still_serves(port)


def test_a_long_poll_is_not_cut_by_the_body_timeout(quick_timeout: int) -> None:
    # A request without a body waits as long as it asks (here 1 s, twice the timeout).
    r = httpx.get(f"http://127.0.0.1:{quick_timeout}/api/v1/changes?since=999&wait=1", timeout=30)
    assert (r.status_code, r.json()["changed"]) == (200, False)
