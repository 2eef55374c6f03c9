"""The write API: bearer token, If-Match (428/412), edits, bulk edits and reverts."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from rpdstore.errors import NotFoundError, TokenError
from rpdstore.server import asgi
from rpdstore.server.auth import load_or_create_token
from rpdstore.store import Store, open_store

SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
BASE = "http://127.0.0.1:8642"
TOKEN = "t" * 43
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def http(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


def etag_of(http: TestClient, robot: str) -> str:
    r = http.get(f"/api/v1/robots/{robot}")
    assert r.status_code == 200
    return str(r.headers["etag"])


def test_writes_need_the_token(store: Store, http: TestClient) -> None:
    tag = etag_of(http, "Guide")
    url = "/api/v1/robots/Guide/params/max_speed"
    r = http.put(url, json={"value": "1"}, headers={"If-Match": tag})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    bad = {"Authorization": "Bearer " + "x" * 43, "If-Match": tag}
    assert http.put(url, json={"value": "1"}, headers=bad).status_code == 401
    basic = {"Authorization": f"Basic {TOKEN}", "If-Match": tag}
    assert http.put(url, json={"value": "1"}, headers=basic).status_code == 401
    assert store.revision() == 1


def test_a_read_only_server_refuses_writes(store: Store) -> None:
    with TestClient(asgi(store, "127.0.0.1", 8642), base_url=BASE) as client:
        r = client.put("/api/v1/robots/Guide/params/x", json={"value": "1"}, headers=AUTH)
        assert r.status_code == 403 and "read-only" in r.json()["error"]


def test_if_match_is_required_and_a_stale_one_gets_the_current_state(
    store: Store, http: TestClient
) -> None:
    url = "/api/v1/robots/Guide/params/max_speed"
    r = http.put(url, json={"value": "1"}, headers=AUTH)
    assert r.status_code == 428 and "If-Match" in r.json()["error"]
    tag = etag_of(http, "Guide")
    ok = http.put(url, json={"value": "0.7"}, headers={**AUTH, "If-Match": tag})
    assert ok.status_code == 200, ok.text
    new = ok.headers["etag"]
    assert new != tag and new == etag_of(http, "Guide") == ok.json()["etag"]
    assert ok.json()["changeset"] == store.revision() and ok.json()["robots"] == ["Guide"]
    assert store.get_param("max_speed", "Guide") == "0.7"
    stale = http.put(url, json={"value": "0.1"}, headers={**AUTH, "If-Match": tag})
    assert stale.status_code == 412 and stale.headers["etag"] == new
    current = stale.json()["current"]
    assert {"name": "max_speed", "value": "0.7"} in current["params"]
    assert store.get_param("max_speed", "Guide") == "0.7"
    wrong_kind = http.put(url, json={"value": "0.1"}, headers={**AUTH, "If-Match": '"r1"'})
    assert wrong_kind.status_code == 412
    blind = http.put(url, json={"value": "0.2"}, headers={**AUTH, "If-Match": "*"})
    assert blind.status_code == 200 and store.get_param("max_speed", "Guide") == "0.2"


def test_an_edit_to_another_robot_does_not_make_this_one_stale(http: TestClient) -> None:
    guide = etag_of(http, "Guide")
    porter = etag_of(http, "Porter")
    r = http.put(
        "/api/v1/robots/Porter/params/a", json={"value": "1"}, headers={**AUTH, "If-Match": porter}
    )
    assert r.status_code == 200
    r = http.put(
        "/api/v1/robots/Guide/params/a", json={"value": "1"}, headers={**AUTH, "If-Match": guide}
    )
    assert r.status_code == 200


def test_settings_keys_devices_and_robots_over_http(store: Store, http: TestClient) -> None:
    def w(method: str, url: str, body: object | None, robot: str) -> dict[str, object]:
        r = http.request(method, url, json=body, headers={**AUTH, "If-Match": etag_of(http, robot)})
        assert r.status_code == 200, r.text
        return dict(r.json())

    w("PUT", "/api/v1/robots/Scout/settings/HAD_IMU/0", {"config": "rate = 100\n"}, "Scout")
    assert store.settings_for_module("HAD_IMU", "0", "Scout") == "rate = 100\n"
    w("PATCH", "/api/v1/robots/Scout/settings/HAD_IMU/0", {"key": "rate", "value": "200"}, "Scout")
    assert store.setting("HAD_IMU", "0", "rate", robot="Scout").value == "200"
    body = {
        "type": "camera",
        "x": 0.3,
        "yaw": 45,
        "settings": {"module": "HAD_CAMERA", "config": "fps = 15\n"},
        "module": "HAD_CAMERA",
        "alias": "0",
    }
    done = w("POST", "/api/v1/robots/Scout/devices", body, "Scout")
    cam = store.all_logical_devices("Scout")[-1]
    assert (cam.type, cam.pose.x, cam.pose.yaw) == ("camera", 0.3, 45.0)
    assert store.history("Scout")[0].id == done["changeset"]
    w("DELETE", f"/api/v1/robots/Scout/devices/{cam.id}", None, "Scout")
    assert cam.id not in [d.id for d in store.all_logical_devices("Scout")]
    w("DELETE", "/api/v1/robots/Scout/settings/HAD_IMU/0", None, "Scout")
    assert "HAD_IMU" not in [s.module for s in store.robot_view("Scout").settings]
    r = http.post("/api/v1/robots", json={"name": "Scout3", "copy_of": "Scout"}, headers=AUTH)
    assert r.status_code == 201 and r.headers["etag"] == etag_of(http, "Scout3")
    assert http.post("/api/v1/robots", json={"name": "Scout3"}, headers=AUTH).status_code == 409
    w("POST", "/api/v1/robots/Scout3/rename", {"name": "Scout4"}, "Scout3")
    assert "Scout4" in store.robots() and "Scout3" not in store.robots()
    w("DELETE", "/api/v1/robots/Scout4", None, "Scout4")
    assert "Scout4" not in store.robots()
    r = http.delete("/api/v1/robots/Nobody", headers={**AUTH, "If-Match": '"c0"'})
    assert r.status_code == 404


def test_errors_of_writes_are_one_line_and_change_nothing(store: Store, http: TestClient) -> None:
    tag = etag_of(http, "Guide")
    before = store.revision()
    h = {**AUTH, "If-Match": tag}
    r = http.put("/api/v1/robots/Guide/settings/HAD_X/first", json={"config": ""}, headers=h)
    assert r.status_code == 400 and "not a non-negative integer" in r.json()["error"]
    r = http.post("/api/v1/robots/Guide/devices", json={"type": "imu", "base": 2}, headers=h)
    assert r.status_code == 400 and "not a chaining point" in r.json()["error"]
    r = http.put("/api/v1/robots/Guide/params/shape_2D", json={"value": "[1 2; 3]"}, headers=h)
    assert r.status_code == 400 and "\n" not in r.json()["error"]
    r = http.post("/api/v1/robots/Guide/rename", json={"name": "Porter"}, headers=h)
    assert r.status_code == 409
    assert store.revision() == before


def test_bulk_edits_and_reverts_match_the_store_etag(store: Store, http: TestClient) -> None:
    tag = http.get("/api/v1/robots").headers["etag"]
    body = {"op": "set_param", "name": "site", "value": "lab", "all": True}
    assert http.post("/api/v1/edits", json=body, headers=AUTH).status_code == 428
    r = http.post("/api/v1/edits", json=body, headers={**AUTH, "If-Match": tag})
    assert r.status_code == 200 and len(r.json()["robots"]) == 4
    cs = r.json()["changeset"]
    assert [store.get_param("site", n) for n in store.robots()] == ["lab"] * 4
    again = http.post("/api/v1/edits", json=body, headers={**AUTH, "If-Match": tag})
    assert again.status_code == 412 and again.headers["etag"] == f'"r{cs}"'
    r = http.post(
        "/api/v1/edits",
        json={"op": "set_param", "all": True},
        headers={**AUTH, "If-Match": f'"r{cs}"'},
    )
    assert r.status_code == 400 and "give 'name'" in r.json()["error"]
    r = http.post(f"/api/v1/changesets/{cs}/revert", headers={**AUTH, "If-Match": f'"r{cs}"'})
    assert r.status_code == 200 and r.json()["changeset"] == cs + 1
    assert store.history()[0].reverts == cs
    listed = http.get("/api/v1/history", params={"robot": "Guide", "limit": 1}).json()
    assert listed["changesets"][0]["id"] == cs + 1
    shown = http.get(f"/api/v1/changesets/{cs}").json()
    assert any("site" in line for line in shown["diff"])


def test_the_token_file_is_created_private_and_reused(tmp_path: Path) -> None:
    path = tmp_path / "conf" / "rpdstore" / "token"
    token, created = load_or_create_token(path)
    assert created and len(token) >= 40
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_or_create_token(path) == (token, False)
    os.chmod(path, 0o644)
    with pytest.raises(TokenError, match="others may read it"):
        load_or_create_token(path)


def test_rpdstore_serve_prints_the_token_file_and_takes_writes(tmp_path: Path) -> None:
    """The real command: a uvicorn process, a token file, a write with it."""
    import socket
    import subprocess
    import sys
    import time

    import httpx

    db = tmp_path / "s.sqlite"
    with open_store(db) as s:
        s.import_file(SAMPLE)
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    token_file = tmp_path / "token"
    cmd = [sys.executable, "-m", "rpdstore", "--db", str(db), "serve", "--port", str(port),
           "--token-file", str(token_file)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [proc.stdout.readline() for _ in range(3)] if proc.stdout else []
        assert f"write token in {token_file} (new)" in lines[1], lines
        assert f"http://127.0.0.1:{port}/login" in lines[2]
        base = f"http://127.0.0.1:{port}"
        for _ in range(200):
            try:
                tag = httpx.get(f"{base}/api/v1/robots/Guide").headers["etag"]
                break
            except httpx.TransportError:
                time.sleep(0.05)
        token = token_file.read_text().strip()
        r = httpx.put(
            f"{base}/api/v1/robots/Guide/params/max_speed",
            json={"value": "0.9"},
            headers={"Authorization": f"Bearer {token}", "If-Match": tag},
        )
        assert r.status_code == 200, r.text
    finally:
        proc.terminate()
        proc.wait(10)
    with open_store(db) as s:
        assert s.get_param("max_speed", "Guide") == "0.9"
        assert s.history("Guide")[0].actor == "http"


def test_robot_names_with_slashes_spaces_and_percents_work_in_paths(
    store: Store, http: TestClient
) -> None:
    from urllib.parse import quote

    name = "lab/arm 2%#?"
    r = http.post("/api/v1/robots", json={"name": name, "copy_of": "Porter"}, headers=AUTH)
    assert r.status_code == 201, r.text
    url = "/api/v1/robots/" + quote(name, safe="")
    got = http.get(url)
    assert got.status_code == 200 and got.json()["robot"] == name
    r = http.put(url + "/params/max_speed", json={"value": "1"},
                 headers={**AUTH, "If-Match": got.headers["etag"]})  # fmt: skip
    assert r.status_code == 200, r.text
    assert store.get_param("max_speed", name) == "1"
    r = http.delete(url, headers={**AUTH, "If-Match": r.headers["etag"]})
    assert r.status_code == 200 and name not in store.robots()


def test_a_robot_path_is_a_name_not_a_glob(store: Store, http: TestClient) -> None:
    """Review finding: DELETE /robots/%2A with If-Match "c0" emptied the store."""
    r = http.delete("/api/v1/robots/%2A", headers={**AUTH, "If-Match": '"c0"'})
    assert r.status_code == 404 and store.robots() == ["Guide", "Porter", "Scout", "Scout2"]
    r = http.put("/api/v1/robots/Sc%2A/params/color", json={"value": "red"},
                 headers={**AUTH, "If-Match": '"c0"'})  # fmt: skip
    assert r.status_code == 404
    store.copy_robot("Scout", "R[1]")
    store.copy_robot("Scout", "R1")
    tag = etag_of(http, "R%5B1%5D")
    r = http.put("/api/v1/robots/R%5B1%5D/params/color", json={"value": "red"},
                 headers={**AUTH, "If-Match": tag})  # fmt: skip
    assert r.status_code == 200 and r.json()["robots"] == ["R[1]"]
    assert store.get_param("color", "R[1]") == "red"
    with pytest.raises(NotFoundError):
        store.get_param("color", "R1")


def test_the_etag_a_write_returns_is_its_own_changeset(store: Store, http: TestClient) -> None:
    r = http.post("/api/v1/robots/Porter/rename", json={"name": "Porter2"},
                  headers={**AUTH, "If-Match": etag_of(http, "Porter")})  # fmt: skip
    assert r.status_code == 200 and r.headers["etag"] == f'"c{r.json()["changeset"]}"'
    assert r.headers["etag"] == etag_of(http, "Porter2")
    tag = etag_of(http, "Guide")
    same = http.put("/api/v1/robots/Guide/params/model", json={"value": "PatrolBot"},
                    headers={**AUTH, "If-Match": tag})  # fmt: skip
    assert same.status_code == 200 and same.json()["changeset"] is None
    assert same.headers["etag"] == tag  # nothing written: the revision stands


def test_a_weak_if_match_never_matches(http: TestClient) -> None:
    tag = etag_of(http, "Guide")
    r = http.put("/api/v1/robots/Guide/params/a", json={"value": "1"},
                 headers={**AUTH, "If-Match": f"W/{tag}"})  # fmt: skip
    assert r.status_code == 412


def test_the_robot_resource_carries_no_selection_its_etag_would_miss(
    store: Store, http: TestClient
) -> None:
    tag = etag_of(http, "Guide")
    store.select("Scout")
    r = http.get("/api/v1/robots/Guide", headers={"If-None-Match": tag})
    assert r.status_code == 304  # still right: nothing in the body changed
    assert "selected" not in http.get("/api/v1/robots/Guide").json()


def test_an_ambiguous_path_is_refused_not_misrouted(store: Store, http: TestClient) -> None:
    """Review finding: DELETE of robot 'Scout/params/model' deleted Scout's model."""
    store.copy_robot("Guide", "Scout/params/model")
    # Sent with '/' as itself, the path names both: refused.
    r = http.delete("/api/v1/robots/Scout/params/model", headers={**AUTH, "If-Match": "*"})
    assert r.status_code == 409 and "as well" in r.json()["error"]
    assert store.get_param("model", "Scout") == "PatrolBot"
    assert "Scout/params/model" in store.robots()
    # Percent-encoded, '%2F' is part of the name (server.names): it names one robot.
    r = http.delete("/api/v1/robots/Scout%2Fparams%2Fmodel",
                    headers={**AUTH, "If-Match": "*"})  # fmt: skip
    assert r.status_code == 200, r.text
    assert "Scout/params/model" not in store.robots()
    assert store.get_param("model", "Scout") == "PatrolBot"


