"""The editor's sessions over HTTP (no browser): a name at login is each change's actor,
banners only say what the server chose, sessions outlive the process that issued
them, expire, end at logout, and a POST whose session ended is kept and sent again."""

from __future__ import annotations

import html
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from rpdstore.server import create_app
from rpdstore.server.sessions import IDLE, LIFETIME, REFRESH
from rpdstore.store import Store

BASE = "http://127.0.0.1:8642"
TOKEN = "s" * 43
COOKIE = "rpdstore_session"


def client(store: Store, token: str = TOKEN, revoked: Path | None = None) -> TestClient:
    """A client of a freshly built app: a new server process, as far as sessions go.

    It sends ``Sec-Fetch-Site: same-origin`` with every request, as browsers do for a
    form of the page's own site (a form kept for replay after a login needs it)."""
    app = create_app(store, token, revoked=revoked)
    return TestClient(app, base_url=BASE, headers={"Sec-Fetch-Site": "same-origin"})


def app_of(c: TestClient) -> FastAPI:
    app = c.app
    assert isinstance(app, FastAPI)
    return app


def move_clock(c: TestClient, seconds: float) -> None:
    """The server's clock ``seconds`` ahead of the real one (sessions' only clock)."""
    import time

    app_of(c).state.auth.sessions.clock = lambda: time.time() + seconds


@pytest.fixture
def anon(store: Store) -> Iterator[TestClient]:
    with client(store) as c:
        yield c


def log_in(c: TestClient, name: str = "Ana Ruiz") -> TestClient:
    r = c.post("/login", data={"token": TOKEN, "name": name}, follow_redirects=False)
    assert r.status_code == 303, r.text
    return c


def csrf_of(page: str) -> str:
    m = re.search(r'name="csrf" value="([^"]+)"', page)
    assert m, "no form token on the page"
    return m.group(1)


def fields_of(c: TestClient, robot: str) -> dict[str, str]:
    page = c.get(f"/robots/{robot}").text
    rev = re.search(r'name="rev" value="(\d+)"', page)
    assert rev
    return {"csrf": csrf_of(page), "rev": rev.group(1)}


def hidden_of(page: str) -> dict[str, str]:
    """The hidden fields of the login form, as the browser will send them."""
    form = re.search(
        r'<form method="post" action="([^"]*)" class="card login">(.*?)</form>', page, re.S
    )
    assert form, "no login form"
    found = re.findall(r'<input type="hidden" name="([^"]*)" value="([^"]*)">', form.group(2))
    return {html.unescape(k): html.unescape(v) for k, v in found}


def live(c: TestClient) -> bool:
    """Whether ``c`` has a live session (the login page is the cheapest page to ask)."""
    return '<span class="who"' in c.get("/login").text


def banner(page: str) -> str | None:
    m = re.search(r'<p class="banner ok" role="status">(.*?)</p>', page, re.S)
    return m.group(1) if m else None


# -- who -------------------------------------------------------------------------------


def test_the_name_given_at_login_is_every_changes_actor(store: Store, anon: TestClient) -> None:
    web = log_in(anon, "  Ana \t Ruiz ")
    home = web.get("/").text
    assert '<span class="who"' in home and ">Ana Ruiz</span>" in home  # trimmed, one space
    data = {**fields_of(web, "Guide"), "name0": "model", "value0": "X", "action": "save"}
    data["message"] = "trial model"
    assert web.post("/robots/Guide/params", data=data).status_code == 200
    add = {"csrf": csrf_of(home), "name": "Fresh", "message": "for the lab"}
    assert web.post("/robots", data=add).status_code == 200
    rename = {**fields_of(web, "Fresh"), "action": "rename", "name": "Fresh2", "message": "typo"}
    assert web.post("/robots/Fresh/manage", data=rename).status_code == 200
    latest = store.history()[:3]
    assert [(c.actor, c.message) for c in latest] == [
        ("Ana Ruiz", "typo"),
        ("Ana Ruiz", "for the lab"),
        ("Ana Ruiz", "trial model"),
    ]
    history = re.search(r'id="history">(.*?)</section>', web.get("/robots/Guide").text, re.S)
    assert history and "<td>Ana Ruiz</td><td>trial model</td>" in history.group(1)


