"""Destructive editor actions over HTTP: each shows its effect on a confirm page first,
writes nothing until confirmed, refuses a confirm the store moved under, and names
what it did in its banner (with the changeset and an Undo that is itself confirmed)."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from helpers import confirm_fields, rpd_file

from rpdstore.changes_summary import summarize
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, Robot
from rpdstore.server import asgi
from rpdstore.store import Store, open_store

BASE = "http://127.0.0.1:8642"
TOKEN = "c" * 43
FLEET = 500


def login(store: Store) -> TestClient:
    client = TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE)
    assert client.post("/login", data={"token": TOKEN}).status_code == 200
    return client


@pytest.fixture
def web(store: Store) -> Iterator[TestClient]:
    with login(store) as client:
        yield client


@pytest.fixture
def fleet(new_store: Callable[[str], str], tmp_path: Path) -> Iterator[Store]:
    """A store holding one import of FLEET robots (2 settings tables and 1 parameter each)."""
    names = [f"R{i:04d}" for i in range(FLEET)]
    path = rpd_file(
        tmp_path / "fleet.xml",
        names,
        params={n: [("model", "Patrol")] for n in names},
        settings={n: {("HAD_GPS", "0"): "a = 1\n", ("HAD_LASER", "0"): "b = 2\n"} for n in names},
    )
    with open_store(new_store("fleet")) as s:
        s.import_file(path)
        yield s


def banner(html: str) -> str:
    m = re.search(r'<p class="banner ok" role="status">(.*?)</p>', html, re.S)
    assert m, "no banner"
    return m.group(1)


def text_of(html: str, id_: str, tag: str = "p") -> str:
    """The text of the element ``id_`` (a ``tag``), tags and extra spaces left out."""
    m = re.search(rf'id="{id_}"[^>]*>(.*?)</{tag}>', html, re.S)
    assert m, f"no #{id_}"
    return " ".join(re.sub(r"<[^>]+>", " ", m.group(1)).split())


def test_reverting_an_import_shows_its_effect_and_writes_nothing_until_confirmed(
    fleet: Store,
) -> None:
    imported = fleet.history()[0].id
    with login(fleet) as web:
        page = web.get(f"/changesets/{imported}/revert")
        assert page.status_code == 200
        assert text_of(page.text, "summary") == (
            f"Reverting changeset {imported} removes 500 robots, 1,000 settings tables, "
            "500 parameters."
        )
        shown = re.findall(r"<span class=\"del\">- robot &#39;(R\d+)&#39; removed", page.text)
        assert 0 < len(shown) < FLEET and shown[0] == "R0000"  # a long diff, cut...
        assert f"and {FLEET - len(shown):,} more lines not shown" in page.text  # ...and counted
        assert 'name="message"' in page.text  # the why of the confirm
        assert len(fleet.robots()) == FLEET and fleet.history()[0].id == imported  # no write
        fields = confirm_fields(page.text)
        unconfirmed = {k: v for k, v in fields.items() if k != "step"}
        r = web.post(f"/changesets/{imported}/revert", data=unconfirmed)
        assert r.status_code == 409 and len(fleet.robots()) == FLEET  # not from the page
        r = web.post(f"/changesets/{imported}/revert", data={**fields, "message": "wrong file"})
        assert r.status_code == 200 and fleet.robots() == []
        revert = fleet.history()[0]
        assert revert.message == "wrong file" and revert.reverts == imported
        said = banner(r.text)
        assert said.startswith(
            f"changeset {imported} reverted: removed 500 robots, 1,000 settings tables"
        )
        assert f'href="/changesets/{revert.id}"' in said
        undo = re.search(r'href="(/changesets/\d+/revert)" class="undo"', said)
        assert undo and undo.group(1) == f"/changesets/{revert.id}/revert"
        again = web.get(undo.group(1))  # the undo is itself a confirm page
        assert "removes" not in text_of(again.text, "summary")
        assert f"Reverting changeset {revert.id} restores 500 robots" in again.text
        assert fleet.robots() == []
        r = web.post(undo.group(1), data=confirm_fields(again.text))
        assert r.status_code == 200 and len(fleet.robots()) == FLEET
        assert "restored 500 robots, 1,000 settings tables, 500 parameters" in banner(r.text)


def test_a_revert_over_later_changes_offers_revert_anyway_or_theirs_first(
    store: Store, web: TestClient
) -> None:
    first = store.set_param("model", "A", robots=["Guide"], message="first").changeset
    later = store.set_param("model", "B", robots=["Guide"], message="later one").changeset
    page = web.get(f"/changesets/{first}/revert")
    assert page.status_code == 200 and 'id="later"' in page.text
    later_part = text_of(page.text, "later", "section")
    assert f"changeset {later}" in later_part and "later one" in later_part
    assert f'href="/changesets/{later}/revert?back=' in page.text  # revert it first
    assert "--force" not in page.text and "Revert anyway" in page.text
    assert text_of(page.text, "summary") == (
        f"Reverting changeset {first} changes parameter model on Guide."
    )
    fields = confirm_fields(page.text)
    assert fields["force"] == "1"
    plain = web.post(f"/changesets/{first}/revert", data={**fields, "force": ""})
    assert plain.status_code == 409 and "cannot be reverted as it is" in plain.text
    assert "--force" not in plain.text and store.get_param("model", "Guide") == "B"
    r = web.post(f"/changesets/{first}/revert", data=fields)  # revert anyway
    assert r.status_code == 200 and store.get_param("model", "Guide") == "PatrolBot"
    assert f"changeset {first} reverted: changed parameter model on Guide" in banner(r.text)
    # The other way: revert the later one first, then the first reverts plainly.
    store.set_param("model", "C", robots=["Scout"])
    one = store.history("Scout")[0].id
    store.set_param("model", "D", robots=["Scout"])
    two = store.history("Scout")[0].id
    r = web.post(
        f"/changesets/{two}/revert", data=confirm_fields(web.get(f"/changesets/{two}/revert").text)
    )
    assert r.status_code == 200 and store.get_param("model", "Scout") == "C"
    page = web.get(f"/changesets/{one}/revert")
    assert 'id="later"' not in page.text and "force" not in confirm_fields(page.text)


def test_a_confirm_is_refused_when_the_store_moved_since_the_page(
    store: Store, web: TestClient
) -> None:
    done = store.set_param("max_speed", "0.4", robots=["Guide"]).changeset
    seen = confirm_fields(web.get(f"/changesets/{done}/revert").text)
    store.set_param("model", "Z", robots=["Porter"])  # somebody else, meanwhile
    r = web.post(f"/changesets/{done}/revert", data=seen)
    assert r.status_code == 409 and "The store changed since you looked" in r.text
    assert store.get_param("max_speed", "Guide") == "0.4"  # nothing reverted
    now = confirm_fields(r.text)  # the page again, as it is now
    assert int(now["rev"]) == store.revision() != int(seen["rev"])
    assert web.post(f"/changesets/{done}/revert", data=now).status_code == 200
    assert "max_speed" not in [p.name for p in store.robot_view("Guide").params]
    # A removal confirm carries the robot's revision the same way.
    seen = confirm_fields(web.get("/robots/Scout/remove").text)
    store.set_param("model", "Y", robots=["Scout"])
    r = web.post("/robots/Scout/remove", data=seen)
    assert r.status_code == 409 and "Scout changed since you looked" in r.text
    assert "Scout" in store.robots()


def test_remove_a_robot_through_its_confirm_page_and_undo_it(store: Store, web: TestClient) -> None:
    view = store.robot_view("Scout2")
    robot_page = web.get("/robots/Scout2").text
    assert 'value="remove"' not in robot_page and "yes, remove it" not in robot_page
    assert 'href="/robots/Scout2/remove"' in robot_page
    old = re.search(r'name="rev" value="(\d+)"', robot_page)
    assert old
    csrf = confirm_fields(web.get("/robots/Scout2/remove").text)["csrf"]
    r = web.post(  # an old page's button: to the confirm page, nothing removed
        "/robots/Scout2/manage", data={"csrf": csrf, "rev": old.group(1), "action": "remove"}
    )
    assert r.url.path == "/robots/Scout2/remove" and "Scout2" in store.robots()
    n_set, n_dev, n_par = len(view.settings), len(view.devices), len(view.params)
    assert text_of(r.text, "summary") == (
        f"Removes robot Scout2 with {n_set} settings tables, {n_dev} devices and "
        f"{n_par} parameters."
    )
    for s in view.settings:
        assert f"<code>{s.module}:{s.alias}</code>" in r.text
    r = web.post("/robots/Scout2/remove", data=confirm_fields(r.text))
    assert r.url.path == "/" and "Scout2" not in store.robots()
    removed = store.history()[0].id
    said = banner(r.text)
    assert said.startswith("removed robot Scout2") and f"/changesets/{removed}/revert" in said
    undo = web.get(f"/changesets/{removed}/revert")
    assert text_of(undo.text, "summary").startswith(
        f"Reverting changeset {removed} restores robot Scout2, {n_set} settings tables"
    )
    assert (
        web.post(f"/changesets/{removed}/revert", data=confirm_fields(undo.text)).status_code == 200
    )
    assert store.robot_view("Scout2").settings == view.settings


def test_remove_a_settings_table_shows_its_text_first(store: Store, web: TestClient) -> None:
    config = store.settings_for_module("HAD_GPS", "0", "Scout2")
    page = web.get("/robots/Scout2").text
    link = "/robots/Scout2/settings/remove?module=HAD_GPS&amp;alias=0"
    assert f'href="{link}"' in page
    r = web.get(link.replace("&amp;", "&"))
    assert r.status_code == 200 and "Remove settings table HAD_GPS:0 from" in r.text
    for line in config.splitlines():
        assert f'<span class="del">-{line}</span>'.replace("'", "&#39;") in r.text
    inferred = [d for d in store.robot_view("Scout2").devices if d.module == "HAD_GPS"]
    assert inferred  # Scout2's devices are inferred: the table's goes with it, and the page says so
    assert f"Its device {inferred[0].id} ({inferred[0].type})" in r.text
    assert store.settings_for_module("HAD_GPS", "0", "Scout2") == config  # a page, no write
    r = web.post(
        "/robots/Scout2/settings/remove?module=HAD_GPS&alias=0",
        data={**confirm_fields(r.text), "message": "no GPS on this one"},
    )
    assert r.status_code == 200 and r.url.path == "/robots/Scout2"
    assert banner(r.text).startswith("HAD_GPS:0 removed")
    assert "HAD_GPS" not in [s.module for s in store.robot_view("Scout2").settings]
    assert store.history("Scout2")[0].message == "no GPS on this one"
    missing = web.get("/robots/Scout2/settings/remove", params={"module": "HAD_GPS", "alias": "0"})
    assert missing.status_code == 404 and "has no settings HAD_GPS:0" in missing.text


def test_remove_a_device_shows_it_and_what_is_mounted_on_it(store: Store, web: TestClient) -> None:
    devices = store.robot_view("Guide").devices
    base = next(d for d in devices if any(o.base == d.id for o in devices))
    mounted = [d.id for d in devices if d.base == base.id]
    page = web.get(f"/robots/Guide/devices/{base.id}/remove")
    assert page.status_code == 200 and 'id="mounted"' in page.text
    for i in mounted:
        assert f'href="/robots/Guide/devices/{i}/remove"' in page.text
    assert 'id="confirm"' not in page.text  # it cannot go first: no confirm
    rev = str(store.robot_revision("Guide"))
    csrf = confirm_fields(web.get(f"/robots/Guide/devices/{mounted[0]}/remove").text)["csrf"]
    forced = web.post(
        f"/robots/Guide/devices/{base.id}/remove",
        data={"csrf": csrf, "rev": rev, "step": "confirm"},
    )
    assert forced.status_code == 400 and f"is mounted on device {base.id}" in forced.text
    assert "Traceback" not in forced.text
    one = next(d for d in devices if d.id == mounted[0])
    page = web.get(f"/robots/Guide/devices/{one.id}/remove")
    assert f"Remove device {one.id} ({one.type}) from" in page.text
    r = web.post(f"/robots/Guide/devices/{one.id}/remove", data=confirm_fields(page.text))
    assert banner(r.text).startswith(f"device {one.id} ({one.type}) removed")
    assert one.id not in [d.id for d in store.all_logical_devices("Guide")]
    cs = store.history("Guide")[0].id
    undo = web.get(f"/changesets/{cs}/revert")
    assert f"restores device {one.id} on Guide" in text_of(undo.text, "summary")
    # A robot whose devices are inferred: the page sends to the module's table instead.
    scout = store.robot_view("Scout").devices[0]
    page = web.get(f"/robots/Scout/devices/{scout.id}/remove")
    assert "inferred from its HAD_* modules" in page.text and 'id="confirm"' not in page.text
    assert f"/robots/Scout/settings/remove?module={scout.module}" in page.text


def test_a_confirm_page_names_no_outside_place_to_go_and_needs_a_login(store: Store) -> None:
    done = store.set_param("max_speed", "0.4", robots=["Guide"]).changeset
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as anon:
        page = anon.get(f"/changesets/{done}/revert")
        assert page.status_code == 200 and 'id="confirm"' not in page.text
        assert "Log in</a> to revert" in page.text
        assert anon.get("/changesets/999/revert").status_code == 404
        assert anon.get("/robots/Nobody/remove").status_code == 404
        assert anon.post("/login", data={"token": TOKEN}).status_code == 200
        # browsers drop tabs and line ends from a link: "/<TAB>/evil.example" is off-site
        for back in ("//evil.example/x", "https://evil.example", "/\\evil.example", "/?msg=hi",
                     "/\t/evil.example", "/\n/evil.example", "/\r/evil.example", ""):  # fmt: skip
            page = anon.get(f"/changesets/{done}/revert", params={"back": back})
            fields = confirm_fields(page.text)
            assert fields["back"] == f"/changesets/{done}"
            assert "evil.example" not in page.text


def test_a_summary_counts_by_kind_and_names_a_single_item() -> None:
    def robot(name: str, *tables: str) -> Robot:
        settings = tuple(ModuleSettings(t, "0", "x = 1\n") for t in tables)
        return Robot(name, (GlobalParam("model", "P"), GlobalParam("model", "Q")), settings)

    many = Fleet(tuple(robot(f"R{i}", "HAD_A", "HAD_B", "HAD_C") for i in range(1500)))
    assert summarize(many, Fleet()).words() == (
        "removes 1,500 robots, 4,500 settings tables, 1,500 parameters"
    )
    one = Fleet((robot("Scout2", "HAD_GPS"),))
    assert summarize(Fleet((robot("Scout2"),)), one).words(revert=True) == (
        "restores HAD_GPS:0 on Scout2"
    )
    assert summarize(one, Fleet((robot("Scout2"),))).words(past=True) == (
        "removed HAD_GPS:0 on Scout2"
    )
    assert summarize(one, one).empty and summarize(one, one).words() == "changes nothing"


def test_a_revert_plan_is_exactly_what_the_revert_then_writes(store: Store) -> None:
    """The confirm page's diff is the plan's: it must be the revert's own, to the item."""
    imported = store.history()[0].id
    changed = store.set_param("model", "B", robots=["Guide"]).changeset
    store.remove_settings("HAD_GPS", "0", robots=["Scout2"])
    removed = store.history()[0].id
    plain = store.preview_revert(imported)
    assert plain.later == (changed, removed)  # the later changesets a plain revert clashes with
    assert {c.robot for c in plain.conflicts} == {"Guide", "Scout2"}
    assert [i.id for i in plain.later_info] == [changed, removed]
    for cs, force in ((removed, False), (imported, True)):
        before = store.revision()
        plan = store.preview_revert(cs, force=force)
        assert store.revision() == before  # a preview writes nothing
        done = store.revert(cs, force=force)
        assert done.changeset is not None
        wrote = store.show(done.changeset).diff.to_json()
        planned = plan.diff().to_json()
        assert planned["robots"] == wrote["robots"] and planned["tables"] == wrote["tables"]
