"""The editor's pages and forms over HTTP (no browser): login, CSRF, previews, saves,
conflicts, sensors, robots, history, and the robot page's fixed query count."""

from __future__ import annotations

import re
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from helpers import confirm_fields
from sqlalchemy import event

from rpdstore.errors import NotFoundError
from rpdstore.server import asgi
from rpdstore.store import Store

SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
BASE = "http://127.0.0.1:8642"
TOKEN = "e" * 43


@pytest.fixture
def anon(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


@pytest.fixture
def web(anon: TestClient) -> TestClient:
    r = anon.post("/login", data={"token": TOKEN}, follow_redirects=False)
    assert r.status_code == 303
    return anon


def csrf_of(html: str) -> str:
    m = re.search(r'name="csrf" value="([^"]+)"', html)
    assert m, "no form token on the page"
    return m.group(1)


def form(web: TestClient, robot: str) -> dict[str, str]:
    """The hidden fields every form of a robot's page carries."""
    html = web.get(f"/robots/{robot}").text
    rev = re.search(r'name="rev" value="(\d+)"', html)
    assert rev
    return {"csrf": csrf_of(html), "rev": rev.group(1)}


def test_the_fleet_page_counts_by_model_and_device_type(store: Store, anon: TestClient) -> None:
    html = anon.get("/").text
    for name in store.robots():
        assert f'href="/robots/{name}"' in html
    model = re.search(r'id="by-model">(.*?)</table>', html, re.S)
    assert model and re.search(r"PatrolBot(</a>)?</td><td class=\"num\">3<", model.group(1))
    kinds = re.search(r'id="by-type">(.*?)</table>', html, re.S)
    # laser: 4 robots carry one, 4 lasers in all; sonar: 2 robots, 4 sonars
    assert kinds and re.search(
        r"laser(</a>)?</td><td class=\"num\">4</td><td class=\"num\">4<", kinds.group(1)
    )
    assert re.search(
        r"sonar(</a>)?</td><td class=\"num\">2</td><td class=\"num\">4<", kinds.group(1)
    )
    filtered = anon.get("/", params={"q": "rhino"}).text
    assert 'href="/robots/Porter"' in filtered and 'href="/robots/Guide"' not in filtered
    assert "1 of 4 robots" in filtered


def test_pages_are_locked_down(anon: TestClient) -> None:
    r = anon.get("/robots/Guide")
    csp = r.headers["content-security-policy"]
    assert "default-src 'none'" in csp and "script-src 'self'" in csp
    assert "http" not in csp  # nothing from elsewhere
    assert not re.search(r'(src|href)="(https?:)?//', r.text)  # no asset from the internet
    assert r.headers["x-frame-options"] == "DENY"
    assert 'name="csrf"' not in r.text and "Log in" in r.text  # read-only until logged in
    assert anon.get("/static/editor.js").headers["content-type"].startswith("text/javascript")
    assert anon.get("/static/../pyproject.toml").status_code == 404


def test_login_sets_a_strict_http_only_cookie(anon: TestClient) -> None:
    assert anon.post("/login", data={"token": "nope"}).status_code == 403
    r = anon.post("/login", data={"token": TOKEN}, follow_redirects=False)
    cookie = r.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/" in cookie


def test_a_post_needs_session_form_token_and_same_origin(store: Store, web: TestClient) -> None:
    fields = form(web, "Guide")
    data = {**fields, "name0": "max_speed", "value0": "9", "action": "save"}
    before = store.revision()
    r = web.post("/robots/Guide/params", data={**data, "csrf": "x" * 43})
    assert r.status_code == 403 and "form token" in r.text
    r = web.post("/robots/Guide/params", data=data, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and "cross-origin" in r.text
    r = web.post("/robots/Guide/params", data=data, headers={"Sec-Fetch-Site": "same-site"})
    assert r.status_code == 403
    web.cookies.clear()
    same = {"Sec-Fetch-Site": "same-origin"}  # as a browser sends it from the page
    r = web.post("/robots/Guide/params", data=data, headers=same, follow_redirects=False)
    assert r.status_code == 401 and 'name="login_token"' in r.text  # log in, the form kept
    assert store.revision() == before


def test_parameters_preview_then_save(store: Store, web: TestClient) -> None:
    fields = form(web, "Guide")
    params = [(p.name, p.value) for p in store.robot_view("Guide").params]
    data = {**fields}
    for i, (n, v) in enumerate(params):
        data[f"name{i}"], data[f"value{i}"] = n, v
    names = [n for n, _v in params]
    data[f"value{names.index('model')}"] = "PatrolBot-2"
    data[f"name{len(params)}"], data[f"value{len(params)}"] = "max_speed", "0.6"
    data[f"drop{names.index('robot_description')}"] = "1"
    preview = web.post("/robots/Guide/params", data={**data, "action": "preview"})
    assert preview.status_code == 200
    assert "+model = PatrolBot-2" in preview.text and "-robot_description" in preview.text
    assert store.revision() == int(fields["rev"])  # a preview writes nothing
    saved = web.post("/robots/Guide/params", data={**data, "action": "save"})
    assert saved.status_code == 200 and "parameters saved" in saved.text
    now = [(p.name, p.value) for p in store.robot_view("Guide").params]
    want = [(n, "PatrolBot-2" if n == "model" else v) for n, v in params]
    assert now == [p for p in want if p[0] != "robot_description"] + [("max_speed", "0.6")]
    assert store.history("Guide")[0].actor == "editor"


def test_a_typed_field_edits_its_one_line(store: Store, web: TestClient) -> None:
    config = store.settings_for_module("HAD_LASER", "0", "Guide")
    page = web.get("/robots/Guide").text
    m = re.search(r'id="settings-HAD_LASER-0"(.*?)</form>', page, re.S)
    assert m
    name = re.search(r'<input id="HAD_LASER-0-(f\d+)" name="\1" type="number"', m.group(1))
    assert name, "a numeric key gets a number field"
    line = int(name.group(1)[1:])
    data = {**form(web, "Guide"), "module": "HAD_LASER", "alias": "0", "shown": config,
            "config": config, name.group(1): "12.5", "action": "save"}  # fmt: skip
    assert web.post("/robots/Guide/settings", data=data).status_code == 200
    new = store.settings_for_module("HAD_LASER", "0", "Guide")
    old_lines, new_lines = config.splitlines(), new.splitlines()
    changed = [i + 1 for i, (a, b) in enumerate(zip(old_lines, new_lines, strict=True)) if a != b]
    assert changed == [line] and "12.5" in new_lines[line - 1]


def test_the_second_editor_gets_a_conflict_and_keeps_their_text(
    store: Store, web: TestClient
) -> None:
    config = store.settings_for_module("HAD_GPS", "0", "Guide")
    both = form(web, "Guide")  # two editors opened the same revision
    mine = {**both, "module": "HAD_GPS", "alias": "0", "shown": config, "action": "save"}
    first = web.post("/robots/Guide/settings", data={**mine, "config": config + "\na = 1\n"})
    assert first.status_code == 200
    second = web.post("/robots/Guide/settings", data={**mine, "config": config + "\nb = 2\n"})
    assert second.status_code == 409
    assert 'id="conflict"' in second.text and "Somebody else saved Guide" in second.text
    assert "+a = 1" in second.text.replace("    ", "")  # their change, as a diff
    assert "b = 2" in second.text  # mine, still in the form
    assert store.settings_for_module("HAD_GPS", "0", "Guide").endswith("a = 1\n")
    rev = re.search(r'name="rev" value="(\d+)"', second.text)
    assert rev and int(rev.group(1)) == store.robot_revision("Guide")


def test_add_sensor_preview_draws_it_and_save_adds_device_and_settings(
    store: Store, web: TestClient
) -> None:
    data = {**form(web, "Scout"), "type": "laser", "x": "0.4", "y": "0.1", "yaw": "90",
            "module": "HAD_LASER", "alias": "1", "config": "[laser]\nrange = 30\n"}  # fmt: skip
    preview = web.post("/robots/Scout/sensors", data={**data, "action": "preview"})
    assert 'class="device preview" data-id="new" data-type="laser"' in preview.text
    assert 'data-x="0.4" data-y="0.1"' in preview.text
    assert len(store.all_logical_devices("Scout")) == 4
    saved = web.post("/robots/Scout/sensors", data={**data, "action": "save"})
    assert saved.status_code == 200 and "sensor laser added" in saved.text
    new = store.all_logical_devices("Scout")[-1]
    assert (new.id, new.type, new.module, new.alias) == (5, "laser", "HAD_LASER", "1")
    assert store.settings_for_module("HAD_LASER", "1", "Scout") == "[laser]\nrange = 30\n"
    assert 'data-id="5" data-type="laser"' in saved.text
    bad = web.post("/robots/Scout/sensors", data={**form(web, "Scout"), "type": "x", "x": "abc"})
    assert bad.status_code == 400 and "x &#39;abc&#39; is not a number" in bad.text


def test_copy_rename_remove_and_revert(store: Store, web: TestClient) -> None:
    r = web.post(
        "/robots/Guide/manage", data={**form(web, "Guide"), "action": "copy", "name": "G2"}
    )
    assert r.status_code == 200 and "G2" in store.robots()
    r = web.post("/robots/G2/manage", data={**form(web, "G2"), "action": "rename", "name": "G3"})
    assert r.url.path == "/robots/G3"
    r = web.post("/robots/G3/manage", data={**form(web, "G3"), "action": "remove"})
    assert r.url.path == "/robots/G3/remove" and "G3" in store.robots()  # its confirm page
    r = web.post("/robots/G3/remove", data=confirm_fields(r.text))
    assert r.url.path == "/" and "G3" not in store.robots()
    removed = store.history()[0].id
    csrf = csrf_of(web.get("/").text)
    page = web.get(f"/changesets/{removed}/revert", params={"back": "/robots/G3"})
    r = web.post(f"/changesets/{removed}/revert", data=confirm_fields(page.text))
    assert r.status_code == 200 and "G3" in store.robots()
    r = web.post("/robots", data={"csrf": csrf, "name": "Fresh"})
    assert r.url.path == "/robots/Fresh" and store.robot_view("Fresh").params == ()
    assert web.post("/robots", data={"csrf": csrf, "name": "Fresh"}).status_code == 400


def test_the_robot_page_costs_a_fixed_number_of_queries(store: Store, web: TestClient) -> None:
    engine = store.engine()
    count = [0]

    def seen(*_args: object) -> None:
        count[0] += 1

    def cost(robot: str) -> int:
        count[0] = 0
        event.listen(engine, "before_cursor_execute", seen)
        try:
            assert web.get(f"/robots/{robot}").status_code == 200
        finally:
            event.remove(engine, "before_cursor_execute", seen)
        return count[0]

    small = cost("Scout2")
    for i in range(30):  # a much bigger robot: more settings, devices, history
        store.set_settings(f"HAD_EXTRA{i}", "0", f"pose_x = {i}\n", robots=["Scout2"])
    big = cost("Scout2")
    assert big == small <= 15, (small, big)
    assert cost("Guide") <= 15  # a device table of its own


def test_a_robot_named_with_a_slash_has_its_page_and_forms(store: Store, web: TestClient) -> None:
    store.copy_robot("Scout", "lab/scout 3%")
    html = web.get("/").text
    assert 'href="/robots/lab%2Fscout%203%25"' in html
    page = web.get("/robots/lab%2Fscout%203%25")
    assert page.status_code == 200 and "lab/scout 3%" in page.text
    data = {**form(web, "lab%2Fscout%203%25"), "name0": "model", "value0": "Z", "action": "save"}
    r = web.post("/robots/lab%2Fscout%203%25/params", data=data)
    assert r.status_code == 200 and store.get_param("model", "lab/scout 3%") == "Z"


def test_a_preview_keeps_the_revision_the_editor_started_from(
    store: Store, web: TestClient
) -> None:
    """Review finding: a preview upgraded the form's revision, losing another's save."""
    started = form(web, "Scout")
    store.set_param("model", "B-MODEL", robots=["Scout"])  # somebody else, meanwhile
    data = {**started, "name0": "model", "value0": "A-MODEL"}
    preview = web.post("/robots/Scout/params", data={**data, "action": "preview"})
    rev = re.search(r'name="rev" value="(\d+)"', preview.text)
    assert rev and rev.group(1) == started["rev"]
    saved = web.post("/robots/Scout/params", data={**data, "action": "save"})
    assert saved.status_code == 409 and store.get_param("model", "Scout") == "B-MODEL"


def test_an_unsettable_field_is_a_one_line_error_with_the_text_kept(
    store: Store, web: TestClient
) -> None:
    text = "a = 1 \\\n  2\nb = 3\n"
    store.set_settings("HAD_X", "0", text, robots=["Scout"])
    page = web.get("/robots/Scout").text
    field = re.search(r'id="HAD_X-0-(f\d+)" name="\1"', page)
    assert field
    data = {**form(web, "Scout"), "module": "HAD_X", "alias": "0", "shown": text,
            "config": text, field.group(1): "9", "action": "save"}  # fmt: skip
    r = web.post("/robots/Scout/settings", data=data)
    assert r.status_code == 400 and "continues on the next line" in r.text


def test_a_refused_new_table_or_robot_keeps_what_was_typed(web: TestClient) -> None:
    data = {**form(web, "Scout"), "module": "HAD_NEWTHING", "alias": "front", "shown": "",
            "config": "typed = 1\n", "action": "save"}  # fmt: skip
    r = web.post("/robots/Scout/settings", data=data)
    assert r.status_code == 400 and "not a non-negative integer" in r.text
    assert 'value="HAD_NEWTHING"' in r.text and "typed = 1" in r.text
    csrf = csrf_of(web.get("/").text)
    r = web.post("/robots", data={"csrf": csrf, "name": "bad:name", "copy_of": "Scout"})
    assert r.status_code == 400 and 'value="bad:name"' in r.text and 'value="Scout"' in r.text


def test_the_robot_named_by_a_glob_is_edited_alone(store: Store, web: TestClient) -> None:
    store.copy_robot("Scout", "S*")
    page = web.get("/robots/S%2A/settings/remove", params={"module": "HAD_GPS", "alias": "0"})
    r = web.post(
        "/robots/S%2A/settings/remove?module=HAD_GPS&alias=0", data=confirm_fields(page.text)
    )
    assert r.status_code == 200
    assert "HAD_GPS" not in [s.module for s in store.robot_view("S*").settings]
    assert "HAD_GPS" in [s.module for s in store.robot_view("Scout").settings]


def test_login_by_link_and_logout(anon: TestClient) -> None:
    assert anon.get("/login", params={"token": "wrong"}).status_code == 403
    r = anon.get("/login", params={"token": TOKEN, "name": "Ana"}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/?msg=logged+in"
    assert "rpdstore_session" in r.headers["set-cookie"]
    csrf = csrf_of(anon.get("/").text)
    r = anon.post("/logout", data={"csrf": csrf}, follow_redirects=False)
    assert r.status_code == 303
    anon.cookies.clear()  # the browser drops the cookie the answer deleted
    r = anon.post("/robots", data={"csrf": csrf, "name": "X"}, follow_redirects=False,
                  headers={"Sec-Fetch-Site": "same-origin"})  # fmt: skip
    assert r.status_code == 401 and 'name="login_token"' in r.text


def test_a_read_only_server_has_no_login(store: Store) -> None:
    with TestClient(asgi(store, "127.0.0.1", 8642), base_url=BASE) as client:
        assert "started with <code>--read-only</code>" in client.get("/login").text
        r = client.post("/login", data={"token": TOKEN})
        assert r.status_code == 403 and "read-only" in r.text


def test_the_changeset_page_and_revert_from_it(store: Store, web: TestClient) -> None:
    done = store.set_param("max_speed", "0.4", robots=["Guide"], message="slower")
    page = web.get(f"/changesets/{done.changeset}")
    assert page.status_code == 200 and "slower" in page.text
    assert "max_speed" in page.text and 'class="add"' in page.text
    assert web.get("/changesets/999").status_code == 404
    confirm = confirm_fields(web.get(f"/changesets/{done.changeset}/revert").text)
    r = web.post(f"/changesets/{done.changeset}/revert", data={**confirm, "back": "//evil"},
                 follow_redirects=False)  # fmt: skip
    assert r.status_code == 303 and r.headers["location"].startswith(
        f"/changesets/{done.changeset}?"
    )  # not off-site
    with pytest.raises(NotFoundError):
        store.get_param("max_speed", "Guide")
    store.set_param("model", "A", robots=["Guide"])
    first = store.history("Guide")[0].id
    store.set_param("model", "B", robots=["Guide"])
    confirm = confirm_fields(web.get(f"/changesets/{first}/revert").text)
    r = web.post(f"/changesets/{first}/revert", data={**confirm, "force": ""})
    assert r.status_code == 409 and "cannot be reverted" in r.text


def test_remove_a_device_and_select_the_robot_from_its_page(store: Store, web: TestClient) -> None:
    page = web.get("/robots/Guide/devices/7/remove")
    r = web.post("/robots/Guide/devices/7/remove", data=confirm_fields(page.text))
    assert r.status_code == 200 and "device 7 (sonar) removed" in r.text
    assert 7 not in [d.id for d in store.all_logical_devices("Guide")]
    r = web.post("/robots/Porter/manage", data={**form(web, "Porter"), "action": "select"})
    assert r.status_code == 200 and store.robot_name() == "Porter"


def test_a_form_without_a_revision_is_refused(web: TestClient) -> None:
    fields = form(web, "Guide")
    r = web.post("/robots/Guide/params", data={"csrf": fields["csrf"], "name0": "a"})
    assert r.status_code == 400 and "no robot revision" in r.text
    for huge in ("9999999999999999999", "9" * 40):  # past SQLite's integers: not a 500
        data = {"csrf": fields["csrf"], "rev": huge, "name0": "a", "action": "save"}
        r = web.post("/robots/Guide/params", data=data)
        assert r.status_code == 400 and "no robot revision" in r.text


def test_a_robot_named_like_a_form_address_gets_its_own_forms(
    store: Store, web: TestClient
) -> None:
    """Each form address ends in its own suffix, so a robot named 'Guide/params' and
    the robot 'Guide' never take each other's posts."""
    store.copy_robot("Scout", "Guide/params")
    data = {**form(web, "Guide%2Fparams"), "name0": "model", "value0": "Z", "action": "save"}
    assert web.post("/robots/Guide%2Fparams/params", data=data).status_code == 200
    assert store.get_param("model", "Guide/params") == "Z"
    assert store.get_param("model", "Guide") == "PatrolBot"


def test_a_save_keeps_the_message_typed_with_it(store: Store, web: TestClient) -> None:
    html = web.get("/robots/Guide").text
    assert html.count('name="message"') >= 3  # parameters, each settings table, add a sensor
    data = {**form(web, "Guide"), "name0": "model", "value0": "X", "action": "save"}
    data["message"] = "  new model\tfor the  trial \n"
    assert web.post("/robots/Guide/params", data=data).status_code == 200
    assert store.history("Guide")[0].message == "new model for the trial"  # one line
    generated = {**form(web, "Guide"), "name0": "model", "value0": "Y", "action": "save"}
    assert web.post("/robots/Guide/params", data=generated).status_code == 200
    assert store.history("Guide")[0].message  # none typed: the store's own, not empty
