"""Two writer processes editing one parameter at once lose no acknowledged write.

Through the CLI (each edit an ``rpdstore param set`` process), the Python API
(``Store.set_param``) and HTTP (``PUT …/params/NAME`` to a real ``rpdstore
serve``), on SQLite and PostgreSQL.  Each writer is a process running this file
as a script (``writer`` below): it makes its edits one after another, each
with a distinct value, and prints per edit when it started, when it was
acknowledged (the command exited 0 / the call returned / HTTP 2xx; the
monotonic clock, which all processes share, read after the acknowledgement)
and the changeset it reported.  Then:

* every acknowledged edit's changeset is in the history, and the history holds
  no changeset no writer acknowledged;
* commit order agrees with real time: an edit acknowledged before another
  started has the smaller changeset;
* the final value is the last committed edit's, and that edit is one no other
  acknowledged edit strictly followed (started after its acknowledgement):
  "the last acknowledged" where that is defined.

Counts: 100 edits per writer for the API and HTTP on both backends; the CLI makes
$RPDSTORE_TEST_CLI_EDITS per writer (default 20): a CLI edit is a whole process,
~1.5 s of CPU (most of it importing the write path), so 2 x 100 of them take five
minutes or more of a CI run's 2 cores.  ``RPDSTORE_TEST_CLI_EDITS=100`` runs the
full count (it passed on SQLite when this was written; PostgreSQL ran 25).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import pytest

ROBOT = "Guide"
PARAM = "counter"
#: Edits per writer through the CLI (module doc).
CLI_EDITS = int(os.environ.get("RPDSTORE_TEST_CLI_EDITS", "20"))
DEVICES = Path(str(files("rpdstore.data").joinpath("devices.db")))


@dataclass(frozen=True)
class Edit:
    value: str
    start: float
    ack: float | None  # None: not acknowledged
    changeset: int | None


def writer(mode: str, target: str, tag: str, count: int, token: str = "") -> None:
    """Make ``count`` edits (values ``{tag}-{i}``), printing one JSON line each."""
    import re

    def report(value: str, start: float, changeset: int | None) -> None:
        ack = time.monotonic() if changeset is not None else None
        line = {"value": value, "start": start, "ack": ack, "changeset": changeset}
        print(json.dumps(line), flush=True)

    if mode == "cli":
        from helpers import RPDSTORE

        env = {k: v for k, v in os.environ.items() if k != "RPDSTORE_DB"}
        for i in range(count):
            value = f"{tag}-{i}"
            start = time.monotonic()
            done = subprocess.run(
                [str(RPDSTORE), "--db", target, "param", "set", PARAM, value, "-r", ROBOT],
                capture_output=True,
                text=True,
                env=env,
            )
            found = re.match(r"changeset (\d+):", done.stdout)
            ok = done.returncode == 0 and found
            report(value, start, int(found[1]) if ok and found else None)
            if not ok:
                print(done.stderr, file=sys.stderr)
    elif mode == "api":
        from rpdstore import RpdstoreError, open_store

        with open_store(target) as store:
            for i in range(count):
                value = f"{tag}-{i}"
                start = time.monotonic()
                try:
                    edited = store.set_param(PARAM, value, robots=[ROBOT])
                except RpdstoreError as e:
                    print(e, file=sys.stderr)
                    report(value, start, None)
                else:
                    report(value, start, edited.changeset)
    else:
        import httpx

        headers = {"Authorization": f"Bearer {token}", "If-Match": "*"}
        with httpx.Client(base_url=target, timeout=60) as client:
            for i in range(count):
                value = f"{tag}-{i}"
                start = time.monotonic()
                try:
                    r = client.put(
                        f"/api/v1/robots/{ROBOT}/params/{PARAM}",
                        json={"value": value},
                        headers=headers,
                    )
                except httpx.TransportError as e:
                    print(repr(e), file=sys.stderr)
                    report(value, start, None)
                    continue
                if 200 <= r.status_code < 300:
                    report(value, start, int(r.json()["changeset"]))
                else:
                    print(r.status_code, r.text, file=sys.stderr)
                    report(value, start, None)


def run_writers(mode: str, target: str, count: int, token: str = "") -> list[Edit]:
    """Two writer processes at once; every edit each made."""
    here = Path(__file__).resolve()
    procs = [
        subprocess.Popen(
            [sys.executable, str(here), mode, target, tag, str(count), token],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONPATH": str(here.parent)},
        )
        for tag in ("a", "b")
    ]
    edits: list[Edit] = []
    for proc in procs:
        out, err = proc.communicate(timeout=900)
        assert proc.returncode == 0, err
        edits.extend(Edit(**json.loads(line)) for line in out.splitlines())
    assert len(edits) == 2 * count
    return edits


def history_and_value(store_url: str) -> tuple[list[int], str]:
    from rpdstore import open_store

    with open_store(store_url) as store:
        return [c.id for c in store.history()], store.get_param(PARAM, ROBOT)


def check(edits: list[Edit], before: list[int], store_url: str) -> None:
    history, final = history_and_value(store_url)
    acked = [e for e in edits if e.ack is not None]
    assert len(acked) >= len(edits) // 2, f"most edits failed: {len(acked)} of {len(edits)}"
    ids = [e.changeset for e in acked]
    assert len(set(ids)) == len(ids), "two acknowledged edits reported one changeset"
    new = set(history) - set(before)
    missing = set(ids) - new
    assert not missing, f"acknowledged but not in the history: {sorted(i for i in missing if i)}"
    unacked = new - set(ids)
    assert not unacked, f"changesets no writer acknowledged: {sorted(unacked)}"
    for e in acked:  # commit order agrees with real time
        for f in acked:
            assert e.ack is not None and e.changeset is not None and f.changeset is not None
            if e.ack < f.start:
                assert e.changeset < f.changeset, (e, f)
    last = max(acked, key=lambda e: e.changeset or 0)
    assert final == last.value, (final, last)
    candidates = {
        e.value for e in acked if not any(f.start > (e.ack or 0) for f in acked if f is not e)
    }
    assert final in candidates, (final, sorted(candidates))


def new_store(store_url: str) -> list[int]:
    from rpdstore import open_store

    with open_store(store_url) as store:
        store.import_file(DEVICES)
        store.set_param(PARAM, "start", robots=[ROBOT])
        return [c.id for c in store.history()]


@pytest.mark.parametrize("mode", ["cli", "api"])
def test_two_writers_lose_no_acknowledged_edit(store_url: str, backend: str, mode: str) -> None:
    before = new_store(store_url)
    count = CLI_EDITS if mode == "cli" else 100
    check(run_writers(mode, store_url, count), before, store_url)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def test_two_http_writers_lose_no_acknowledged_edit(store_url: str, tmp_path: Path) -> None:
    import httpx

    before = new_store(store_url)
    port = free_port()
    token_file = tmp_path / "token"
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rpdstore",
            "--db",
            store_url,
            "serve",
            "--port",
            str(port),
            "--token-file",
            str(token_file),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(f"{base}/api/v1/robots/{ROBOT}").raise_for_status()
                break
            except httpx.TransportError:
                assert server.poll() is None and time.monotonic() < deadline, "no server"
                time.sleep(0.05)
        edits = run_writers("http", base, 100, token_file.read_text().strip())
    finally:
        server.terminate()
        _, err = server.communicate(timeout=30)
    assert "Traceback" not in err, err
    check(edits, before, store_url)


if __name__ == "__main__":
    writer(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5])