def test_patch_keys_cannot_inject_lines(store: Store, http: TestClient) -> None:
    before = store.settings_for_module("HAD_GPS", "0", "Guide")
    for body in ({"key": "a\nb", "value": "1"}, {"key": "a", "value": "1", "section": "x]\n[y"},
                 {"key": "a=b", "value": "1"}):  # fmt: skip
        r = http.patch("/api/v1/robots/Guide/settings/HAD_GPS/0", json=body,
                       headers={**AUTH, "If-Match": "*"})  # fmt: skip
        assert r.status_code == 400, body
    assert store.settings_for_module("HAD_GPS", "0", "Guide") == before


def test_patch_of_a_key_the_text_lacks_needs_its_section(store: Store, http: TestClient) -> None:
    # Added before the first section, MRPT would read it as a key of no section.
    before = store.settings_for_module("HAD_GPS", "0", "Guide")
    url, h = "/api/v1/robots/Guide/settings/HAD_GPS/0", {**AUTH, "If-Match": "*"}
    r = http.patch(url, json={"key": "parity", "value": "N"}, headers=h)
    assert r.status_code == 400, r.text
    error = r.json()["error"]
    assert "'Guide:HAD_GPS:0' has no key 'parity'" in error and "'gps'" in error
    assert store.settings_for_module("HAD_GPS", "0", "Guide") == before
    r = http.patch(url, json={"key": "parity", "value": "N", "section": "gps"}, headers=h)
    assert r.status_code == 200, r.text
    assert store.setting("HAD_GPS", "0", "parity", "gps", "Guide").value == "N"