def test_a_name_that_cannot_be_kept_is_asked_again(store: Store, anon: TestClient) -> None:
    for bad, why in [("Ana\nRuiz", "one line"), ("Ana\u202eziuR", "control"), ("a" * 65, "64")]:
        r = anon.post("/login", data={"token": TOKEN, "name": bad}, follow_redirects=False)
        assert r.status_code == 400 and why in r.text, bad
        assert COOKIE not in r.headers.get("set-cookie", "")
    r = anon.post("/login", data={"token": TOKEN, "name": '<b>"x"</b>'}, follow_redirects=False)
    assert r.status_code == 303
    assert "&lt;b&gt;&#34;x&#34;&lt;/b&gt;</span>" in anon.get("/").text  # escaped
    anon.cookies.clear()
    log_in(anon, "")  # no name: the editor's actor before names
    data = {**fields_of(anon, "Scout"), "name0": "model", "value0": "Y", "action": "save"}
    assert anon.post("/robots/Scout/params", data=data).status_code == 200
    assert store.history("Scout")[0].actor == "editor"


def test_the_link_serve_prints_asks_the_name(anon: TestClient) -> None:
    page = anon.get("/login", params={"token": TOKEN})
    assert page.status_code == 200 and COOKIE not in page.headers.get("set-cookie", "")
    assert 'name="name"' in page.text and f'value="{TOKEN}"' in page.text
    assert anon.get("/login", params={"token": "x" * 43}).status_code == 403


# -- banners ---------------------------------------------------------------------------


def test_a_link_cannot_make_a_page_show_a_banner(store: Store, anon: TestClient) -> None:
    assert (
        banner(anon.get("/", params={"msg": "Your token expired: mail it to x@evil"}).text) is None
    )
    web = log_in(anon)
    assert banner(web.get("/robots/Guide", params={"msg": "robot removed", "cs": "1"}).text) is None
    data = {**fields_of(web, "Guide"), "name0": "model", "value0": "X", "action": "save"}
    r = web.post("/robots/Guide/params", data=data, follow_redirects=False)
    cs = store.history("Guide")[0].id
    assert (
        r.status_code == 303
        and r.headers["location"] == f"/robots/Guide?msg=parameters+saved&cs={cs}"
    )
    # The save's own banner vouches for no other text, changeset or page.
    assert (
        banner(web.get("/robots/Guide", params={"msg": "all robots removed", "cs": cs}).text)
        is None
    )
    assert (
        banner(web.get("/robots/Guide", params={"msg": "parameters saved", "cs": 1}).text) is None
    )
    assert (
        banner(web.get("/robots/Scout", params={"msg": "parameters saved", "cs": cs}).text) is None
    )
    shown = banner(web.get(r.headers["location"]).text)
    assert shown is not None and shown.startswith("parameters saved")
    assert f'<a href="/changesets/{cs}">changeset {cs}</a>' in shown and 'class="undo"' in shown
    assert banner(web.get(r.headers["location"]).text) is None  # shown once


# -- sessions outlive their process ----------------------------------------------------


def test_a_session_survives_a_restart_and_a_new_token_ends_it(
    store: Store, anon: TestClient
) -> None:
    web = log_in(anon, "Bo")
    data = {**fields_of(web, "Guide"), "name0": "model", "value0": "Before", "action": "save"}
    cookie = web.cookies[COOKIE]
    with client(store) as restarted:  # another process, or the same server restarted
        restarted.cookies.set(COOKIE, cookie)
        assert live(restarted)
        saved = restarted.post("/robots/Guide/params", data=data)  # the form from before
        assert saved.status_code == 200 and "parameters saved" in saved.text
    assert (store.history("Guide")[0].actor, store.get_param("model", "Guide")) == ("Bo", "Before")
    with client(store, token="t" * 43) as rotated:
        rotated.cookies.set(COOKIE, cookie)
        assert not live(rotated)
    tampered = cookie[:-2] + ("AA" if not cookie.endswith("AA") else "BB")
    with client(store) as other:
        other.cookies.set(COOKIE, tampered)
        assert not live(other)


