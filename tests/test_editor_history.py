"""The editor's fleet-wide history (``/history``) and changeset pages over HTTP: filters by
robot, actor and date, pages by id, links, device tables drawn record by record,
added settings with their text, prev/next within a filter; on SQLite and PostgreSQL."""

from __future__ import annotations

import html
import re
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from helpers import rpd_file
from sqlalchemy import update

from rpdstore.db import engine as db_engine
from rpdstore.db import history as db_history
from rpdstore.edit import NewDevice
from rpdstore.importers.csimpledb.document import LegacyTable
from rpdstore.server import asgi
from rpdstore.server.editor.changesets import ROBOTS_PER_PART
from rpdstore.server.editor.fleet_history import PER_PAGE
from rpdstore.store import Store

BASE = "http://127.0.0.1:8642"
TOKEN = "h" * 43
DEVICE_FIELDS = ("id", "type", "chaining", "base", "x", "y", "yaw", "module", "alias", "label")


@pytest.fixture
def anon(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


def ids_on(page: str) -> list[int]:
    """The changesets a history page lists, in order."""
    table = re.search(r'<table class="history fleet-history">(.*?)</table>', page, re.S)
    if table is None:
        return []
    return [int(n) for n in re.findall(r'<td><a href="/changesets/(\d+)', table.group(1))]


def link(page: str, rel: str) -> str | None:
    m = re.search(rf'<a href="([^"]*)" rel="{rel}">', page)
    return None if m is None else html.unescape(m.group(1))


def robots_cell(page: str, cs: int) -> str:
    row = re.search(rf'<a href="/changesets/{cs}[^"]*">{cs}</a>.*?</tr>', page, re.S)
    assert row, f"changeset {cs} is not listed"
    cell = re.search(r'<td class="robots">(.*?)</td>', row.group(0), re.S)
    assert cell
    return cell.group(1)


def dated(store: Store, when: dict[int, str]) -> None:
    """Give changesets the UTC times ``when`` (as if made then), in the store itself."""
    with db_engine.write_transaction(store.engine(write=True)) as conn:
        for cs, text in when.items():
            at = datetime.fromisoformat(text).replace(tzinfo=UTC)
            conn.execute(
                update(db_history.changeset_t)
                .where(db_history.changeset_t.c.id == cs)
                .values(created_at=at)
            )


def many_changesets(store: Store, n: int, actor: str) -> None:
    """``n`` changesets by ``actor`` that touch Porter without changing it, in one
    transaction: each records Porter's state before it, as any write does."""
    with db_engine.write_transaction(store.engine(write=True)) as conn:
        first = db_history.Recorder()
        first.robots(conn, ["Porter"])
        for i in range(n):
            rec = db_history.Recorder()
            rec.before.update(first.before)
            rec.commit(conn, command="edit", actor=actor, message=f"check {i}")


def device_table(
    robot: str, records: Sequence[tuple[str, ...]], fields: tuple[str, ...]
) -> LegacyTable:
    return LegacyTable(f"{robot}:RPD_logical_devices", fields, tuple(records))


# -- the history list ------------------------------------------------------------------


def test_the_history_lists_changesets_newest_first_with_links(
    store: Store, anon: TestClient
) -> None:
    store.set_param("max_speed", "0.5", robots=["Guide"], actor="alice", message="slower")
    store.set_param("max_speed", "0.7", robots=["Scout"], actor="bob")
    assert 'href="/history"' in anon.get("/").text  # in the nav of every page
    page = anon.get("/history")
    assert page.status_code == 200
    assert ids_on(page.text) == [3, 2, 1]
    assert "1–3 of 3 changesets" in page.text
    assert robots_cell(page.text, 2) == '<a href="/robots/Guide">Guide</a>'
    row = re.search(r'href="/changesets/2">2</a>.*?</tr>', page.text, re.S)
    assert row and "alice" in row.group(0) and "slower" in row.group(0)
    assert 'href="/history?actor=alice"' in row.group(0)
    imported = robots_cell(page.text, 1)
    assert re.findall(r'href="/robots/(\w+)"', imported) == ["Guide", "Porter", "Scout", "Scout2"]
    assert "more" not in imported
    row1 = re.search(r'href="/changesets/1">1</a>.*?</tr>', page.text, re.S)
    assert row1 and "4 robots, 1 table, selection" in row1.group(0)


def test_robots_beyond_a_few_are_counted_and_the_filtered_one_comes_first(
    store: Store, anon: TestClient, tmp_path: Path
) -> None:
    names = [f"Unit{i:02d}" for i in range(12)]
    store.import_file(rpd_file(tmp_path / "units.xml", names), actor="carol")
    done = store.set_param("zone", "B", all_robots=True, actor="carol")
    assert done.changeset == 3 and len(done.robots) == 16
    page = anon.get("/history").text
    cell = robots_cell(page, 3)
    assert re.findall(r'href="/robots/(\w+)"', cell) == [
        "Guide",
        "Porter",
        "Scout",
        "Scout2",
        "Unit00",
    ]
    assert cell.endswith(" and 11 more")
    mine = anon.get("/history", params={"robot": "Unit07"}).text
    assert ids_on(mine) == [3, 2]
    assert re.findall(r'href="/robots/(\w+)"', robots_cell(mine, 3))[0] == "Unit07"
    assert robots_cell(mine, 3).endswith(" and 11 more")


def test_filters_by_robot_actor_and_date(store: Store, anon: TestClient) -> None:
    store.set_param("max_speed", "0.5", robots=["Guide"], actor="alice")  # 2
    store.set_param("max_speed", "0.6", robots=["Scout"], actor="bob")  # 3
    store.set_param("max_speed", "0.7", robots=["Guide", "Scout"], actor="alice")  # 4
    store.set_param("max_speed", "0.8", robots=["Porter"], actor="alice")  # 5
    dated(
        store,
        {
            1: "2026-03-01T08:00:00",
            2: "2026-03-01T23:59:59",
            3: "2026-03-02T00:00:00",
            4: "2026-03-05T12:00:00",
            5: "2026-04-01T00:00:00",
        },
    )

    def ids(**params: str) -> list[int]:
        r = anon.get("/history", params=params)
        assert r.status_code == 200, r.text
        return ids_on(r.text)

    assert ids(robot="Guide") == [4, 2, 1]
    assert ids(robot="Scout") == [4, 3, 1]
    assert ids(actor="alice") == [5, 4, 2]
    assert ids(actor="bob") == [3]
    assert ids(robot="Guide", actor="alice") == [4, 2]
    assert ids(**{"from": "2026-03-02"}) == [5, 4, 3]
    assert ids(to="2026-03-01") == [2, 1]  # the whole day, to its last second
    assert ids(**{"from": "2026-03-02", "to": "2026-03-05"}) == [4, 3]
    assert ids(robot="Scout", **{"from": "2026-03-02", "to": "2026-03-31"}) == [4, 3]
    assert ids(robot="Nobody") == []
    typo = anon.get("/history", params={"robot": "guide"}).text
    assert (
        "no changeset touched a robot named &#39;guide&#39;; did you mean &#39;Guide&#39;?" in typo
    )
    store.remove_robots(["Porter"])  # 6: a removed robot keeps its history
    assert ids(robot="Porter") == [6, 5, 1]
    assert "unknown-robot" not in anon.get("/history", params={"robot": "Porter"}).text
    assert ids(actor="Alice") == []  # exactly the name recorded
    page = anon.get("/history", params={"robot": "Guide", "actor": "alice"}).text
    assert 'name="robot" value="Guide"' in page and 'name="actor" value="alice"' in page
    assert "matching the filter" in page
    assert '<option value="alice">' in page and '<option value="bob">' in page
    # the changesets' links carry the filter, for prev/next within it
    assert 'href="/changesets/4?robot=Guide&amp;actor=alice"' in page
    # a bad date: one clear line next to its field
    r = anon.get("/history", params={"from": "2026-13-40", "robot": "Guide"})
    assert r.status_code == 400
    assert "&#39;2026-13-40&#39; is not a date (YYYY-MM-DD)" in r.text
    assert 'aria-describedby="from-error"' in r.text and "Traceback" not in r.text
    assert ids_on(r.text) == [4, 2, 1]  # the rest of the filter still applies
    r = anon.get("/history", params={"from": "2026-03-05", "to": "2026-03-01"})
    assert r.status_code == 400 and "2026-03-01 is before 2026-03-05" in r.text
    assert anon.get("/history", params={"before": "x", "after": "-1"}).status_code == 200


def test_pages_of_changesets_by_id(store: Store, anon: TestClient) -> None:
    many_changesets(store, 2 * PER_PAGE + 20, actor="loop")  # ids 2 .. 121
    top = 2 * PER_PAGE + 21
    first = anon.get("/history").text
    assert ids_on(first) == list(range(top, top - PER_PAGE, -1))
    assert f"1–{PER_PAGE} of {top} changesets" in first
    assert link(first, "prev") is None and link(first, "first") is None
    older = link(first, "next")
    assert older == f"/history?before={top - PER_PAGE + 1}"
    second = anon.get(older).text
    assert ids_on(second) == list(range(top - PER_PAGE, top - 2 * PER_PAGE, -1))
    assert f"{PER_PAGE + 1}–{2 * PER_PAGE} of {top}" in second
    third_url = link(second, "next")
    assert third_url is not None
    third = anon.get(third_url).text
    assert ids_on(third) == list(range(top - 2 * PER_PAGE, 0, -1))
    assert link(third, "next") is None and link(third, "last") is None
    back = link(third, "prev")
    assert back is not None and ids_on(anon.get(back).text) == ids_on(second)
    newest = link(third, "first")
    assert newest == "/history" and ids_on(anon.get(newest).text) == ids_on(first)
    oldest = link(first, "last")
    assert oldest is not None and ids_on(anon.get(oldest).text) == list(range(PER_PAGE, 0, -1))
    # a new changeset does not shift the page being read
    store.set_param("max_speed", "1", robots=["Guide"])
    assert ids_on(anon.get(older).text) == ids_on(second)
    # a filter is carried by the page links
    mine = anon.get("/history", params={"actor": "loop"}).text
    assert ids_on(mine)[0] == top and 1 not in ids_on(mine)
    assert link(mine, "next") == f"/history?actor=loop&before={top - PER_PAGE + 1}"


# -- the changeset page ----------------------------------------------------------------


def test_device_table_changes_are_records_with_changed_cells_marked(
    store: Store, anon: TestClient, tmp_path: Path
) -> None:
    gps = "[GPS]\nCOM_port = /dev/ttyUSB0\nbaud_rate = 4800\n"
    added = store.add_device(
        "Guide",
        NewDevice("gps", x=0.1, module="HAD_GPS", alias="1"),
        settings=("HAD_GPS", "1", gps),
        actor="alice",
    )
    page = anon.get(f"/changesets/{added.changeset}").text
    assert "&#39;fields&#39;" not in page and "&#39;records&#39;" not in page  # no dict repr
    assert 'robot <a href="/robots/Guide">Guide</a> changed' in page
    # the added settings with their text
    assert "settings HAD_GPS:1 added" in page
    assert '<pre class="ini added">[GPS]\nCOM_port = /dev/ttyUSB0\nbaud_rate = 4800\n</pre>' in page
    # the device table, its fields as columns, the new record as a row
    assert "table Guide:RPD_logical_devices changed (8 records: 1 added, 7 unchanged)" in page
    header = re.search(r'<table class="rows">\s*<tr><th></th>(.*?)</tr>', page, re.S)
    assert header and re.findall(r"<th[^>]*>([^<]+)</th>", header.group(1))[:4] == [
        "id",
        "type",
        "chaining",
        "base",
    ]
    row = re.search(r'<tr class="added">.*?</tr>', page, re.S)
    assert row and "+ id 8" in row.group(0)
    assert re.findall(r'<td class="add">([^<]*)</td>', row.group(0))[:2] == ["8", "gps"]
    assert "HAD_GPS" in row.group(0)

    removed = store.remove_device("Guide", 6, actor="bob")
    page = anon.get(f"/changesets/{removed.changeset}").text
    row = re.search(r'<tr class="removed">.*?</tr>', page, re.S)
    assert row and "− id 6" in row.group(0) and "front-left" in row.group(0)
    assert '<tr class="added">' not in page and '<tr class="changed">' not in page
    assert removed.changeset is not None  # and 'rpdstore show' lists the record too
    lines = store.show(removed.changeset).diff.lines()
    assert lines[2:4] == ["~ robot 'Guide' changed", "    ~ table Guide:RPD_logical_devices"]
    assert lines[4].startswith("        - id 6: id='6', type='sonar', ")
    assert lines[4].endswith("label='front-left'") and len(lines) == 5

    # a record changed, a field added, one removed (an import of an edited table)
    fields = DEVICE_FIELDS
    before = [
        ("1", "mobile_base", "1", "", "0", "0", "0", "HAD_BASE", "0", "base"),
        ("2", "laser", "0", "1", "0.25", "0", "0", "HAD_LASER", "0", "front laser"),
    ]
    store.import_file(
        rpd_file(tmp_path / "a.xml", ["Lab"], extra=[device_table("Lab", before, fields)])
    )
    after_fields = (*(f for f in fields if f != "yaw"), "serial")
    after = [
        ("1", "mobile_base", "1", "", "0", "0", "HAD_BASE", "0", "base", "B-1"),
        ("2", "laser", "0", "1", "0.35", "0", "HAD_LASER", "0", "front lidar", "L-7"),
    ]
    table = device_table("Lab", after, after_fields)
    store.import_file(rpd_file(tmp_path / "b.xml", ["Lab"], extra=[table]), replace=True)
    cs = store.history("Lab")[0].id
    page = anon.get(f"/changesets/{cs}").text
    assert '<p class="fields added">fields added: <code>serial</code>' in page
    assert '<p class="fields removed">fields removed: <code>yaw</code>' in page
    assert '<th class="add">serial</th>' in page and '<th class="del">yaw</th>' in page
    row = re.search(r'<tr class="changed">.*?</tr>', page, re.S)
    assert row and "~ id 2" in row.group(0)
    cells = re.findall(
        r'<td class="changed"><del>([^<]*)</del><ins>([^<]*)</ins></td>', row.group(0)
    )
    assert cells == [("0.25", "0.35"), ("front laser", "front lidar")]
    assert '<td class="add">L-7</td>' in row.group(0) and '<td class="del">0</td>' in row.group(0)
    same = re.search(r'<tr class="same">.*?</tr>', page, re.S)  # record 1: only the fields moved
    assert same and '<td class="add">B-1</td>' in same.group(0) and "changed" not in same.group(0)
    assert "(2 records: 1 changed, 1 unchanged)" in page
    assert "unchanged-robots" not in page  # Lab, the one robot it touched, changed
    # an import that rewrites Lab as it was, and adds Lab2
    store.import_file(rpd_file(tmp_path / "c.xml", ["Lab", "Lab2"], extra=[table]), replace=True)
    again = store.history()[0]
    assert again.id == cs + 1 and again.robots == 2
    page = anon.get(f"/changesets/{again.id}").text
    assert re.findall(r'robot <a href="/robots/(\w+)">', page) == ["Lab2"]
    assert "1 of the robots it touched came out unchanged." in page


def test_prev_and_next_between_changesets_and_within_a_robot(
    store: Store, anon: TestClient
) -> None:
    store.set_param("max_speed", "0.5", robots=["Guide"])  # 2
    store.set_param("max_speed", "0.6", robots=["Scout"])  # 3
    store.set_param("max_speed", "0.7", robots=["Guide"])  # 4
    page = anon.get("/changesets/2").text
    assert link(page, "prev") == "/changesets/1" and link(page, "next") == "/changesets/3"
    assert link(anon.get("/changesets/1").text, "prev") is None
    assert link(anon.get("/changesets/4").text, "next") is None
    mine = anon.get("/changesets/2", params={"robot": "Guide"}).text
    assert link(mine, "prev") == "/changesets/1?robot=Guide"
    assert link(mine, "next") == "/changesets/4?robot=Guide"
    assert 'href="/history?robot=Guide">History (filtered)' in mine
    assert link(anon.get("/changesets/4?robot=Guide").text, "next") is None
    # within a robot, a changeset of many robots shows that robot's part, and all on demand
    one = anon.get("/changesets/1", params={"robot": "Scout"}).text
    assert re.findall(r'robot <a href="/robots/(\w+)">', one) == ["Scout"]
    assert "Showing Scout's part" in one
    every = anon.get("/changesets/1?robot=Scout&all=1").text
    assert re.findall(r'robot <a href="/robots/(\w+)">', every) == [
        "Guide",
        "Porter",
        "Scout",
        "Scout2",
    ]
    assert link(every, "next") == "/changesets/3?robot=Scout"
    other = anon.get("/changesets/2", params={"robot": "Scout"}).text
    assert "It did not touch a robot named Scout" in other
    assert anon.get("/changesets/99").status_code == 404
    assert "no changeset 99" in anon.get("/changesets/99").text
    assert anon.get(f"/changesets/{2**70}").status_code == 404
    assert anon.get("/changesets/-1").status_code == 404


def test_a_changeset_of_many_robots_is_shown_in_parts(
    store: Store, anon: TestClient, tmp_path: Path
) -> None:
    names = [f"Unit{i:03d}" for i in range(ROBOTS_PER_PART + 5)]
    store.import_file(
        rpd_file(tmp_path / "units.xml", names, params={n: [("zone", "A")] for n in names})
    )
    page = anon.get("/changesets/2").text
    shown = re.findall(r'robot <a href="/robots/(\w+)">', page)
    assert shown == names[:ROBOTS_PER_PART]
    assert f"Robots 1–{ROBOTS_PER_PART} of {len(names)} (by name)" in page
    assert "part 1 of 2" in page
    assert link(page, "next") is None  # the newest changeset
    rest = re.search(r'<a href="([^"]*)" rel="next" class="part">', page)
    assert rest and rest.group(1) == "/changesets/2?part=2"
    page2 = anon.get(rest.group(1)).text
    assert re.findall(r'robot <a href="/robots/(\w+)">', page2) == names[ROBOTS_PER_PART:]
    assert 'param zone = <span class="add"><code>A</code>' in page2


# -- table diffs (what both the page and 'rpdstore show' draw) -------------------------


def test_tables_without_ids_match_records_by_content_and_repeated_fields_by_place() -> None:
    from rpdstore.table_diff import table_diff

    log = table_diff(
        {"fields": ["k", "v"], "records": [["a", "1"], ["b", "2"], ["c", "3"]]},
        {"fields": ["k", "v"], "records": [["a", "1"], ["b", "20"], ["d", "4"], ["c", "3"]]},
    )
    assert [(r.kind, r.label) for r in log.rows] == [("changed", "row 2"), ("added", "row 3")]
    assert log.rows[0].changed == (False, True) and log.unchanged == 2
    assert log.lines() == ["~ row 2: v '2' -> '20'", "+ row 3: k='d', v='4'"]
    odd = table_diff(
        {"fields": ["a", "a"], "records": [["1", "2"]]},
        {"fields": ["a", "a", "b"], "records": [["1", "3", "x"]]},
    )
    assert odd.fields == ("a", "a", "b") and odd.added_fields == ("b",)
    assert [(r.kind, r.changed) for r in odd.rows] == [("changed", (False, True, False))]
    new = table_diff(None, {"fields": ["id", "type"], "records": [["2", "laser"], ["1", "base"]]})
    assert new.added_fields == () and [r.label for r in new.rows] == ["id 2", "id 1"]
    assert new.summary() == "2 records: 2 added, 0 unchanged"
    repeated_ids = table_diff(
        {"fields": ["id", "x"], "records": [["1", "a"], ["1", "b"]]},
        {"fields": ["id", "x"], "records": [["1", "a"], ["1", "c"]]},
    )
    assert [r.label for r in repeated_ids.rows] == ["row 2"]  # ids that repeat key nothing
    assert table_diff(
        {"fields": ["x"], "records": [["1"]]}, {"fields": ["x"], "records": [["1"]]}
    ).equal


def test_a_robots_page_links_its_whole_history(store: Store, anon: TestClient) -> None:
    store.set_param("model", "X", robots=["Guide"], actor="Ana")
    html = anon.get("/robots/Guide").text
    assert 'href="/history?robot=Guide" id="all-history"' in html
    listed = anon.get("/history", params={"robot": "Guide"}).text
    assert "Ana" in listed and 'href="/robots/Guide"' in listed
