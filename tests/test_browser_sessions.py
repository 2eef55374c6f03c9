"""The editor's sessions in a real browser (Playwright on Debian's Chromium): a name on a
change shows in history, an edit survives a server restart, and a save whose session
ended is kept by the login page and sent again after it.  Screenshots under
``$RPDSTORE_TEST_ARTIFACTS`` (default ``test-artifacts/``); skipped without Chromium
unless ``$RPDSTORE_TEST_BROWSER=1``."""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from browserkit import SAMPLE, free_port, launch, require_chromium, serving, shot
from fastapi import FastAPI

from rpdstore.server import create_app
from rpdstore.server.sessions import IDLE
from rpdstore.store import Store, open_store

TOKEN = "w" * 43

require_chromium()


class Server:
    """The editor on uvicorn in a thread, over one SQLite file; :meth:`restart` stops it
    and starts a new app (new store object, new sessions) on the same port and token."""

    def __init__(self, db: Path) -> None:
        self.db = db
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self._start()

    def _start(self) -> None:
        self._running = contextlib.ExitStack()
        self.store = self._running.enter_context(open_store(self.db))
        self.app: FastAPI = create_app(self.store, TOKEN)
        self._running.enter_context(serving(self.app, self.port))

    def stop(self) -> None:
        self._running.close()

    def restart(self) -> None:
        self.stop()
        self._start()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    db = tmp_path_factory.mktemp("sessions") / "fleet.sqlite"
    with open_store(db) as s:
        s.import_file(SAMPLE)
    srv = Server(db)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def check(server: Server) -> Iterator[Store]:
    """The store as another process sees it."""
    with open_store(server.db) as s:
        yield s


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with launch() as b:
        yield b


@pytest.fixture
def shots(request: pytest.FixtureRequest) -> Path:
    return Path(shot(request.node.name))


def logged_in(browser: Any, server: Server, name: str) -> Any:
    page = browser.new_context(viewport={"width": 1280, "height": 900}).new_page()
    page.goto(f"{server.url}/login")
    page.fill("input[name=name]", name)
    page.fill("input[name=token]", TOKEN)
    page.click("button[type=submit]")
    page.wait_for_url(f"{server.url}/?msg=logged+in")
    return page


def test_a_name_given_at_login_shows_on_the_change_in_history(
    browser: Any, server: Server, check: Store, shots: Path
) -> None:
    page = logged_in(browser, server, "Ana Ruiz")
    assert page.locator("header .who").inner_text() == "Ana Ruiz"
    page.goto(server.url + "/robots/Porter")
    row = page.locator("#params-form tr", has=page.locator('input[value="model"]'))
    row.locator("input.value").fill("Rhino-2")
    page.locator("#params-form input[name=message]").fill("new base for the trial")
    page.click("#params-form button[value=save]")
    assert page.locator(".banner.ok").inner_text().startswith("parameters saved")
    last = page.locator("#history tr").nth(1).locator("td")
    assert last.nth(2).inner_text() == "Ana Ruiz"
    assert last.nth(3).inner_text() == "new base for the trial"
    assert (check.history("Porter")[0].actor, check.get_param("model", "Porter")) == (
        "Ana Ruiz",
        "Rhino-2",
    )
    page.screenshot(path=str(shots), full_page=True)
    page.context.close()


def test_an_edit_survives_a_server_restart(
    browser: Any, server: Server, check: Store, shots: Path
) -> None:
    page = logged_in(browser, server, "Bo")
    page.goto(server.url + "/robots/Scout")
    row = page.locator("#params-form tr", has=page.locator('input[value="model"]'))
    row.locator("input.value").fill("typed before the restart")
    server.restart()  # the new process knows no session in memory: none is needed
    page.click("#params-form button[value=save]")
    assert page.locator(".banner.ok").inner_text().startswith("parameters saved")
    assert check.get_param("model", "Scout") == "typed before the restart"
    assert check.history("Scout")[0].actor == "Bo"
    page.screenshot(path=str(shots), full_page=True)
    page.context.close()


def test_a_save_after_the_session_ended_is_sent_again_after_login(
    browser: Any, server: Server, check: Store, shots: Path
) -> None:
    page = logged_in(browser, server, "Cy")
    page.goto(server.url + "/robots/Guide")
    form = page.locator("#settings-HAD_GPS-0")
    form.locator("details.raw summary").click()
    before = check.settings_for_module("HAD_GPS", "0", "Guide")
    form.locator("textarea").fill(before + "\nkept = 'yes' & <no>\n")
    form.locator("input[name=message]").fill("after lunch")
    sessions = server.app.state.auth.sessions
    sessions.clock = lambda: time.time() + IDLE + 1  # a long lunch
    try:
        form.locator("button[value=save]").click()
        page.wait_for_selector("form.login")
        assert "your session has ended" in page.locator(".banner.error").inner_text()
        assert page.locator("input[name=login_name]").input_value() == "Cy"
        page.screenshot(path=str(shots), full_page=True)
        sessions.clock = time.time
        page.fill("input[name=login_token]", TOKEN)
        page.click("form.login button[type=submit]")
        assert page.locator(".banner.ok").inner_text().startswith("HAD_GPS:0 saved")
    finally:
        sessions.clock = time.time
    assert re.sub(r"\r\n", "\n", check.settings_for_module("HAD_GPS", "0", "Guide")) == (
        before + "\nkept = 'yes' & <no>\n"
    )
    assert (check.history("Guide")[0].actor, check.history("Guide")[0].message) == (
        "Cy",
        "after lunch",
    )
    assert page.url == f"{server.url}/robots/Guide?msg=HAD_GPS%3A0+saved&cs={check.history()[0].id}"
    page.context.close()
