"""The fleet's history and a changeset page in a real browser (Playwright on Debian's
Chromium, as tests/test_browser.py): filter by robot from the nav's History page,
open a changeset, see its device table as records with the changed cells marked,
and walk to the next changeset of the robot.  Screenshot in $RPDSTORE_TEST_ARTIFACTS."""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest
import uvicorn

from rpdstore.edit import NewDevice
from rpdstore.server import asgi
from rpdstore.store import open_store

CHROMIUM = Path("/usr/bin/chromium")
SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run"]

if not CHROMIUM.exists():
    if os.environ.get("RPDSTORE_TEST_BROWSER") == "1":
        raise RuntimeError(f"$RPDSTORE_TEST_BROWSER=1 but there is no {CHROMIUM}")
    pytest.skip(f"no {CHROMIUM} (apt-get install chromium)", allow_module_level=True)

sync_api = pytest.importorskip("playwright.sync_api")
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
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    config = uvicorn.Config(
        asgi(store, "127.0.0.1", port, "c" * 43), host="127.0.0.1", port=port, log_level="warning"
    )
    srv = uvicorn.Server(config)
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    for _ in range(200):
        if srv.started:
            break
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    thread.join(10)
    store.close()


def test_filter_the_history_by_robot_and_read_a_changeset(server: str) -> None:
    shots = Path(os.environ.get("RPDSTORE_TEST_ARTIFACTS", "test-artifacts"))
    shots.mkdir(parents=True, exist_ok=True)
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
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
        page.screenshot(path=str(shots / "history_filtered_by_robot.png"), full_page=True)
        links.nth(1).click()  # changeset 2: the GPS
        assert page.locator("h1").inner_text() == "Changeset 2"
        assert "[GPS]" in page.locator("pre.ini.added").inner_text()
        added = page.locator("table.rows tr.added")
        assert added.count() == 1 and "gps" in added.inner_text()
        green = added.locator("td").first.evaluate("e => getComputedStyle(e).backgroundColor")
        assert green == "rgb(236, 253, 243)"  # drawn as an added record
        page.screenshot(path=str(shots / "changeset_device_rows.png"), full_page=True)
        page.click("a[rel=next]")  # the next changeset of Guide: 4, not Scout's 3
        assert page.locator("h1").inner_text() == "Changeset 4"
        removed = page.locator("table.rows tr.removed")
        assert removed.count() == 1 and "front-left" in removed.inner_text()
        struck = removed.locator("td").first.evaluate("e => getComputedStyle(e).textDecorationLine")
        assert struck == "line-through"
        page.click("a[rel=prev]")
        assert page.url.endswith("/changesets/2?robot=Guide")
        browser.close()