def test_adding_a_sensor_never_overwrites_existing_settings(store: Store, http: TestClient) -> None:
    before = store.settings_for_module("HAD_GPS", "0", "Guide")
    body = {"type": "gps", "module": "HAD_GPS", "alias": "0",
            "settings": {"module": "HAD_GPS", "alias": "0", "config": ""}}  # fmt: skip
    r = http.post("/api/v1/robots/Guide/devices", json=body, headers={**AUTH, "If-Match": "*"})
    assert r.status_code == 200 and store.settings_for_module("HAD_GPS", "0", "Guide") == before
    body["settings"] = {"module": "HAD_GPS", "alias": "0", "config": "x = 1\n"}
    r = http.post("/api/v1/robots/Guide/devices", json=body, headers={**AUTH, "If-Match": "*"})
    assert r.status_code == 400 and "already has settings HAD_GPS:0" in r.json()["error"]
    assert store.settings_for_module("HAD_GPS", "0", "Guide") == before


def test_the_host_check_brackets_ipv6_literals() -> None:
    from rpdstore.server.hosts import allowed_hosts

    assert "[fe80::1]:8642" in allowed_hosts("fe80::1", 8642)
    assert "[::1]:8642" in allowed_hosts("::1", 8642)


def test_token_file_problems_are_one_line_each(tmp_path: Path) -> None:
    (tmp_path / "dir").mkdir()
    with pytest.raises(TokenError, match="not a regular file"):
        load_or_create_token(tmp_path / "dir")
    short = tmp_path / "short"
    short.write_text("abc\n")
    short.chmod(0o600)
    with pytest.raises(TokenError, match="shorter than 16 characters"):
        load_or_create_token(short)
    (tmp_path / "file").write_text("")
    with pytest.raises(TokenError, match=r"file/token: cannot read it: Not a directory"):
        load_or_create_token(tmp_path / "file" / "token")  # its folder is a file


