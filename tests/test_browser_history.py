"""The fleet's history and a changeset page in a real browser (Playwright on Debian's
Chromium, as tests/test_browser.py): filter by robot from the nav's History page,
open a changeset, see its device table as records with the changed cells marked,
and walk to the next changeset of the robot.  Screenshot in $RPDSTORE_TEST_ARTIFACTS."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from browserkit import SAMPLE, launch, require_chromium, serving_editor, shot

from rpdstore.edit import NewDevice
from rpdstore.store import open_store

require_chromium()
pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A server over a store where Guide got a GPS (2), Scout a speed (3), Guide lost
    sonar 6 (4)."""
    db = tmp_path_factory.mktemp("history") / "fleet.sqlite"
    store = open_store(db)
    store.import_file(SAMPLE)
    store.add_device(
        "Guide",
        NewDevice("gps", x=0.12, y=-0.05, module="HAD_GPS", alias="1"),
        settings=("HAD_GPS", "1", "[GPS]\nCOM_port = /dev/ttyUSB0\nbaud_rate = 4800\n"),
        actor="alice",
        message="GPS on Guide",
    )
    store.set_param("max_speed", "0.6", robots=["Scout"], actor="bob")
    store.remove_device("Guide", 6, actor="alice", message="front-left sonar broke")
    with store, serving_editor(store, "c" * 43) as url:
        yield url


def test_filter_the_history_by_robot_and_read_a_changeset(server: str) -> None:
    with launch() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(server + "/")
        page.click("header nav >> text=History")
        assert page.locator("table.fleet-history tr td:first-child a").all_inner_texts() == [
            "4",
            "3",
            "2",
            "1",
        ]
        page.fill("input[name=robot]", "Guide")
        page.click("form.history-filter button")
        links = page.locator("table.fleet-history tr td:first-child a")
        assert links.all_inner_texts() == ["4", "2", "1"]
        page.screenshot(path=shot("history_filtered_by_robot"), full_page=True)
        links.nth(1).click()  # changeset 2: the GPS
        assert page.locator("h1").inner_text() == "Changeset 2"
        assert "[GPS]" in page.locator("pre.ini.added").inner_text()
        added = page.locator("table.rows tr.added")
        assert added.count() == 1 and "gps" in added.inner_text()
        green = added.locator("td").first.evaluate("e => getComputedStyle(e).backgroundColor")
        assert green == "rgb(236, 253, 243)"  # drawn as an added record
        page.screenshot(path=shot("changeset_device_rows"), full_page=True)
        page.click("a[rel=next]")  # the next changeset of Guide: 4, not Scout's 3
        assert page.locator("h1").inner_text() == "Changeset 4"
        removed = page.locator("table.rows tr.removed")
        assert removed.count() == 1 and "front-left" in removed.inner_text()
        struck = removed.locator("td").first.evaluate("e => getComputedStyle(e).textDecorationLine")
        assert struck == "line-through"
        page.click("a[rel=prev]")
        assert page.url.endswith("/changesets/2?robot=Guide")