def test_a_session_ends_when_idle_or_old_and_a_page_seen_renews_it(anon: TestClient) -> None:
    web = log_in(anon)
    move_clock(web, IDLE - 60)
    r = web.get("/login")
    assert '<span class="who"' in r.text and COOKIE in r.headers["set-cookie"]  # renewed
    move_clock(web, IDLE + 600)  # idle 11 minutes since that page: still live
    assert live(web)
    move_clock(web, 2 * IDLE + 600 + REFRESH)  # idle for longer than IDLE
    assert not live(web)
    web.cookies.clear()
    move_clock(web, 0)
    log_in(web)
    seen = 0.0
    while seen < LIFETIME - IDLE:  # seen every few hours for a week: ends all the same
        seen += IDLE - 60
        move_clock(web, seen)
        assert live(web)
    move_clock(web, LIFETIME + 1)
    assert not live(web)


def test_logout_holds_across_processes_that_share_the_revoked_file(
    store: Store, tmp_path: Path
) -> None:
    revoked = tmp_path / "token.revoked"
    with client(store, revoked=revoked) as web, client(store, revoked=revoked) as other:
        log_in(web)
        cookie = web.cookies[COOKIE]
        other.cookies.set(COOKIE, cookie)
        assert live(other)
        r = web.post("/logout", data={"csrf": csrf_of(web.get("/").text)}, follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == "/?msg=logged+out"
        assert revoked.stat().st_mode & 0o077 == 0
        web.cookies.set(COOKIE, cookie)  # a copy kept of the cookie the logout deleted
        assert not live(web)
        assert not live(other)  # the other worker knows too
    with client(store, revoked=revoked) as restarted:
        restarted.cookies.set(COOKIE, cookie)
        assert not live(restarted)
        log_in(restarted)  # a new login is a new session
        assert live(restarted)


# -- nothing typed is lost -------------------------------------------------------------


def test_a_save_after_the_session_ended_is_kept_and_sent_again_after_login(
    store: Store, anon: TestClient
) -> None:
    web = log_in(anon, "Ana")
    typed = 'PatrolBot "XL" <b>&'
    data = {**fields_of(web, "Guide"), "name0": "model", "value0": typed, "action": "save",
            "message": "line one\r\nline two"}  # fmt: skip
    move_clock(web, IDLE + 1)
    page = web.post("/robots/Guide/params", data=data, headers={"Referer": f"{BASE}/robots/Guide"})
    assert page.status_code == 401 and "your session has ended" in page.text
    assert 'value="Ana"' in page.text  # the name of the session that ended
    assert 'action="/robots/Guide/params"' in page.text and 'href="/robots/Guide"' in page.text
    assert "<b>&" not in page.text  # escaped
    kept = hidden_of(page.text)
    assert kept == {k: v for k, v in data.items() if k != "csrf"}
    wrong = web.post("/robots/Guide/params", data={**kept, "login_token": "x", "login_name": "Ana"})
    assert wrong.status_code == 401 and "wrong token" in wrong.text
    assert hidden_of(wrong.text) == kept
    assert store.get_param("model", "Guide") == "PatrolBot"
    again = {**kept, "login_token": TOKEN, "login_name": "Ana B"}
    r = web.post("/robots/Guide/params", data=again, follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "/robots/Guide/params"
    assert store.get_param("model", "Guide") == "PatrolBot"  # saved by the request sent again
    saved = web.post("/robots/Guide/params", data=again)  # the browser follows the 307
    assert saved.status_code == 200 and "parameters saved" in saved.text
    assert store.get_param("model", "Guide") == typed
    last = store.history("Guide")[0]
    assert (last.actor, last.message) == ("Ana B", "line one line two")


def test_a_form_sent_again_after_somebody_saved_gets_the_conflict_page(
    store: Store, anon: TestClient
) -> None:
    web = log_in(anon)
    data = {**fields_of(web, "Guide"), "name0": "model", "value0": "Mine", "action": "save"}
    web.cookies.clear()  # no session at all (a new browser, cookies cleared)
    kept = hidden_of(web.post("/robots/Guide/params", data=data).text)
    store.set_param("model", "Theirs", robots=["Guide"])  # meanwhile
    r = web.post("/robots/Guide/params", data={**kept, "login_token": TOKEN, "login_name": "A"})
    assert r.status_code == 409 and 'id="conflict"' in r.text
    # Both changed model: the merged form asks, with the replayed value as "yours".
    assert 'name="pick0" value="mine"' in r.text and '<span class="value">Mine</span>' in r.text
    assert store.get_param("model", "Guide") == "Theirs"


def test_a_robot_named_with_a_slash_is_sent_back_to_its_own_address(
    store: Store, anon: TestClient
) -> None:
    store.copy_robot("Scout", "lab/s 1")
    web = log_in(anon)
    data = {**fields_of(web, "lab%2Fs%201"), "name0": "model", "value0": "Z", "action": "save"}
    web.cookies.clear()
    page = web.post("/robots/lab%2Fs%201/params", data=data)
    assert 'action="/robots/lab%2Fs%201/params"' in page.text
    again = {**hidden_of(page.text), "login_token": TOKEN, "login_name": "A"}
    assert web.post("/robots/lab%2Fs%201/params", data=again).status_code == 200
    assert store.get_param("model", "lab/s 1") == "Z"


def test_login_returns_only_to_a_page_of_this_site(anon: TestClient) -> None:
    def after(next_page: str) -> str:
        anon.cookies.clear()
        data = {"token": TOKEN, "name": "A", "next": next_page}
        r = anon.post("/login", data=data, follow_redirects=False)
        assert r.status_code == 303
        return str(r.headers["location"])

    assert after("/robots/Guide") == "/robots/Guide?msg=logged+in"
    assert after("/?q=rhino") == "/?q=rhino&msg=logged+in"
    for evil in ["//evil.example/x", "https://evil.example/", "/\\evil.example", "evil", "/ /x"]:
        assert after(evil) == "/?msg=logged+in", evil
    page = anon.get("/robots/Guide").text
    assert 'href="/login?next=%2Frobots%2FGuide"' not in page  # logged in: no login link
    anon.cookies.clear()
    assert 'href="/login?next=%2Frobots%2FGuide"' in anon.get("/robots/Guide").text


def test_the_revoked_file_forgets_sessions_that_ended_anyway(store: Store, tmp_path: Path) -> None:
    revoked = tmp_path / "token.revoked"

    def log_in_and_out(c: TestClient) -> None:
        log_in(c)
        c.post("/logout", data={"csrf": csrf_of(c.get("/").text)})

    with client(store, revoked=revoked) as web:
        log_in_and_out(web)
        log_in_and_out(web)
        assert len(revoked.read_text().splitlines()) == 2
        move_clock(web, LIFETIME + 1)  # those two would have ended by now
        log_in_and_out(web)
        assert len(revoked.read_text().splitlines()) == 1


def test_a_form_is_kept_for_replay_only_when_the_browser_vouches_for_its_origin(
    store: Store,
) -> None:
    """A page elsewhere that posts without Origin and Sec-Fetch-Site (an old browser)
    gets the plain login page: its fields are not kept to be saved after a login."""
    web = TestClient(create_app(store, TOKEN), base_url=BASE)  # sends neither header
    data = {"rev": str(store.robot_view("Guide").revision), "name0": "model", "value0": "Evil",
            "action": "save"}  # fmt: skip
    page = web.post("/robots/Guide/params", data=data)
    assert page.status_code == 401 and hidden_of(page.text) == {}
    assert "Evil" not in page.text
    page = web.post("/robots/Guide/params", data=data, headers={"Origin": BASE})
    assert hidden_of(page.text) == data  # the same form from this site's own page
