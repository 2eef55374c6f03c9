"""Profiles over HTTP, on SQLite and PostgreSQL: the reads (list, a profile, a robot's
profiles, explain), the writes (each one changeset, with the robots it changed; a dry run
answers their diffs and writes nothing), the token, and errors as the other routes'."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from rpdstore.server import asgi
from rpdstore.store import Store

BASE = "http://127.0.0.1:8642"
TOKEN = "p" * 43
AUTH = {"Authorization": f"Bearer {TOKEN}"}
API = "/api/v1"
BOT = "model/PatrolBot"


@pytest.fixture
def http(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


@pytest.fixture
def layered(store: Store) -> Store:
    """Scout and Scout2 inherit model/PatrolBot, which sets a fleet parameter."""
    store.create_profile(BOT)
    store.profile_set_param(BOT, "fleet", "north")
    for r in ("Scout", "Scout2"):
        store.set_robot_profiles(r, [BOT])
    return store


def test_profiles_are_listed_and_shown_by_a_name_holding_a_slash(
    layered: Store, http: TestClient
) -> None:
    r = http.get(f"{API}/profiles")
    assert r.status_code == 200
    assert r.json() == {
        "profiles": [{"name": BOT, "robots": 2, "params": 1, "tables": 0, "keys": 0}]
    }
    shown = http.get(f"{API}/profiles/{BOT}").json()
    assert shown["name"] == BOT and shown["params"] == [["fleet", "north"]]
    assert shown["robots"] == ["Scout", "Scout2"]
    assert http.get(f"{API}/profiles/model%2FPatrolBot").json() == shown  # encoded too
    missing = http.get(f"{API}/profiles/model/Nope")
    assert missing.status_code == 404 and "no profile 'model/Nope'" in missing.json()["error"]


def test_a_robots_profiles_and_explain(layered: Store, http: TestClient) -> None:
    assert http.get(f"{API}/robots/Scout/profiles").json() == {
        "robot": "Scout",
        "profiles": [BOT],
    }
    assert http.get(f"{API}/robots/Guide/profiles").json()["profiles"] == []
    assert http.get(f"{API}/robots/Nobody/profiles").status_code == 404
    # the robot resource is still the robot resource
    assert http.get(f"{API}/robots/Scout").json()["robot"] == "Scout"
    e = http.get(f"{API}/robots/Scout/explain", params={"param": "fleet"}).json()
    assert e["value"] == "north" and e["layers"][0]["layer"] == BOT
    assert e["layers"][0]["how"] == "param"
    key = {"module": "HAD_GPS", "alias": "0", "key": "baud_rate"}
    k = http.get(f"{API}/robots/Scout/explain", params=key).json()
    assert k["value"] == "4800" and k["layers"][0]["layer"] == "robot Scout"
    assert k["layers"][0]["how"] == "table" and k["layers"][0]["line"] == 3
    bad = http.get(f"{API}/robots/Scout/explain")
    assert bad.status_code == 400 and "explain a parameter" in bad.json()["error"]


def test_writes_need_the_token(layered: Store, http: TestClient) -> None:
    before = layered.revision()
    r = http.put(f"{API}/profiles/{BOT}/params/fleet", json={"value": "south"})
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    wrong = {"Authorization": "Bearer " + "x" * 43}
    assert http.post(f"{API}/profiles", json={"name": "x"}, headers=wrong).status_code == 401
    assert layered.revision() == before


def test_a_read_only_server_refuses_profile_writes(layered: Store) -> None:
    with TestClient(asgi(layered, "127.0.0.1", 8642), base_url=BASE) as c:
        r = c.post(f"{API}/profiles", json={"name": "x"}, headers=AUTH)
        assert r.status_code == 403 and "read-only" in r.json()["error"]
        assert c.get(f"{API}/profiles").status_code == 200


def test_a_param_edit_reaches_every_robot_in_one_changeset(
    layered: Store, http: TestClient
) -> None:
    before = layered.revision()
    url = f"{API}/profiles/{BOT}/params/fleet"
    dry = http.put(url, params={"dry_run": "true"}, json={"value": "south"}, headers=AUTH)
    assert dry.status_code == 200
    body = dry.json()
    assert body["dry_run"] is True and body["changeset"] is None
    assert body["changed"] == 2 and body["robots"] == ["Scout", "Scout2"]
    assert [c["robot"] for c in body["changes"]] == ["Scout", "Scout2"]
    assert any("south" in line for line in body["changes"][0]["diff"])
    assert layered.revision() == before and layered.get_param("fleet", "Scout") == "north"

    r = http.put(url, json={"value": "south"}, headers=AUTH | {"X-Rpdstore-Actor": "ana"})
    assert r.status_code == 200
    done = r.json()
    assert done["changeset"] == before + 1 and done["dry_run"] is False
    assert done["users"] == 2 and done["changed"] == 2 and done["changes"] == []
    assert layered.get_param("fleet", "Scout2") == "south"
    assert layered.history()[0].actor == "ana"

    gone = http.delete(url, headers=AUTH)
    assert gone.status_code == 200 and gone.json()["robots"] == ["Scout", "Scout2"]
    missing = http.delete(url, headers=AUTH)
    assert missing.status_code == 404 and "sets no parameter" in missing.json()["error"]


def test_tables_and_keys(layered: Store, http: TestClient) -> None:
    table = f"{API}/profiles/{BOT}/settings/HAD_IMU/0"
    text = "[imu]\nrate = 100\n"
    r = http.put(table, json={"config": text}, headers=AUTH)
    assert r.status_code == 200 and r.json()["changed"] == 2
    assert layered.settings_for_module("HAD_IMU", "0", "Scout") == text
    k = http.patch(table, json={"key": "rate", "value": "200", "section": "imu"}, headers=AUTH)
    assert k.status_code == 200
    assert "rate = 200" in layered.settings_for_module("HAD_IMU", "0", "Scout2")
    shown = http.get(f"{API}/profiles/{BOT}").json()
    assert shown["keys"] == [["HAD_IMU", "0", "imu", "rate", "200"]]
    unkey = http.delete(f"{table}/keys/rate", params={"section": "imu"}, headers=AUTH)
    assert unkey.status_code == 200
    assert "rate = 100" in layered.settings_for_module("HAD_IMU", "0", "Scout2")
    assert http.delete(f"{table}/keys/rate", headers=AUTH).status_code == 404
    assert http.delete(table, headers=AUTH).status_code == 200
    assert "HAD_IMU" not in [s.module for s in layered.robot_view("Scout").settings]
    assert http.delete(table, headers=AUTH).status_code == 404
    bad = http.patch(table, json={"key": "a", "value": "x\ny"}, headers=AUTH)
    assert bad.status_code == 400
    assert http.put(table, json={}, headers=AUTH).status_code == 422


def test_create_remove_and_a_robots_profile_list(layered: Store, http: TestClient) -> None:
    made = http.post(f"{API}/profiles", json={"name": "site/lab"}, headers=AUTH)
    assert made.status_code == 201 and made.json()["changeset"] is not None
    again = http.post(f"{API}/profiles", json={"name": "site/lab"}, headers=AUTH)
    assert again.status_code == 409 and "exists already" in again.json()["error"]
    assert http.post(f"{API}/profiles", json={"name": " "}, headers=AUTH).status_code == 400
    assert http.post(f"{API}/profiles", json={}, headers=AUTH).status_code == 422
    http.put(f"{API}/profiles/site/lab/params/fleet", json={"value": "lab"}, headers=AUTH)

    url = f"{API}/robots/Guide/profiles"
    dry = http.put(url, params={"dry_run": 1}, json={"profiles": ["site/lab"]}, headers=AUTH)
    assert dry.json()["dry_run"] and dry.json()["changes"][0]["robot"] == "Guide"
    assert layered.robot_profiles("Guide") == ()
    r = http.put(url, json={"profiles": ["site/lab"]}, headers=AUTH)
    assert r.status_code == 200 and r.json()["robots"] == ["Guide"]
    assert layered.get_param("fleet", "Guide") == "lab"
    assert http.get(url).json()["profiles"] == ["site/lab"]
    chain = {"profiles": [BOT, "site/lab"], "adopt": True}
    assert http.put(f"{API}/robots/Scout/profiles", json=chain, headers=AUTH).status_code == 200
    assert layered.get_param("fleet", "Scout") == "lab"
    unknown = http.put(url, json={"profiles": ["nope"]}, headers=AUTH)
    assert unknown.status_code == 404
    twice = http.put(url, json={"profiles": [BOT, BOT]}, headers=AUTH)
    assert twice.status_code == 400
    nobody = http.put(f"{API}/robots/Nobody/profiles", json={"profiles": []}, headers=AUTH)
    assert nobody.status_code == 404

    in_use = http.delete(f"{API}/profiles/site/lab", headers=AUTH)
    assert in_use.status_code == 409 and "inherited by 2 robots" in in_use.json()["error"]
    http.put(url, json={"profiles": []}, headers=AUTH)
    http.put(f"{API}/robots/Scout/profiles", json={"profiles": [BOT]}, headers=AUTH)
    assert http.delete(f"{API}/profiles/site/lab", headers=AUTH).status_code == 200
    assert http.delete(f"{API}/profiles/site/lab", headers=AUTH).status_code == 404
    assert [p["name"] for p in http.get(f"{API}/profiles").json()["profiles"]] == [BOT]


def test_the_spec_documents_the_profile_routes(store: Store, http: TestClient) -> None:
    paths = http.get(f"{API}/openapi.json").json()["paths"]
    for path, methods in {
        "/profiles": {"get", "post"},
        "/profiles/{profile}": {"get", "delete"},
        "/profiles/{profile}/params/{name}": {"put", "delete"},
        "/profiles/{profile}/settings/{module}/{alias}": {"put", "patch", "delete"},
        "/profiles/{profile}/settings/{module}/{alias}/keys/{key}": {"delete"},
        "/robots/{robot}/profiles": {"get", "put"},
        "/robots/{robot}/explain": {"get"},
    }.items():
        assert methods <= set(paths[f"{API}{path}"]), path
