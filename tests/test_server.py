"""RPD_Server over HTTP: every route against the store object, ETags, long-poll, Host check,
one error shape, and values JSON cannot carry (caching: tests/test_http_caching.py)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from helpers import one_error, rpd_file
from typer.testing import CliRunner

from rpdstore.cli import app
from rpdstore.client import RemoteStore
from rpdstore.edit import NewDevice
from rpdstore.errors import EditError, NotFoundError, UsageError
from rpdstore.server import asgi, create_app
from rpdstore.store import Store, open_store

SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
BASE = "http://127.0.0.1:8642"


@pytest.fixture
def http(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642), base_url=BASE) as client:
        yield client


def test_each_route_answers_what_the_store_answers(store: Store, http: TestClient) -> None:
    assert http.get("/api/v1/robot-name").json() == {"robot": store.robot_name()}
    assert http.get("/api/v1/robots").json() == {"robots": store.robots()}
    got = http.get("/api/v1/params/HAD_SONAR:num_alias", params={"robot": "Scout"}).json()
    assert got["value"] == store.get_param("HAD_SONAR:num_alias", "Scout") == "2"
    got = http.get("/api/v1/settings/HAD_GPS/0", params={"robot": "Porter"}).json()
    assert got["config"] == store.settings_for_module("HAD_GPS", "0", "Porter")
    text = http.get("/api/v1/settings/HAD_GPS/0", headers={"Accept": "text/plain"})
    assert text.headers["content-type"].startswith("text/plain")
    assert text.text == store.settings_for_module("HAD_GPS")  # the selected robot's
    got = http.get("/api/v1/aliases/HAD_SONAR", params={"robot": "Guide"}).json()
    assert got["num_alias"] == store.alias_count("HAD_SONAR", "Guide") == 2
    shape = store.shape_2d("Porter")
    assert http.get("/api/v1/shape", params={"robot": "Porter"}).json()["x"] == list(shape.x)
    devices = http.get("/api/v1/devices", params={"robot": "Guide"}).json()["devices"]
    assert devices == [d.to_json() for d in store.all_logical_devices("Guide")]
    sonars = http.get("/api/v1/devices", params={"type": "SONAR"}).json()["devices"]
    assert [d["id"] for d in sonars] == [6, 7]
    pose = http.get("/api/v1/devices/5/pose", params={"joint": ["3=90", "4=30"]}).json()
    local = store.logical_device_pose(5, {3: 90.0, 4: 30.0})
    assert pose["pose"] == pytest.approx(local.pose.to_json(), abs=1e-9)
    assert pose["chain"] == [1, 3, 4, 5] and pose["static"] is False


def test_errors_are_json_lines_with_their_status(http: TestClient) -> None:
    r = http.get("/api/v1/params/nope", params={"robot": "Guide"})
    assert r.status_code == 404 and "no parameter 'nope'" in r.json()["error"]
    r = http.get("/api/v1/robots", params={})
    assert r.status_code == 200
    r = http.get("/api/v1/devices/5/pose", params={"joint": "3:90"})
    assert r.status_code == 400 and "DEVICE_ID=VALUE" in r.json()["error"]
    r = http.get("/api/v1/devices/99/pose")
    assert r.status_code == 404 and "\n" not in r.json()["error"]


def test_robot_name_honours_robot(http: TestClient) -> None:
    assert http.get("/api/v1/robot-name", params={"robot": "Porter"}).json() == {"robot": "Porter"}
    unknown = http.get("/api/v1/robot-name", params={"robot": "Nobody"})
    same = http.get("/api/v1/shape", params={"robot": "Nobody"})
    assert unknown.status_code == same.status_code == 404
    assert unknown.json() == same.json() and "unknown robot 'Nobody'" in unknown.json()["error"]


_INT = "Input should be a valid integer, unable to parse string as an integer"


@pytest.mark.parametrize(
    ("method", "path", "body", "status", "line"),
    [
        ("GET", "/api/v1/nope", None, 404, "no such route: GET /api/v1/nope"),
        ("GET", "/nope", None, 404, "no such route: GET /nope"),
        ("PATCH", "/api/v1/robots", None, 405, "/api/v1/robots does not take PATCH; "
         "it takes GET, HEAD, POST"),  # a read route and a write route
        ("DELETE", "/api/v1/robot-name", None, 405, "/api/v1/robot-name does not take DELETE; "
         "it takes GET, HEAD"),
        ("GET", "/api/v1/changes?wait=61", None, 422, "query parameter 'wait': Input should be "
         "less than or equal to 60"),
        ("GET", "/api/v1/history?limit=x", None, 422, f"query parameter 'limit': {_INT}"),
        ("GET", "/api/v1/devices/x/pose", None, 422, f"path parameter 'device_id': {_INT}"),
        ("PUT", "/api/v1/robots/Guide/params/p", {"valu": "1"}, 422,
         "body field 'value': Field required"),
        ("POST", "/api/v1/robots/Guide/devices", {"type": "laser", "settings": {"alias": 1}}, 422,
         "body field 'settings.module': Field required (and 1 more)"),
        ("POST", "/api/v1/robots", [], 422, "body: Input should be a valid dictionary or object "
         "to extract fields from"),
    ],
)  # fmt: skip
def test_every_error_is_one_json_line(
    http: TestClient, method: str, path: str, body: object, status: int, line: str
) -> None:
    r = http.request(method, path, json=body)
    assert (r.status_code, r.json()) == (status, {"error": line})
    if status == 405:
        assert r.headers["allow"] == line.rpartition("it takes ")[2]


@pytest.mark.parametrize(
    "value", ["[0 inf; 0 1]", "[0 1; -inf 1]", "[0 1e309; 0 1]", "[-1e309 0; 0 1]"]
)
def test_a_shape_json_cannot_carry_is_refused(store: Store, value: str) -> None:
    with pytest.raises(EditError, match=r"^robot 'Guide': shape_2D .*: row [12] has ") as caught:
        store.set_param("shape_2D", value, robots=["Guide"])
    assert "\n" not in str(caught.value)
    token = "t" * 43
    with TestClient(asgi(store, "127.0.0.1", 8642, token), base_url=BASE) as http:
        tag = http.get("/api/v1/robots/Guide").headers["etag"]
        r = http.put("/api/v1/robots/Guide/params/shape_2D", json={"value": value},
                     headers={"Authorization": f"Bearer {token}", "If-Match": tag})  # fmt: skip
    assert r.status_code == 400 and r.json() == {"error": str(caught.value)}


@pytest.fixture
def infinite(tmp_path: Path) -> Iterator[Store]:
    """A store that imported a legacy file whose shape_2D only float() finds infinite."""
    legacy = rpd_file(
        tmp_path / "big.db",
        ["Big"],
        selected="Big",
        params={"Big": [("shape_2D", "[0 1e309 1; 0 0 1]")]},
    )
    with open_store(tmp_path / "big.sqlite") as s:
        s.import_file(legacy)
        yield s


def test_a_stored_infinite_shape_is_a_422_not_a_500(infinite: Store) -> None:
    with TestClient(asgi(infinite, "127.0.0.1", 8642), base_url=BASE) as http:
        r = http.get("/api/v1/shape")
        assert r.status_code == 422 and "etag" not in r.headers
        big = "robot 'Big': shape_2D '[0 1e309 1; 0 0 1]': row 1 has '1e309'"
        assert r.json() == {"error": f"{big}, too large to be a finite number"}
        robot = http.get("/api/v1/robots/Big")  # the robot resource says why it has no shape
        assert robot.status_code == 200 and robot.json()["shape"] is None


def test_shape_json_never_prints_what_json_cannot_hold(infinite: Store) -> None:
    result = CliRunner().invoke(app, ["--db", str(infinite.display), "shape", "--json"])
    assert "too large to be a finite number" in one_error(result)
    assert result.stdout == ""


def test_a_pose_too_large_to_be_finite_is_a_400(store: Store, http: TestClient) -> None:
    store.add_device("Guide", NewDevice(type="rail", x=1e308, joint="x", id=40))
    r = http.get("/api/v1/devices/40/pose", params={"joint": "40=1e308"})
    assert r.status_code == 400 and "device 40's pose is not finite" in r.json()["error"]
    assert http.get("/api/v1/devices/40/pose", params={"joint": "40=1"}).status_code == 200


def test_etag_and_304_follow_what_the_answer_depends_on(store: Store, http: TestClient) -> None:
    first = http.get("/api/v1/settings/HAD_GPS/0")
    etag = first.headers["etag"]
    assert etag == f'"s{store.answer_revision()}"'  # the selected robot (test_http_caching)
    again = http.get("/api/v1/settings/HAD_GPS/0", headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""
    store.set_key("HAD_GPS", "0", "baud_rate", "9600", robots=["Guide"])
    moved = http.get("/api/v1/settings/HAD_GPS/0", headers={"If-None-Match": etag})
    assert moved.status_code == 200 and moved.headers["etag"] != etag
    assert "baud_rate = 9600" in moved.json()["config"]


def test_changes_long_poll_wakes_up_on_a_commit(store: Store, http: TestClient) -> None:
    since = store.revision()
    t0 = time.monotonic()
    idle = http.get("/api/v1/changes", params={"since": since, "wait": 0.2}).json()
    assert idle == {"revision": since, "changed": False}
    assert time.monotonic() - t0 >= 0.2
    committed: list[float] = []

    def edit() -> None:
        time.sleep(0.3)
        with open_store(store.url) as other:
            other.set_param("max_v", "1.0", robots=["Guide"])
        committed.append(time.monotonic())

    writer = threading.Thread(target=edit)
    writer.start()
    got = http.get("/api/v1/changes", params={"since": since, "wait": 10}).json()
    woke = time.monotonic()
    writer.join()
    assert got == {"revision": since + 1, "changed": True}
    assert woke - committed[0] < 0.5  # polled every 10 ms, not at the 10 s deadline


def test_a_foreign_host_header_is_refused(store: Store) -> None:
    with TestClient(asgi(store, "127.0.0.1", 8642), base_url="http://evil.example:8642") as c:
        r = c.get("/api/v1/robots")
    assert r.status_code == 421 and "DNS rebinding" in r.json()["error"]
    with TestClient(asgi(store, "127.0.0.1", 8642), base_url="http://localhost:8642") as c:
        assert c.get("/api/v1/robots").status_code == 200


def test_the_openapi_spec_lists_every_route(store: Store) -> None:
    with TestClient(create_app(store)) as c:
        spec = c.get("/api/v1/openapi.json").json()
    assert spec["openapi"].startswith("3.1")
    for path in ("/robot-name", "/robots", "/params/{name}", "/settings/{module}/{alias}",
                 "/aliases/{module}", "/shape", "/devices", "/devices/{device_id}/pose",
                 "/changes"):  # fmt: skip
        assert f"/api/v1{path}" in spec["paths"], path


def test_the_client_answers_like_the_store(store: Store, http: TestClient) -> None:
    remote = RemoteStore(http=http)
    assert remote.robot_name() == store.robot_name()
    assert remote.robots() == store.robots()
    for robot in store.robots():
        assert remote.get_param("model", robot) == store.get_param("model", robot)
        assert remote.shape_2d(robot) == store.shape_2d(robot)
        assert remote.all_logical_devices(robot) == store.all_logical_devices(robot)
        assert remote.aliases("HAD_GPS", robot) == store.aliases("HAD_GPS", robot)
        assert remote.alias_count("HAD_GPS", robot) == store.alias_count("HAD_GPS", robot)
    assert remote.settings_for_module("HAD_LASER") == store.settings_for_module("HAD_LASER")
    assert remote.find_logical_devices_by_type("ptu") == store.find_logical_devices_by_type("ptu")
    far = remote.logical_device_pose(4, {1: 30.0, 2: -20.0, 3: 45.0}, "Porter")
    near = store.logical_device_pose(4, {1: 30.0, 2: -20.0, 3: 45.0}, "Porter")
    assert far.pose.to_json() == pytest.approx(near.pose.to_json(), abs=1e-9)
    assert (far.chain, far.static, far.joints) == (near.chain, near.static, near.joints)
    assert remote.revision() == store.revision()
    assert remote.robot_revision("Guide") == store.robot_revision("Guide")
    assert remote.history("Guide") == store.history("Guide")  # ChangesetInfo, as the store's
    with pytest.raises(NotFoundError, match="unknown robot 'Nobody'"):
        remote.get_param("model", "Nobody")
    with pytest.raises(UsageError, match="no joint"):
        remote.logical_device_pose(5, {2: 1.0}, "Guide")


def test_serve_on_a_missing_store_is_one_line_before_binding(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from rpdstore.cli import app

    result = CliRunner().invoke(app, ["--db", str(tmp_path / "none.sqlite"), "serve"])
    assert result.exit_code == 1, result.output
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: no store at"), lines
    assert not (tmp_path / "none.sqlite").exists()


def test_the_client_says_in_one_line_when_no_server_answers() -> None:
    from rpdstore.errors import StoreError

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with (
        RemoteStore(f"http://127.0.0.1:{port}") as remote,
        pytest.raises(StoreError, match="cannot reach the rpdstore server") as caught,
    ):
        remote.robots()
    assert "\n" not in str(caught.value)
