"""Profiles in the editor over HTTP (no browser), on SQLite and PostgreSQL: the profile
pages, a layered robot's layers on its page (the layer of each parameter and table, with
override and reset), and reset to profile through its confirm page: one changeset guarded
by the revision shown, refused without a session, a form token or a confirm."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from helpers import confirm_fields

from rpdstore.server import asgi
from rpdstore.store import Store

BASE = "http://127.0.0.1:8642"
TOKEN = "f" * 43
BOT = "model/PatrolBot"
SAME = {"Sec-Fetch-Site": "same-origin"}


@pytest.fixture
def layered(store: Store) -> Store:
    """Scout and Scout2 inherit model/PatrolBot: a fleet parameter and the GPS table
    (Scout2's own GPS text is the profile's; Scout's differs, so it stays its own)."""
    store.create_profile(BOT)
    store.profile_set_param(BOT, "fleet", "north")
    gps = store.settings_for_module("HAD_GPS", "0", "Scout2")
    store.profile_set_settings(BOT, "HAD_GPS", "0", gps)
    for r in ("Scout", "Scout2"):
        store.set_robot_profiles(r, [BOT])
    store.set_param("fleet", "south", robots=["Scout"])  # Scout's own value now
    return store


@pytest.fixture
def anon(layered: Store) -> Iterator[TestClient]:
    with TestClient(asgi(layered, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


@pytest.fixture
def web(anon: TestClient) -> TestClient:
    r = anon.post("/login", data={"token": TOKEN}, follow_redirects=False)
    assert r.status_code == 303
    return anon


def row(html: str, table: str, first: str) -> str:
    found = re.search(rf'id="{table}">(.*?)</table>', html, re.S)
    assert found, f"no table {table}"
    r = re.search(rf"<tr[^>]*><td>{re.escape(first)}</td>(.*?)</tr>", found.group(1), re.S)
    assert r, f"no row {first} in {table}"
    return r.group(1)


def test_the_profiles_pages(layered: Store, anon: TestClient) -> None:
    html = anon.get("/profiles").text
    assert f'href="/profiles/{BOT}"' in html
    assert re.search(r'PatrolBot</a></td><td class="num">2</td><td class="num">1<', html)
    page = anon.get(f"/profiles/{BOT}")
    assert page.status_code == 200
    assert 'href="/robots/Scout"' in page.text and 'href="/robots/Scout2"' in page.text
    assert "<td>fleet</td><td><code>north</code>" in page.text and "HAD_GPS:0" in page.text
    assert anon.get("/profiles/model%2FPatrolBot").status_code == 200
    missing = anon.get("/profiles/nope")
    assert missing.status_code == 404 and "no profile" in missing.text
    assert 'href="/profiles"' in anon.get("/").text  # in the top bar


def test_a_layered_robot_shows_where_each_value_comes_from(layered: Store, web: TestClient) -> None:
    html = web.get("/robots/Scout").text
    assert f'inherits <a href="/profiles/{BOT}">{BOT}</a>' in html
    fleet = row(html, "param-layers", "fleet")
    assert "this robot" in fleet and f"overrides {BOT}" in fleet and "reset to profile" in fleet
    model = row(html, "param-layers", "model")
    assert "this robot" in model and "reset to profile" not in model  # no profile sets it
    gps = row(html, "table-layers", "HAD_GPS:0")
    assert "this robot" in gps and "reset=" not in gps and "/reset?module=HAD_GPS" in gps
    html2 = web.get("/robots/Scout2").text
    fleet2 = row(html2, "param-layers", "fleet")
    assert f'<a href="/profiles/{BOT}">{BOT}</a>' in fleet2 and 'href="#params-form"' in fleet2
    assert "reset to profile" not in fleet2
    gps2 = row(html2, "table-layers", "HAD_GPS:0")
    assert BOT in gps2 and "override here" in gps2 and "reset to profile" not in gps2
    assert 'id="layers"' not in web.get("/robots/Guide").text  # inherits nothing


def test_keys_from_a_layer_are_named(layered: Store, web: TestClient) -> None:
    layered.profile_set_key(BOT, "HAD_GPS", "0", "baud_rate", "9600")
    gps = row(web.get("/robots/Scout2").text, "table-layers", "HAD_GPS:0")
    assert f"{BOT}, keys from {BOT}" in gps


def test_reset_to_profile_goes_through_its_confirm_page(layered: Store, web: TestClient) -> None:
    page = web.get("/robots/Scout/reset", params={"param": "fleet"})
    assert page.status_code == 200
    assert "south" in page.text and "north" in page.text  # the diff it makes
    fields = confirm_fields(page.text)
    assert fields["param"] == "fleet" and fields["step"] == "confirm"
    before = layered.revision()
    r = web.post("/robots/Scout/reset", data=fields, headers=SAME, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/robots/Scout?")
    assert layered.get_param("fleet", "Scout") == "north"
    assert layered.revision() == before + 1
    assert layered.explain("Scout", param="fleet").setters[0].layer == BOT
    # the robot page no longer offers it
    assert "reset to profile" not in row(web.get("/robots/Scout").text, "param-layers", "fleet")
    again = web.post("/robots/Scout/reset", data=fields, headers=SAME)
    assert again.status_code in (400, 409) and layered.revision() == before + 1


def test_a_table_reset(layered: Store, web: TestClient) -> None:
    query = {"module": "HAD_GPS", "alias": "0"}
    page = web.get("/robots/Scout/reset", params=query)
    fields = confirm_fields(page.text)
    assert fields["module"] == "HAD_GPS" and fields["alias"] == "0"
    r = web.post("/robots/Scout/reset", data=fields, headers=SAME)
    assert r.status_code == 200
    want = layered.settings_for_module("HAD_GPS", "0", "Scout2")
    assert layered.settings_for_module("HAD_GPS", "0", "Scout") == want


def test_a_reset_is_guarded(layered: Store, web: TestClient) -> None:
    fields = confirm_fields(web.get("/robots/Scout/reset", params={"param": "fleet"}).text)
    before = layered.revision()
    # no confirm step: back to the confirm page
    unconfirmed = {k: v for k, v in fields.items() if k != "step"}
    r = web.post("/robots/Scout/reset", data=unconfirmed, headers=SAME, follow_redirects=False)
    assert r.status_code == 303 and "/robots/Scout/reset?param=fleet" in r.headers["location"]
    # a wrong form token, a foreign site
    bad = web.post("/robots/Scout/reset", data={**fields, "csrf": "x"}, headers=SAME)
    assert bad.status_code == 403
    foreign = web.post("/robots/Scout/reset", data=fields, headers={"Sec-Fetch-Site": "cross-site"})
    assert foreign.status_code == 403
    # the robot changed since the page: nothing is reset, the page shows it as it is
    layered.set_param("model", "X", robots=["Scout"])
    stale = web.post("/robots/Scout/reset", data=fields, headers=SAME)
    assert stale.status_code == 409 and "nothing was reset" in stale.text
    assert layered.get_param("fleet", "Scout") == "south"
    assert layered.revision() == before + 1
    # nothing to reset to
    assert web.get("/robots/Guide/reset", params={"param": "model"}).status_code == 400
    assert web.get("/robots/Scout2/reset", params={"param": "fleet"}).status_code == 400
    assert web.get("/robots/Nobody/reset", params={"param": "x"}).status_code == 404


def test_a_reset_needs_a_session(layered: Store, anon: TestClient) -> None:
    page = anon.get("/robots/Scout/reset", params={"param": "fleet"})
    assert page.status_code == 200 and 'id="confirm"' not in page.text and "Log in" in page.text
    r = anon.post("/robots/Scout/reset", data={"param": "fleet", "step": "confirm", "rev": "1"})
    assert r.status_code == 401 and layered.get_param("fleet", "Scout") == "south"
