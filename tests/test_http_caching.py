"""HTTP caching of the run-time reads: per-robot ETags, If-None-Match, HEAD, gzip, Vary."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from rpdstore.edit import NewDevice
from rpdstore.server import asgi
from rpdstore.server.caching import entity_tags, none_match
from rpdstore.store import Store

API = "/api/v1"
BASE = "http://127.0.0.1:8642"
#: Every run-time route, as (path, query) with a robot the device sample has.
RUNTIME = [
    ("/robot-name", {}),
    ("/params/model", {}),
    ("/params/HAD_GPS:num_alias", {}),
    ("/settings/HAD_GPS/0", {}),
    ("/aliases/HAD_GPS", {}),
    ("/shape", {}),
    ("/devices", {}),
    ("/devices", {"type": "sonar"}),
    ("/devices/1/pose", {}),
]


@pytest.fixture
def http(store: Store) -> Iterator[TestClient]:
    # Uncompressed unless a test asks for gzip: a compressed answer's ETag is weak.
    identity = {"Accept-Encoding": "identity"}
    with TestClient(asgi(store, "127.0.0.1", 8642), base_url=BASE, headers=identity) as client:
        yield client


def robot_tag(http: TestClient, robot: str) -> str:
    """The robot's write ETag, as ``GET /robots/{robot}`` gives it."""
    return str(http.get(f"{API}/robots/{robot}").headers["etag"])


@pytest.mark.parametrize(
    ("header", "etag", "answer"),
    [
        ('"c5"', '"c5"', '"c5"'),
        ('W/"c5"', '"c5"', 'W/"c5"'),  # weak comparison; the 304 repeats the tag as held
        ('"c5"', 'W/"c5"', '"c5"'),
        ('"c4", "c5"', '"c5"', '"c5"'),
        (' "c4" ,, W/"c5" , ', '"c5"', 'W/"c5"'),
        ('"a,b"', '"a,b"', '"a,b"'),  # a comma inside a tag is part of it
        ("*", '"c5"', "*"),
        (" * ", '"c5"', "*"),
        ('"c4"', '"c5"', None),
        ('"c5-text"', '"c5"', None),
        ('"c5"', '"s5"', None),
        ("c5", '"c5"', None),  # unquoted: malformed, so it matches nothing
        ('"c5" "c6"', '"c5"', None),
        ('"c5', '"c5"', None),
        ('w/"c5"', '"c5"', None),  # W/ is case-sensitive
        ("", '"c5"', None),
        (None, '"c5"', None),
    ],
)
def test_if_none_match_is_a_list_compared_weakly(
    header: str | None, etag: str, answer: str | None
) -> None:
    assert none_match(header, etag) == answer


def test_entity_tags_parses_the_list() -> None:
    assert entity_tags('"a", W/"b",""') == [(False, '"a"'), (True, '"b"'), (False, '""')]
    assert entity_tags("*") is None
    assert entity_tags('"a" junk') == []


def test_a_named_robot_answers_with_its_write_etag(store: Store, http: TestClient) -> None:
    for path, query in RUNTIME:
        r = http.get(API + path, params={**query, "robot": "Porter"})
        assert r.status_code == 200, (path, r.text)
        assert r.headers["etag"] == robot_tag(http, "Porter"), path
        assert r.headers["cache-control"] == "no-cache"


def test_an_edit_of_one_robot_keeps_the_others_cached(store: Store, http: TestClient) -> None:
    url = f"{API}/settings/HAD_GPS/0"
    guide = http.get(url, params={"robot": "Guide"}).headers["etag"]
    porter = http.get(url, params={"robot": "Porter"}).headers["etag"]
    store.set_key("HAD_GPS", "0", "baud_rate", "19200", robots=["Porter"])
    same = http.get(url, params={"robot": "Guide"}, headers={"If-None-Match": guide})
    assert same.status_code == 304 and same.content == b"" and same.headers["etag"] == guide
    moved = http.get(url, params={"robot": "Porter"}, headers={"If-None-Match": porter})
    assert moved.status_code == 200 and "baud_rate = 19200" in moved.json()["config"]
    assert moved.headers["etag"] == robot_tag(http, "Porter") != porter


def test_the_selected_robot_etag_moves_with_the_selection(store: Store, http: TestClient) -> None:
    url = f"{API}/params/model"
    # One changeset touching both robots: their revisions are equal, so only the
    # selection's revision can tell the two answers apart.
    store.set_param("model", "same-changeset", robots=["Guide", "Porter"])
    store.select("Guide")
    first = http.get(url)
    tag = first.headers["etag"]
    assert first.json()["robot"] == "Guide" and tag.startswith('"s')
    assert tag not in (robot_tag(http, "Guide"), robot_tag(http, "Porter"))  # not a write ETag
    assert http.get(url, headers={"If-None-Match": tag}).status_code == 304
    store.set_param("model", "edited", robots=["Scout"])  # another robot: still current
    assert http.get(url, headers={"If-None-Match": tag}).status_code == 304
    store.select("Porter")
    moved = http.get(url, headers={"If-None-Match": tag})
    assert moved.status_code == 200 and moved.json()["robot"] == "Porter"
    tag = moved.headers["etag"]
    store.rename_robot("Porter", "Porter-2")  # the selected robot's name is in every answer
    renamed = http.get(f"{API}/robot-name", headers={"If-None-Match": tag})
    assert renamed.status_code == 200 and renamed.json() == {"robot": "Porter-2"}
    store.set_param("model", "X", robots=["Porter-2"])
    assert http.get(url, headers={"If-None-Match": renamed.headers["etag"]}).status_code == 200


