"""The fleet page as a table over HTTP: pages, every sort, filters and the count links that
set them, the last-change columns, and a bulk edit over the filter (preview, then save
under the robots' revisions), on SQLite and PostgreSQL."""

from __future__ import annotations

import html as htmllib
import re
from collections.abc import Callable, Iterator
from typing import Any, cast

import pytest
from fastapi.testclient import TestClient
from fleet_sample import grow
from fleet_sample import robot as sample_robot

from rpdstore.edit import NewDevice
from rpdstore.server import asgi
from rpdstore.store import Store

BASE = "http://127.0.0.1:8642"
TOKEN = "f" * 43
EXTRA = 120  # with the sample's 4: 124 robots, two pages of 100


@pytest.fixture
def fleet(store: Store) -> Store:
    """The sample's 4 robots, 120 synthetic ones, and later changes by three people."""
    grow(store, EXTRA)
    store.set_param("max_speed", "0.7", robots=["B00005", "Porter"], actor="alice")
    store.set_param("max_speed", "0.8", robots=["B00010"], actor="carol")
    store.set_param("max_speed", "0.9", robots=["Guide"], actor="bob")
    return store


@pytest.fixture
def anon(fleet: Store) -> Iterator[TestClient]:
    with TestClient(asgi(fleet, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


@pytest.fixture
def web(anon: TestClient) -> TestClient:
    assert anon.post("/login", data={"token": TOKEN}, follow_redirects=False).status_code == 303
    return anon


def names(page: str) -> list[str]:
    body = re.search(r'<table class="robots" id="robots">.*?<tbody>(.*?)</tbody>', page, re.S)
    assert body, "no robots table"
    return [
        htmllib.unescape(n)
        for n in re.findall(r'<tr>\s*<td><a href="[^"]+">([^<]+)</a>', body.group(1))
    ]


def links(page: str, rel: str) -> str | None:
    m = re.search(rf'<a href="([^"]+)" rel="{rel}">', page)
    return None if m is None else htmllib.unescape(m.group(1))


def facts(store: Store) -> list[dict[str, Any]]:
    """Every robot's columns, not from the table's SQL: the synthetic robots' from how
    they were made, the sample's from the per-robot API, last changes from the history."""
    last: dict[str, Any] = {}
    for info in reversed(store.history()):
        for r in store.show(info.id).diff.robots:
            last[r.robot] = info
    out = []
    for pos, name in enumerate(store.robots()):
        if name.startswith("B"):
            made = sample_robot(int(name[1:]), "B")
            model = next((p.value for p in made.params if p.name == "model"), "")
            settings = len(made.settings)
            devices = len(made.settings)  # one device per HAD_* table, as inferred
        else:
            view = store.robot_view(name)
            model = next((p.value for p in view.params if p.name.lower() == "model"), "")
            settings, devices = len(view.settings), len(view.devices)
        out.append(
            {"pos": pos, "name": name, "model": model, "settings": settings, "devices": devices,
             "changed": last[name].id, "actor": last[name].actor}
        )  # fmt: skip
    return out


def with_sonar(store: Store) -> list[str]:
    return [
        n
        for n in store.robots()
        if (
            int(n[1:]) % 3 == 0
            if n.startswith("B")
            else store.find_logical_devices_by_type("sonar", n)
        )
    ]


def test_pages_of_a_hundred_with_first_prev_next_last_and_numbers(
    fleet: Store, anon: TestClient
) -> None:
    everyone = fleet.robots()
    first = anon.get("/").text
    assert names(first) == everyone[:100]
    assert f"{len(everyone)} of {len(everyone)} robots" in first
    assert links(first, "prev") is None and links(first, "first") is None
    assert links(first, "next") == "/?page=2" and links(first, "last") == "/?page=2"
    assert 'aria-current="page">1<' in first and 'href="/?page=2">2<' in first
    second = anon.get("/?page=2").text
    assert names(second) == everyone[100:]
    assert links(second, "prev") == "/" and links(second, "next") is None
    # Past the end: the last page; not a number: the first.
    assert names(anon.get("/?page=99").text) == everyone[100:]
    assert names(anon.get("/?page=x").text) == everyone[:100]


SORTS = ("name", "model", "settings", "devices", "changed", "actor")


@pytest.mark.parametrize("desc", [False, True])
def test_every_column_sorts_in_the_store(fleet: Store, anon: TestClient, desc: bool) -> None:
    rows = facts(fleet)
    for col in SORTS:
        # Ties keep store order, whichever the direction (a stable sort does the same).
        want = [r["name"] for r in sorted(rows, key=lambda r: r[col], reverse=desc)]
        url = f"/?sort={col}" + ("&desc=1" if desc else "")
        page1, page2 = anon.get(url).text, anon.get(url + "&page=2").text
        assert names(page1) + names(page2) == want, col
        arrow = "▼" if desc else "▲"
        assert re.search(rf'aria-sort="[a-z]+"><a href="[^"]+">[^<]+</a> {arrow}', page1)
    # A header links its own column the other way, back to page 1, the filter kept.
    page = anon.get("/?sort=model&type=sonar&page=2").text
    assert 'href="/?type=sonar&amp;sort=model&amp;desc=1">Model</a>' in page
    assert 'href="/?type=sonar&amp;sort=devices">Devices</a>' in page
    assert anon.get("/?sort=colour").status_code == 400


def test_filters_by_name_text_glob_model_and_type(fleet: Store, anon: TestClient) -> None:
    rows = facts(fleet)
    page = anon.get("/", params={"q": "scout"}).text  # a substring, any case
    assert names(page) == ["Scout", "Scout2"] and f"2 of {len(rows)} robots" in page
    page = anon.get("/", params={"q": "rhino"}).text  # or of the model
    assert names(page) == [r["name"] for r in rows if "rhino" in (r["name"] + r["model"]).lower()]
    page = anon.get("/", params={"q": "b0001?"}).text  # a glob of the name
    assert names(page) == [f"B000{i}" for i in range(10, 20)]
    page = anon.get("/", params={"q": "*2"}).text
    assert names(page) == [r["name"] for r in rows if r["name"].endswith("2")]
    page = anon.get("/", params={"q": "50%_"}).text  # LIKE's wildcards are plain text here
    assert names(page) == [] and f"0 of {len(rows)} robots" in page
    page = anon.get("/", params={"model": "SENA"}).text
    assert names(page) == [r["name"] for r in rows if r["model"] == "SENA"]
    page = anon.get("/", params={"model": ""}).text  # robots without a model
    assert names(page) == [r["name"] for r in rows if r["model"] == ""]
    sonar = with_sonar(fleet)
    page = anon.get("/", params={"type": "SONAR"}).text
    assert names(page) == sonar[:100] and f"{len(sonar)} of {len(rows)} robots" in page
    both = anon.get("/", params={"type": "sonar", "model": "PatrolBot", "q": "b00"}).text
    want = [r["name"] for r in rows if r["model"] == "PatrolBot" and r["name"] in sonar]
    assert names(both) == [n for n in want if n.startswith("B00")] != []


def counts(page: str, table: str) -> dict[str, tuple[str, ...]]:
    body = re.search(rf'id="{table}">(.*?)</table>', page, re.S)
    assert body
    return {
        htmllib.unescape(label): (htmllib.unescape(href), *nums)
        for href, label, *nums in re.findall(
            r'<tr><td><a href="([^"]+)">([^<]+)</a></td>'
            r'<td class="num">(\d+)</td>(?:<td class="num">(\d+)</td>)?',
            body.group(1),
        )
    }


def test_the_counts_are_links_that_filter_and_follow_the_filter(
    fleet: Store, anon: TestClient
) -> None:
    rows = facts(fleet)
    page = anon.get("/").text
    models = counts(page, "by-model")
    patrol = sum(r["model"] == "PatrolBot" for r in rows)
    assert models["PatrolBot"][:2] == ("/?model=PatrolBot", str(patrol))
    assert models["(none)"][0] == "/?model="
    kinds = counts(page, "by-type")
    sonar = with_sonar(fleet)
    assert kinds["sonar"][:2] == ("/?type=sonar", str(len(sonar)))
    # Following a link: the table and the counts are those of the filtered robots.
    filtered = anon.get(kinds["sonar"][0]).text
    assert names(filtered) == sonar[:100]
    assert "sonar" in filtered and 'aria-label="drop the device type filter"' in filtered
    models = counts(filtered, "by-model")
    want = {r["model"] or "(none)" for r in rows if r["name"] in sonar}
    assert set(models) == want
    assert sum(int(m[1]) for m in models.values()) == len(sonar)
    # A model link keeps the type filter; the type filter's chip drops it.
    both = anon.get(models["PatrolBot"][0]).text
    assert models["PatrolBot"][0] == "/?model=PatrolBot&type=sonar"
    assert names(both) == [
        r["name"] for r in rows if r["name"] in sonar and r["model"] == "PatrolBot"
    ]
    assert 'href="/?model=PatrolBot" aria-label="drop the device type filter"' in both
    assert set(counts(both, "by-type")) >= {"sonar", "laser"}


def test_the_last_change_columns_name_when_and_who(fleet: Store, anon: TestClient) -> None:
    page = anon.get("/").text
    for name, actor in (("Guide", "bob"), ("Porter", "alice"), ("B00010", "carol")):
        last = fleet.history(name)[0]
        row = re.search(rf'<tr>\s*<td><a href="/robots/{name}">.*?</tr>', page, re.S)
        assert row, name
        when = last.created_at.strftime("%Y-%m-%d %H:%M")
        assert (
            f'<a href="/changesets/{last.id}" title="changeset {last.id}">{when}</a>'
            in row.group(0)
        )
        assert f"<td>{actor}</td>" in row.group(0)
    by_actor = names(anon.get("/?sort=actor").text)
    assert by_actor[:3] == ["Porter", "B00005", "Guide"]  # alice, alice, bob: then carol


def form_fields(page: str) -> dict[str, str]:
    """The hidden fields of the bulk edit's confirm form."""
    m = re.search(r'<form method="post" action="/fleet/edit">(.*?)</form>', page, re.S)
    assert m, "no confirm form"
    return {
        htmllib.unescape(k): htmllib.unescape(v)
        for k, v in re.findall(r'<input type="hidden" name="([^"]+)" value="([^"]*)">', m.group(1))
    }


def csrf(web: TestClient) -> str:
    m = re.search(r'name="csrf" value="([^"]+)"', web.get("/").text)
    assert m
    return m.group(1)


def test_a_bulk_edit_over_the_filter_previews_then_saves_one_changeset(
    fleet: Store, web: TestClient
) -> None:
    sonar = with_sonar(fleet)
    page = web.get("/?type=sonar").text
    assert f"Bulk edit the {len(sonar)} robots of this filter" in page
    assert '<input type="hidden" name="type" value="sonar">' in page
    before = fleet.revision()
    data = {"csrf": csrf(web), "type": "sonar", "op": "set_param", "name": "max_speed",
            "value": "0.5", "action": "preview"}  # fmt: skip
    preview = web.post("/fleet/edit", data=data)
    assert preview.status_code == 200
    text = preview.text
    assert f"changes {len(sonar)} robots" in text and "param set max_speed=0.5" in text
    assert "~ param max_speed: &#39;1.0&#39; -&gt; &#39;0.5&#39;" in text
    assert f"Save: change {len(sonar)} robots" in text
    assert fleet.revision() == before  # a preview writes nothing
    confirm = form_fields(text)
    assert (
        confirm["op"] == "set_param" and confirm["type"] == "sonar" and confirm["action"] == "save"
    )
    saved = web.post("/fleet/edit", data={**confirm, "message": "slow the sonar robots"},
                     follow_redirects=False)  # fmt: skip
    assert saved.status_code == 303
    cs = fleet.revision()
    assert (
        saved.headers["location"]
        == f"/?type=sonar&msg=bulk+edit%3A+{len(sonar)}+robots+changed&cs={cs}"
    )
    assert cs == before + 1
    info = fleet.history()[0]
    assert (info.actor, info.message, info.robots) == (
        "editor",
        "slow the sonar robots",
        len(sonar),
    )
    for robot in fleet.fleet_at(cs).robots:
        speed = {p.name: p.value for p in robot.params}.get("max_speed")
        assert (speed == "0.5") == (robot.name in sonar), robot.name
    # The same again changes nothing, and says so.
    nothing = web.post("/fleet/edit", data=data).text
    assert "Nothing to change" in nothing and f"changes 0 robots of the {len(sonar)}" in nothing


def test_a_bulk_edit_whose_robots_moved_on_is_shown_again_not_saved(
    fleet: Store, web: TestClient
) -> None:
    data = {"csrf": csrf(web), "q": "B0000*", "op": "set_key", "module": "HAD_SONAR",
            "alias": "*", "key": "pose_x", "value": "0.25", "action": "preview"}  # fmt: skip
    preview = web.post("/fleet/edit", data=data).text
    # B00000..B00009 match; those with sonars (0, 3, 6, 9) change, both tables each.
    assert "changes 4 robots" in preview and "(6 left as they are)" in preview
    confirm = form_fields(preview)
    fleet.set_param("max_speed", "2", robots=["B00003"], actor="dave")  # meanwhile
    before = fleet.revision()
    stale = web.post("/fleet/edit", data=confirm)
    assert stale.status_code == 409 and "changed since the preview" in stale.text
    assert fleet.revision() == before
    saved = web.post("/fleet/edit", data=form_fields(stale.text), follow_redirects=False)
    assert saved.status_code == 303 and fleet.revision() == before + 1
    for i in (0, 3, 6, 9):
        for alias in ("0", "1"):
            assert "pose_x = 0.25" in fleet.settings_for_module("HAD_SONAR", alias, f"B0000{i}")
    assert fleet.get_param("max_speed", "B00003") == "2"  # dave's change kept


def test_a_bulk_edit_that_cannot_be_made_says_why_in_one_line(
    fleet: Store, web: TestClient
) -> None:
    token = csrf(web)
    r = web.post("/fleet/edit", data={"csrf": token, "op": "set_param", "name": "", "value": "1"})
    assert r.status_code == 400 and "set param: give the name" in r.text
    assert 'value="set_param" selected' in r.text  # what was typed is kept
    r = web.post("/fleet/edit", data={"csrf": token, "op": "drop_table"})
    assert r.status_code == 400 and "unknown bulk edit &#39;drop_table&#39;" in r.text
    r = web.post("/fleet/edit", data={"csrf": token, "q": "nobody-*", "op": "unset_param",
                                      "name": "model"})  # fmt: skip
    assert r.status_code == 400 and "no robot matches this filter" in r.text
    assert "Traceback" not in r.text
    web.cookies.clear()
    r = web.post("/fleet/edit", data={"csrf": token, "op": "unset_param", "name": "model"},
                 headers={"Sec-Fetch-Site": "same-origin"}, follow_redirects=False)  # fmt: skip
    # No session: the login page, the bulk form kept to be sent again after it.
    assert r.status_code == 401 and 'name="login_token"' in r.text
    assert 'name="op" value="unset_param"' in r.text


def test_two_spellings_of_a_device_type_count_as_one(fleet: Store, anon: TestClient) -> None:
    sonar = with_sonar(fleet)
    devices = sum(len(fleet.find_logical_devices_by_type("sonar", n)) for n in sonar)
    fleet.add_device("Scout2", NewDevice(type="SONAR"))  # Scout2 had none
    fleet.add_device("Scout", NewDevice(type="Sonar"))  # Scout had two
    kinds = counts(anon.get("/").text, "by-type")
    assert "SONAR" not in kinds and "Sonar" not in kinds
    assert kinds["sonar"][1:] == (str(len(sonar) + 1), str(devices + 2))
    page = anon.get("/", params={"type": "Sonar"}).text
    assert "Scout2" in names(page) and f"{len(sonar) + 1} of" in page


def test_counts_kept_across_writes_equal_counts_made_afresh(fleet: Store) -> None:
    """The fleet's counts, columns and sort keys are kept per robot and brought up to
    date from the changesets since (a write reads only the robots it touched): after
    every kind of write they must equal those of a store read from scratch, for every
    filter and every sort."""
    from rpdstore import fleet_table as ft

    filters = [ft.FleetFilter(), ft.FleetFilter(type="sonar"), ft.FleetFilter(model="PatrolBot"),
               ft.FleetFilter(text="b0001")]  # fmt: skip

    def counts() -> list[tuple[Any, ...]]:
        out: list[tuple[Any, ...]] = []
        for f in filters:
            t = fleet.fleet_table(ft.FleetQuery(filter=f))
            out.append((t.matched, t.total, t.by_model, t.by_type))
            for sort in ft.SORTS:  # and every row, in every order, as kept
                for desc in (False, True):
                    q = ft.FleetQuery(filter=f, sort=cast(Any, sort), desc=desc, size=500)
                    out.append(fleet.fleet_table(q).rows)
        return out

    def afresh() -> list[tuple[Any, ...]]:
        ft.clear_cache()
        return counts()

    def leaf(devices: list[Any]) -> int:
        return int(next(d.id for d in devices if not any(o.base == d.id for o in devices)))

    counts()  # the summary kept from here on
    cs = fleet.history()[0].id
    writes: list[Callable[[], object]] = [
        lambda: fleet.set_param("model", "Other", robots=["B00003"]),
        lambda: fleet.add_device("B00004", NewDevice("sonar", 0.1, 0.0, 0.0, 0.0)),
        lambda: fleet.remove_device("Guide", leaf(fleet.all_logical_devices("Guide"))),
        lambda: fleet.rename_robot("B00006", "Renamed"),
        lambda: fleet.remove_robots(["B00007"]),
        lambda: fleet.copy_robot("Porter", "Porter2"),
        lambda: fleet.add_robot("Empty"),
        lambda: fleet.revert(cs, force=True),
    ]
    for write in writes:
        write()
        kept = counts()
        assert kept == afresh()
    assert kept[0][1] == len(fleet.robots())
