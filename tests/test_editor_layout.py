"""The editor's page structure over HTTP (no browser): the robot page's section links
land on its sections, form errors sit next to their field (aria-invalid,
aria-describedby, a banner linking there), every field has a name a screen reader
reads, and no page carries an inline style or script (the CSP allows neither)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from html import unescape
from html.parser import HTMLParser
from urllib.parse import unquote

import pytest
from fastapi.testclient import TestClient

from rpdstore.server import asgi
from rpdstore.store import Store

BASE = "http://127.0.0.1:8642"
TOKEN = "l" * 43


class Tags(HTMLParser):
    """Every start tag of a page, with its attributes, and the ``<label>``s around it."""

    def __init__(self, html: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str], int]] = []  # (tag, attributes, labels open)
        self.scripts: list[str] = []  # text inside <script> elements
        self._labels = 0
        self._script = False
        self.feed(html)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, {k: v or "" for k, v in attrs}, self._labels))
        self._labels += tag == "label"
        self._script = tag == "script"

    def handle_endtag(self, tag: str) -> None:
        self._labels -= tag == "label"
        self._script = self._script and tag != "script"

    def handle_data(self, data: str) -> None:
        if self._script:
            self.scripts.append(data)

    def ids(self) -> set[str]:
        return {a["id"] for _, a, _ in self.tags if "id" in a}

    def with_attr(self, name: str, value: str | None = None) -> list[dict[str, str]]:
        return [a for _, a, _ in self.tags if name in a and value in (None, a[name])]


@pytest.fixture
def anon(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


@pytest.fixture
def web(anon: TestClient) -> TestClient:
    assert anon.post("/login", data={"token": TOKEN}, follow_redirects=False).status_code == 303
    return anon


def hidden(web: TestClient, robot: str) -> dict[str, str]:
    html = web.get(f"/robots/{robot}").text
    csrf = re.search(r'name="csrf" value="([^"]+)"', html)
    rev = re.search(r'name="rev" value="(\d+)"', html)
    assert csrf and rev
    return {"csrf": csrf.group(1), "rev": rev.group(1)}


def nav_links(html: str) -> list[tuple[str, str]]:
    nav = re.search(r'<nav class="sections"[^>]*>(.*?)</nav>', html, re.S)
    assert nav, "no section links on the robot page"
    return re.findall(r'<a href="#([^"]+)">([^<]+)</a>', nav.group(1))


def test_the_section_links_land_on_the_robot_pages_sections(
    store: Store, web: TestClient, anon: TestClient
) -> None:
    odd = "HAD MY/DEV&1"  # a module name that needs quoting in a link
    store.set_settings(odd, "front", "[a]\nb = 1\n", robots=["Guide"], allow_named_alias=True)
    html = web.get("/robots/Guide").text
    links = nav_links(html)
    ids = Tags(html).ids()
    for target, _ in links:
        assert unquote(target) in ids, f"link #{target} has no element on the page"
    sections = {t for t, _ in links if not t.startswith("settings-")}
    assert sections == {"shape", "add-sensor", "params", "settings", "manage", "history"}
    modules = [unescape(text) for t, text in links if t.startswith("settings-")]
    assert modules == list(dict.fromkeys(s.module for s in store.robot_view("Guide").settings))
    assert odd in modules
    web.post("/logout", data={"csrf": hidden(web, "Guide")["csrf"]})
    html = anon.get("/robots/Guide").text  # no forms to add or manage: no links to them
    ids = Tags(html).ids()
    assert {unquote(t) for t, _ in nav_links(html)} <= ids
    assert "add-sensor" not in ids and "#manage" not in html


def test_a_number_error_sits_next_to_its_field(web: TestClient) -> None:
    data = {**hidden(web, "Scout"), "type": "camera", "x": "abc", "action": "save"}
    r = web.post("/robots/Scout/sensors", data=data)
    assert r.status_code == 400
    page = Tags(r.text)
    (field,) = page.with_attr("aria-invalid", "true")
    assert (field["name"], field["id"]) == ("x", "sensor-x")
    assert field["aria-describedby"] == "sensor-x-error" and "autofocus" in field
    note = re.search(r'<span class="field-error" id="sensor-x-error">([^<]*)</span>', r.text)
    assert note and note.group(1) == "x &#39;abc&#39; is not a number"
    banner = re.search(r'<p class="banner error" role="alert" id="error">(.*?)</p>', r.text, re.S)
    assert banner and "x &#39;abc&#39; is not a number" in banner.group(1)
    assert 'href="#sensor-x"' in banner.group(1)
    assert 'value="camera"' in r.text  # what was typed is kept


def test_a_settings_field_that_cannot_be_set_is_marked(store: Store, web: TestClient) -> None:
    text = "a = 1 \\\n  2\nb = 3\n"
    store.set_settings("HAD_X", "0", text, robots=["Scout"])
    field = re.search(r'id="(HAD_X-0-(f\d+))" name="\2"', web.get("/robots/Scout").text)
    assert field
    data = {**hidden(web, "Scout"), "module": "HAD_X", "alias": "0", "shown": text,
            "config": text, field.group(2): "9", "action": "save"}  # fmt: skip
    r = web.post("/robots/Scout/settings", data=data)
    assert r.status_code == 400
    (marked,) = Tags(r.text).with_attr("aria-invalid", "true")
    assert marked["id"] == field.group(1)
    assert marked["aria-describedby"] == f"{field.group(1)}-error"
    assert re.search(rf'id="{field.group(1)}-error">[^<]*continues on the next line', r.text)


@pytest.mark.parametrize(
    ("path", "data", "target", "says"),
    [
        ("settings", {"module": "HAD_NEW", "alias": "front", "shown": "", "config": "a = 1\n"},
         "add-table-alias", "not a non-negative integer"),
        ("manage", {"action": "rename", "name": "bad:name"}, "manage-name", "contains &#39;:&#39;"),
        ("params", {"name0": "shape_2D", "value0": "garbage", "action": "save"},
         "params-value0", "is not a matrix"),
        ("sensors", {"type": "laser", "id": "x1"}, "sensor-id", "not a device id"),
    ],
)  # fmt: skip
def test_each_form_marks_the_field_its_error_is_about(
    web: TestClient, path: str, data: dict[str, str], target: str, says: str
) -> None:
    r = web.post(f"/robots/Scout/{path}", data={**hidden(web, "Scout"), "action": "save", **data})
    assert r.status_code == 400
    (marked,) = Tags(r.text).with_attr("aria-invalid", "true")
    assert marked["id"] == target and marked["aria-describedby"] == f"{target}-error"
    assert re.search(rf'<span class="field-error" id="{target}-error">[^<]*{says}', r.text)
    assert f'href="#{target}"' in r.text


def test_an_error_about_no_one_field_is_only_the_banner(store: Store, web: TestClient) -> None:
    store.set_settings("HAD_GPS", "0", "[gps]\nrate = 1\n", robots=["Scout"])
    data = {**hidden(web, "Scout"), "module": "HAD_GPS", "alias": "0", "action": "save",
            "shown": "[gps]\nrate = 1\n", "config": "[gps]\nrate = 2\n"}  # fmt: skip
    store.remove_settings("HAD_GPS", "0", robots=["Scout"])  # gone before the form is sent
    r = web.post("/robots/Scout/settings", data=data)
    assert r.status_code in (400, 409)
    assert not Tags(r.text).with_attr("aria-invalid")
    assert "Go to the field" not in r.text


def test_every_field_has_a_name_and_the_tab_order_is_the_pages(
    store: Store, web: TestClient
) -> None:
    html = web.get("/robots/Guide").text
    page = Tags(html)
    labelled_for = {a["for"] for t, a, _ in page.tags if t == "label" and "for" in a}
    for tag, a, in_label in page.tags:
        if tag in ("input", "select", "textarea") and a.get("type") not in ("hidden", "submit"):
            named = in_label or "aria-label" in a or a.get("id") in labelled_for
            assert named, f"{tag} {a.get('name')!r} has no label"
        assert int(a.get("tabindex") or "0") <= 0, f"positive tabindex on <{tag}>"
    for text in re.findall(r"<button[^>]*>(.*?)</button>", html, re.S):
        assert text.strip(), "a button without text"
    first = re.search(r"<body>\s*<a ([^>]*)>", html)
    assert first and 'class="skip"' in first.group(1) and 'href="#main"' in first.group(1)
    assert '<main id="main"' in html


def test_no_page_has_inline_style_or_script(store: Store, web: TestClient) -> None:
    cs = store.history("Guide")[0].id
    urls = ["/", "/?q=sco", "/login", "/robots/Guide", "/robots/Scout", f"/changesets/{cs}",
            "/robots/Nobody"]  # fmt: skip
    pages = [web.get(u).text for u in urls]
    data = {**hidden(web, "Scout"), "type": "camera", "x": "abc", "action": "save"}
    pages.append(web.post("/robots/Scout/sensors", data=data).text)  # an error page
    data = {**hidden(web, "Scout"), "type": "camera", "x": "1", "action": "preview"}
    pages.append(web.post("/robots/Scout/sensors", data=data).text)  # a preview
    web.post("/logout", data={"csrf": hidden(web, "Guide")["csrf"]})
    pages += [web.get(u).text for u in urls]
    for html in pages:
        page = Tags(html)
        for tag, a, _ in page.tags:
            assert "style" not in a, f"style= on <{tag}>"
            assert not [k for k in a if k.startswith("on")], f"an inline handler on <{tag}>"
            if tag == "script":
                assert a.get("src", "").startswith("/static/"), "a script from elsewhere"
            assert tag != "style"
        assert not "".join(page.scripts).strip(), "an inline script"


def fleet_csrf(web: TestClient, url: str = "/") -> str:
    found = re.search(r'name="csrf" value="([^"]+)"', web.get(url).text)
    assert found
    return found.group(1)


def marked(html: str, target: str, says: str) -> None:
    """The one field marked invalid is ``target``, its note says ``says``, the banner links it."""
    (field,) = Tags(html).with_attr("aria-invalid", "true")
    assert field["id"] == target and field["aria-describedby"] == f"{target}-error"
    assert "autofocus" in field
    assert re.search(rf'<span class="field-error" id="{target}-error">[^<]*{says}', html)
    banner = re.search(r'<p class="banner error" role="alert" id="error">(.*?)</p>', html, re.S)
    assert banner and f'href="#{target}"' in banner.group(1)


@pytest.mark.parametrize(
    ("data", "target", "says"),
    [
        ({"name": "Guide"}, "add-name", "is already in the store"),
        ({"name": "bad:name"}, "add-name", "contains &#39;:&#39;"),
        ({"name": "New1", "copy_of": "Nobody"}, "add-copy_of", "unknown robot &#39;Nobody&#39;"),
        ({"name": "Scout", "copy_of": "Guide"}, "add-name", "is already in the store"),
    ],
)
def test_an_add_robot_error_sits_next_to_its_field(
    store: Store, web: TestClient, data: dict[str, str], target: str, says: str
) -> None:
    r = web.post("/robots", data={"csrf": fleet_csrf(web), **data})
    assert r.status_code == 400
    marked(r.text, target, says)
    assert f'value="{data["name"]}"' in r.text  # what was typed is kept
    assert "New1" not in store.robots()


@pytest.mark.parametrize(
    ("data", "target", "says"),
    [
        ({"op": "set_param", "name": " ", "value": "1"}, "bulk-name", "give the name"),
        ({"op": "set_key", "module": "HAD_GPS", "alias": "0", "key": ""}, "bulk-key",
         "give the key"),
        ({"op": "set_settings", "module": "HAD_X", "alias": "x", "config": "a = 1\n"},
         "bulk-alias", "not a non-negative integer"),
        ({"op": "set_param", "name": "shape_2D", "value": "garbage"}, "bulk-value",
         "is not a matrix"),
        ({"op": "drop_everything"}, "bulk-op", "unknown bulk edit"),
    ],
)  # fmt: skip
def test_a_bulk_edit_error_sits_next_to_its_field(
    web: TestClient, data: dict[str, str], target: str, says: str
) -> None:
    r = web.post("/fleet/edit", data={"csrf": fleet_csrf(web), "q": "Scout", **data})
    assert r.status_code == 400
    marked(r.text, target, says)
    assert 'id="bulk"' in r.text and 'name="q" value="Scout"' in r.text  # the form, as typed


def test_a_bulk_edit_matching_no_robot_is_only_the_banner(web: TestClient) -> None:
    data = {"csrf": fleet_csrf(web), "q": "NoSuchRobot*", "op": "set_param", "name": "a",
            "value": "1"}  # fmt: skip
    r = web.post("/fleet/edit", data=data)
    assert r.status_code == 400 and "no robot matches this filter" in r.text
    assert not Tags(r.text).with_attr("aria-invalid")
    assert "Go to the field" not in r.text


def test_a_login_error_sits_next_to_its_field(anon: TestClient) -> None:
    r = anon.post("/login", data={"name": "Ann", "token": "wrong"})
    assert r.status_code == 403
    marked(r.text, "login-token", "wrong token")
    assert 'value="Ann"' in r.text
    assert len(Tags(r.text).with_attr("autofocus")) == 1  # the one field to fix, no other
    r = anon.post("/login", data={"name": "Ann\nBob", "token": TOKEN})
    assert r.status_code == 400
    marked(r.text, "login-name", "one line")
    assert len(Tags(r.text).with_attr("autofocus")) == 1
    page = Tags(anon.get("/login").text)  # no error: nothing marked, the name focused
    assert not page.with_attr("aria-invalid")
    assert [a["name"] for a in page.with_attr("autofocus")] == ["name"]


def test_a_login_to_replay_a_form_marks_its_field_and_takes_no_shortcut(
    web: TestClient, anon: TestClient
) -> None:
    data = {**hidden(web, "Scout"), "action": "remove"}
    web.cookies.clear()
    r = anon.post("/robots/Scout/manage", data={**data, "login_token": "wrong", "login_name": "A"},
                  headers={"Sec-Fetch-Site": "same-origin"})  # fmt: skip  # the page's own form
    assert r.status_code == 401
    marked(r.text, "login-token", "wrong token")
    assert re.search(
        r'<div data-no-shortcut>\s*<form method="post" [^>]*class="card login"', r.text
    )


def test_the_confirm_pages_of_removals_take_no_shortcut(store: Store, web: TestClient) -> None:
    cs = store.history("Guide")[0].id
    for url in ("/robots/Scout/remove", f"/changesets/{cs}/revert"):
        page = Tags(web.get(url).text)
        (form,) = [a for t, a, _ in page.tags if t == "form" and a.get("id") == "confirm"]
        assert "data-no-shortcut" in form, url
    # a bulk edit's preview saves on Ctrl+S (its primary button), but not a bulk removal
    for op, extra, shortcut in (("set_param", {"value": "1"}, True), ("unset_param", {}, False)):
        data = {"csrf": fleet_csrf(web), "q": "Scout", "op": op, "name": "model", **extra}
        html = web.post("/fleet/edit", data=data).text
        (box,) = [a for t, a, _ in Tags(html).tags if t == "div" and a.get("id") == "confirm"]
        assert ("data-no-shortcut" not in box) is shortcut, op
        assert re.search(r'<button type="submit" class="primary">Save: change', html)
