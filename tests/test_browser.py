"""The editor in a real browser: Playwright driving Debian's Chromium (/usr/bin/chromium).

The server is rpdstore's own app on uvicorn in a thread, over a SQLite file;
the tests check the store through a second store object, as another process
would.  Each test saves a full-page screenshot under ``$RPDSTORE_TEST_ARTIFACTS``
(default ``test-artifacts/``).  Without Chromium the tests skip, unless
``$RPDSTORE_TEST_BROWSER=1`` (CI sets it): then a missing browser fails.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from browserkit import SAMPLE, launch, require_chromium, serving_editor, shot

from rpdstore.store import Store, open_store

TOKEN = "b" * 43

require_chromium()


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "fleet.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
    return path


@pytest.fixture
def server(db: Path) -> Iterator[str]:
    with open_store(db) as store, serving_editor(store, TOKEN) as url:
        yield url


@pytest.fixture
def check(db: Path) -> Iterator[Store]:
    """The store as another process sees it."""
    with open_store(db) as s:
        yield s


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with launch() as b:
        yield b


@pytest.fixture
def shots(request: pytest.FixtureRequest) -> Path:
    return Path(shot(request.node.name))


def logged_in(browser: object, server: str) -> object:
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})  # type: ignore[attr-defined]
    page = ctx.new_page()
    page.goto(f"{server}/login")
    page.fill("input[name=token]", TOKEN)
    page.click("button[type=submit]")
    page.wait_for_url(f"{server}/?msg=logged+in")
    return page


def test_open_the_fleet(browser: object, server: str, check: Store, shots: Path) -> None:
    page = browser.new_page()  # type: ignore[attr-defined]
    page.goto(server + "/")
    rows = page.locator("#robots tr td:first-child a")
    assert rows.all_inner_texts() == check.robots()
    assert page.locator("#by-model").inner_text().count("PatrolBot") == 1
    page.fill("input[name=q]", "rhino")
    page.click("form.filter button")
    assert page.locator("#robots tr td:first-child a").all_inner_texts() == ["Porter"]
    page.click("text=Porter")
    assert page.locator("h1").inner_text().startswith("Porter")
    assert page.locator("#topview g.device").count() == len(check.all_logical_devices("Porter"))
    page.screenshot(path=str(shots), full_page=True)
    page.close()


def test_edit_a_parameter(browser: object, server: str, check: Store, shots: Path) -> None:
    page = logged_in(browser, server)
    page.goto(server + "/robots/Guide")  # type: ignore[attr-defined]
    row = page.locator("#params-form tr", has=page.locator('input[value="model"]'))  # type: ignore[attr-defined]
    row.locator("input.value").fill("PatrolBot-XL")
    page.click("#params-form button[value=preview]")  # type: ignore[attr-defined]
    diff = page.locator("#params-preview").inner_text()  # type: ignore[attr-defined]
    assert "-model = PatrolBot" in diff and "+model = PatrolBot-XL" in diff
    assert check.get_param("model", "Guide") == "PatrolBot"  # a preview saves nothing
    page.click("#params-form button[value=save]")  # type: ignore[attr-defined]
    assert "parameters saved" in page.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    assert check.get_param("model", "Guide") == "PatrolBot-XL"
    page.screenshot(path=str(shots), full_page=True)  # type: ignore[attr-defined]


def test_add_a_sensor_and_see_it_on_the_svg(
    browser: object, server: str, check: Store, shots: Path
) -> None:
    page = logged_in(browser, server)
    page.goto(server + "/robots/Scout")  # type: ignore[attr-defined]
    form = page.locator("#sensor-form")  # type: ignore[attr-defined]
    form.locator("input[name=type]").fill("camera")
    form.locator("input[name=x]").fill("0.25")
    form.locator("input[name=y]").fill("-0.1")
    form.locator("input[name=yaw]").fill("-30")
    form.locator("input[name=module]").fill("HAD_CAMERA")
    form.locator("textarea[name=config]").fill("[camera]\nfps = 15\n")
    live = page.locator("#topview g.preview")  # type: ignore[attr-defined]
    assert live.get_attribute("data-x") == "0.25"  # drawn while typing, by the script
    assert live.get_attribute("data-y") == "-0.1"
    assert live.locator("text").text_content() == "new camera"
    form.locator("button[value=save]").click()
    assert "sensor camera added" in page.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    new = check.all_logical_devices("Scout")[-1]
    assert (new.type, new.pose.x, new.pose.y, new.pose.yaw) == ("camera", 0.25, -0.1, -30.0)
    assert check.settings_for_module("HAD_CAMERA", "0", "Scout") == "[camera]\nfps = 15\n"
    drawn = page.locator(f'#topview g.device[data-id="{new.id}"]')  # type: ignore[attr-defined]
    assert drawn.get_attribute("data-type") == "camera"
    assert float(drawn.get_attribute("data-x")) == pytest.approx(0.25)
    page.screenshot(path=str(shots), full_page=True)  # type: ignore[attr-defined]


def test_the_second_editor_of_a_module_gets_the_conflict_banner(
    browser: object, server: str, check: Store, shots: Path
) -> None:
    first, second = logged_in(browser, server), logged_in(browser, server)
    form = "#settings-HAD_GPS-0"
    for page in (first, second):
        page.goto(server + "/robots/Guide")  # type: ignore[attr-defined]
        page.locator(f"{form} details.raw summary").click()  # type: ignore[attr-defined]
    before = check.settings_for_module("HAD_GPS", "0", "Guide")
    first.locator(f"{form} textarea").fill(before + "\nfirst = 1\n")  # type: ignore[attr-defined]
    first.locator(f"{form} button[value=save]").click()  # type: ignore[attr-defined]
    assert "saved" in first.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    second.locator(f"{form} textarea").fill(before + "\nsecond = 2\n")  # type: ignore[attr-defined]
    second.locator(f"{form} button[value=save]").click()  # type: ignore[attr-defined]
    banner = second.locator("#conflict")  # type: ignore[attr-defined]
    assert "Somebody else saved Guide" in banner.inner_text()
    assert "+first = 1" in re.sub(r"\s+", " ", banner.inner_text()).replace("+ ", "+")
    mine = second.locator(f"{form} textarea").input_value()  # type: ignore[attr-defined]
    assert mine.endswith("second = 2\n")  # nothing typed is lost
    assert check.settings_for_module("HAD_GPS", "0", "Guide").endswith("first = 1\n")
    second.screenshot(path=str(shots), full_page=True)  # type: ignore[attr-defined]


class _Evil(BaseHTTPRequestHandler):
    target = ""

    def do_GET(self) -> None:
        body = (
            f'<form id="f" method="post" action="{self.target}/robots/Guide/params">'
            '<input name="name0" value="model"><input name="value0" value="pwned">'
            '<input name="rev" value="1"><input name="action" value="save">'
            '<input name="csrf" value="guess"></form>'
            "<script>document.getElementById('f').submit()</script>"
        ).encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:
        pass


def test_a_cross_origin_form_post_is_refused(
    browser: object, server: str, check: Store, shots: Path
) -> None:
    page = logged_in(browser, server)  # the victim is logged in
    _Evil.target = server
    evil = ThreadingHTTPServer(("127.0.0.1", 0), _Evil)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        before = check.revision()
        with page.expect_response(f"{server}/robots/Guide/params") as caught:  # type: ignore[attr-defined]
            page.goto(f"http://127.0.0.1:{evil.server_address[1]}/")  # type: ignore[attr-defined]
        assert caught.value.status == 403
        page.wait_for_load_state()  # type: ignore[attr-defined]
        assert "refused" in page.locator(".banner.error").inner_text()  # type: ignore[attr-defined]
        assert check.revision() == before and check.get_param("model", "Guide") == "PatrolBot"
        page.screenshot(path=str(shots), full_page=True)  # type: ignore[attr-defined]
    finally:
        evil.shutdown()


def test_a_typed_field_keeps_crlf_and_a_leading_blank_line(
    browser: object, server: str, check: Store, shots: Path
) -> None:
    """Browsers send form line breaks as CRLF and drop a textarea's first newline:
    neither may change a stored text beyond the field edited."""
    check.set_settings("HAD_IMU", "0", "\r\n[imu]\r\nrate = 100\r\n", robots=["Scout"])
    page = logged_in(browser, server)
    page.goto(server + "/robots/Scout")  # type: ignore[attr-defined]
    form = page.locator("#settings-HAD_IMU-0")  # type: ignore[attr-defined]
    form.locator("input[type=number]").fill("200")
    form.locator("button[value=save]").click()
    assert "saved" in page.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    assert check.settings_for_module("HAD_IMU", "0", "Scout") == "\r\n[imu]\r\nrate = 200\r\n"
    page.screenshot(path=str(shots), full_page=True)  # type: ignore[attr-defined]