def test_global_routes_keep_the_store_revision(store: Store, http: TestClient) -> None:
    for path in ("/robots", "/history", "/history?robot=Guide", "/changesets/1"):
        assert http.get(API + path).headers["etag"] == f'"r{store.revision()}"', path


def test_error_answers_carry_no_etag(http: TestClient) -> None:
    for path, query in RUNTIME:
        r = http.get(API + path, params={**query, "robot": "Nobody"})
        assert r.status_code == 404 and "etag" not in r.headers, path
        assert r.json() == {
            "error": "unknown robot 'Nobody'; robots: 'Guide', 'Porter', 'Scout', 'Scout2'"
        }
    r = http.get(f"{API}/params/nope", headers={"If-None-Match": "*"})
    assert r.status_code == 404 and "etag" not in r.headers


def test_star_matches_only_a_representation_there_is(http: TestClient) -> None:
    r = http.get(f"{API}/settings/HAD_GPS/0", headers={"If-None-Match": "*"})
    assert r.status_code == 304 and r.headers["etag"].startswith('"s')
    assert http.get(f"{API}/settings/HAD_GPS/9", headers={"If-None-Match": "*"}).status_code == 404
    assert http.get(f"{API}/robots/Guide", headers={"If-None-Match": "*"}).status_code == 304
    assert http.get(f"{API}/robots/Nobody", headers={"If-None-Match": "*"}).status_code == 404


def test_the_text_representation_has_its_own_etag(http: TestClient) -> None:
    url = f"{API}/settings/HAD_GPS/0"
    as_json = http.get(url, params={"robot": "Guide"})
    as_text = http.get(url, params={"robot": "Guide"}, headers={"Accept": "text/plain"})
    assert as_text.headers["etag"] == as_json.headers["etag"][:-1] + '-text"'
    for r in (as_json, as_text):
        assert r.headers["vary"] == "Accept, Accept-Encoding"
    again = http.get(url, params={"robot": "Guide"}, headers={"Accept": "text/plain",
                     "If-None-Match": as_json.headers["etag"]})  # fmt: skip
    assert again.status_code == 200 and again.text == as_text.text


def test_a_304_has_the_headers_of_its_200(http: TestClient) -> None:
    url = f"{API}/settings/HAD_GPS/0"
    ok = http.get(url)
    same = http.get(url, headers={"If-None-Match": ok.headers["etag"]})
    assert same.status_code == 304
    for name in ("etag", "cache-control", "vary"):
        assert same.headers[name] == ok.headers[name], name


def test_big_answers_are_gzipped_with_a_weak_etag(store: Store, http: TestClient) -> None:
    url = f"{API}/devices"
    big = http.get(url, params={"robot": "Guide"}, headers={"Accept-Encoding": "gzip"})
    assert big.headers["content-encoding"] == "gzip"
    assert int(big.headers["content-length"]) < len(big.content)  # httpx decoded it
    strong = robot_tag(http, "Guide")
    assert big.headers["etag"] == f"W/{strong}"
    assert big.headers["vary"] == "Accept-Encoding"  # named once, though gzip adds it too
    same = http.get(
        url,
        params={"robot": "Guide"},
        headers={"Accept-Encoding": "gzip", "If-None-Match": f"W/{strong}"},
    )
    assert same.status_code == 304 and same.headers["etag"] == f"W/{strong}"
    plain = http.get(url, params={"robot": "Guide"}, headers={"Accept-Encoding": "identity"})
    assert "content-encoding" not in plain.headers and plain.headers["etag"] == strong
    assert plain.json() == big.json()
    small = http.get(f"{API}/robot-name", headers={"Accept-Encoding": "gzip"})
    assert "content-encoding" not in small.headers and not small.headers["etag"].startswith("W/")


def test_the_robot_resource_keeps_the_strong_etag_if_match_needs(
    store: Store, http: TestClient
) -> None:
    r = http.get(f"{API}/robots/Guide", headers={"Accept-Encoding": "gzip"})
    assert len(r.content) > 1000 and "content-encoding" not in r.headers
    assert r.headers["etag"] == f'"c{store.robot_revision("Guide")}"'


def test_head_answers_the_get_headers_without_the_body(http: TestClient) -> None:
    paths = [API + p for p, _ in RUNTIME] + [
        f"{API}/robots", f"{API}/robots/Guide", f"{API}/history", f"{API}/changesets/1",
        f"{API}/changes", f"{API}/openapi.json", f"{API}/params/nope", "/login",
    ]  # fmt: skip
    for path, encoding in itertools.product(paths, ("identity", "gzip")):
        got = http.get(path, headers={"Accept-Encoding": encoding})
        head = http.head(path, headers={"Accept-Encoding": encoding})
        assert head.status_code == got.status_code, path
        assert head.content == b"", path
        for name in ("etag", "content-length", "content-type", "content-encoding", "vary"):
            assert head.headers.get(name) == got.headers.get(name), (path, name)
    assert http.head(f"{API}/edits").status_code == 405  # POST only: no GET to run


def test_a_new_robots_answers_move_with_its_edits(store: Store, http: TestClient) -> None:
    store.add_robot("Fresh")
    r = http.get(f"{API}/devices", params={"robot": "Fresh"})
    assert r.status_code == 200 and r.headers["etag"] == robot_tag(http, "Fresh")
    store.add_device("Fresh", NewDevice(type="laser"))
    moved = http.get(
        f"{API}/devices", params={"robot": "Fresh"}, headers={"If-None-Match": r.headers["etag"]}
    )
    assert moved.status_code == 200 and [d["type"] for d in moved.json()["devices"]] == ["laser"]