def test_serve_with_a_bad_token_file_is_one_line_before_binding(
    store: Store, tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from rpdstore.cli import app

    if not str(store.url).startswith("sqlite"):
        pytest.skip("the CLI path is the same on every backend")
    bad = tmp_path / "token"
    bad.write_text("t" * 43)
    bad.chmod(0o644)
    result = CliRunner().invoke(app, ["--db", store.display, "serve", "--token-file", str(bad)])
    assert result.exit_code == 1
    assert result.stderr.splitlines() == [
        f"error: token file {bad}: others may read it (mode 644); run 'chmod 600 {bad}'"
    ]


def test_serve_read_only_says_so_and_takes_no_token(
    store: Store, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What the command prints and hands to the server (whose run() is replaced: no serving)."""
    from typer.testing import CliRunner

    import rpdstore.server
    from rpdstore.cli import app

    if not str(store.url).startswith("sqlite"):
        pytest.skip("the CLI path is the same on every backend")
    served: list[object] = []
    monkeypatch.setattr(rpdstore.server, "run", lambda asgi_app, *a, **kw: served.append(asgi_app))
    token_file = tmp_path / "token"
    result = CliRunner().invoke(
        app,
        ["--db", store.display, "serve", "--read-only", "--port", "0",
         "--token-file", str(token_file)],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "read-only: writes are refused" in result.stdout and not token_file.exists()
    # --port 0 bound a free port, which the first line names (and the Host check expects)
    base = result.stdout.split(" on ", 1)[1].split("/api/v1", 1)[0]
    assert base.startswith("http://127.0.0.1:") and not base.endswith(":0")
    with TestClient(served[0], base_url=base) as client:  # type: ignore[arg-type]
        r = client.put("/api/v1/robots/Guide/params/a", json={"value": "1"}, headers=AUTH)
        assert r.status_code == 403


def test_writes_name_a_legacy_robot_as_mrpt_read_it(tmp_path: Path) -> None:
    """A robot whose latin-1 name MRPT reads as 'Caf\\udce9 au lait' (sent as its bytes)."""
    legacy = Path(__file__).parent / "fixtures" / "legacy" / "quirks" / "iso_8859_1_midword.db"
    with open_store(tmp_path / "s.sqlite") as store:
        store.import_file(legacy)
        with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as http:
            robot = "/api/v1/robots/Caf%E9%20au%20lait"
            h = {**AUTH, "If-Match": "*"}
            assert http.get(robot).json()["robot"] == "Caf\u00e9 au lait"
            r = http.put(f"{robot}/params/vitesse%E9", json={"value": "2"}, headers=h)
            assert r.status_code == 200, r.text
            assert store.get_param("vitesse\u00e9", "Caf\u00e9 au lait") == "2"
            r = http.put("/api/v1/robots/x%FF/params/v", json={"value": "2"}, headers=h)
            assert r.status_code == 404 and r.json()["error"].startswith("unknown robot")
            # Its two spellings name one robot, not two (no 409 for an ambiguous path).
            r = http.delete(robot, headers=h)
            assert r.status_code == 200, r.text
            assert store.robots() == []
