"""The editor on a phone-sized screen, in dark mode and from the keyboard: Playwright
driving Debian's Chromium, one server and one browser for the module (see
test_browser.py for the set-up and ``$RPDSTORE_TEST_BROWSER``).  Screenshots go to
``$RPDSTORE_TEST_ARTIFACTS`` (default ``test-artifacts/``)."""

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

from rpdstore.server import asgi
from rpdstore.store import Store, open_store

CHROMIUM = Path("/usr/bin/chromium")
SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
TOKEN = "p" * 43
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
#: A robot whose every name and value is longer than a phone is wide, with no space to break at.
LONG = "Warehouse-North-Forklift-" + "X" * 60
PHONE = {"width": 390, "height": 844}

if not CHROMIUM.exists():
    if os.environ.get("RPDSTORE_TEST_BROWSER") == "1":
        raise RuntimeError(f"$RPDSTORE_TEST_BROWSER=1 but there is no {CHROMIUM}")
    pytest.skip(f"no {CHROMIUM} (apt-get install chromium)", allow_module_level=True)

sync_api = pytest.importorskip("playwright.sync_api")


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("layout") / "fleet.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
        s.copy_robot("Guide", LONG)
        s.set_param("robot_description", "a-description-" + "d" * 300, robots=[LONG])
        s.set_settings(
            "HAD_" + "MODULE_NAME_" * 6,
            "0",
            "[section_" + "s" * 80 + "]\nkey_" + "k" * 80 + " = " + "v" * 300 + "\n",
            robots=[LONG],
        )
    return path


@pytest.fixture(scope="module")
def server(db: Path) -> Iterator[str]:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = int(sock.getsockname()[1])
    store = open_store(db)
    app = asgi(store, "127.0.0.1", port, TOKEN)
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    for _ in range(250):
        if srv.started:
            break
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    thread.join(10)
    store.close()


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture
def check(db: Path) -> Iterator[Store]:
    """The store as another process sees it."""
    with open_store(db) as s:
        yield s


def shot(request: pytest.FixtureRequest, page: object, what: str = "", full: bool = True) -> None:
    root = Path(os.environ.get("RPDSTORE_TEST_ARTIFACTS", "test-artifacts"))
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{request.node.name}{what}.png"
    page.screenshot(path=str(path), full_page=full)  # type: ignore[attr-defined]


def session(browser: object, server: str, **context: object) -> object:
    """A logged-in page in a new browser context (``viewport``, ``color_scheme``...)."""
    ctx = browser.new_context(**context)  # type: ignore[attr-defined]
    page = ctx.new_page()
    page.goto(f"{server}/login?token={TOKEN}&name=Layout+Tester")
    return page


def page_width(page: object) -> int:
    return int(page.evaluate("document.documentElement.scrollWidth"))  # type: ignore[attr-defined]


def robot_url(server: str, name: str) -> str:
    return f"{server}/robots/{name}"


def test_the_pages_fit_a_390_px_phone(
    browser: object, server: str, check: Store, request: pytest.FixtureRequest
) -> None:
    page = session(browser, server, viewport=PHONE)
    page.goto(robot_url(server, LONG))  # type: ignore[attr-defined]
    assert page.locator("h1").inner_text().startswith(LONG)  # type: ignore[attr-defined]
    assert page_width(page) <= 390
    # the wide parts scroll inside themselves, and the top view shrinks to the screen
    svg = page.locator("#topview").bounding_box()  # type: ignore[attr-defined]
    assert svg["x"] >= 0 and svg["x"] + svg["width"] <= 390
    for part in ("#devices", "#params-form input.value", "#settings textarea", "#history"):
        box = page.locator(part).first.bounding_box()  # type: ignore[attr-defined]
        assert box["x"] >= 0 and box["x"] + box["width"] <= 390, part
    shot(request, page, "-robot")
    cs = check.history(LONG)[0].id
    for url in ("/", f"/changesets/{cs}", "/login", "/robots/Nobody"):
        page.goto(server + url)  # type: ignore[attr-defined]
        assert page_width(page) <= 390, url
    page.goto(server + "/")  # type: ignore[attr-defined]
    shot(request, page, "-fleet")
    page.context.close()  # type: ignore[attr-defined]


def test_dark_mode_follows_the_system(
    browser: object, server: str, request: pytest.FixtureRequest
) -> None:
    ctx = browser.new_context(color_scheme="dark")  # type: ignore[attr-defined]
    page = ctx.new_page()
    page.goto(robot_url(server, "Guide"))

    def colours() -> list[str]:
        return list(
            page.evaluate(
                """() => [document.body, document.querySelector('.card'),
                          document.querySelector('#topview > rect'),
                          document.querySelector('#topview text')].map(e => {
                    const s = getComputedStyle(e);
                    return e instanceof SVGElement ? s.fill : s.backgroundColor + ' ' + s.color;
                })"""
            )
        )

    dark = colours()
    shot(request, page, full=False)
    page.emulate_media(color_scheme="light")
    light = colours()
    for part, a, b in zip(("page", "card", "top view", "label"), light, dark, strict=True):
        assert a != b, f"the {part} looks the same in dark mode ({a})"
    assert dark[0] == "rgb(18, 22, 28) rgb(228, 231, 236)"  # dark background, light text
    ctx.close()


def test_ctrl_s_saves_the_form_being_edited(
    browser: object, server: str, check: Store, request: pytest.FixtureRequest
) -> None:
    page = session(browser, server)
    page.goto(robot_url(server, "Scout2"))  # type: ignore[attr-defined]
    row = page.locator("#params-form tr", has=page.locator('input[value="model"]'))  # type: ignore[attr-defined]
    row.locator("input.value").fill("PatrolBot-S")
    with page.expect_navigation():  # type: ignore[attr-defined]
        page.keyboard.press("Control+s")  # type: ignore[attr-defined]
    assert "parameters saved" in page.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    assert check.get_param("model", "Scout2") == "PatrolBot-S"
    # a form without a save button (rename, copy, remove) is never a keystroke away
    pressed = page.locator("#manage input[name=name]").evaluate(  # type: ignore[attr-defined]
        """el => { const e = new KeyboardEvent("keydown", {key: "s", ctrlKey: true,
                       bubbles: true, cancelable: true});
                   el.dispatchEvent(e); return e.defaultPrevented; }"""
    )
    assert pressed is False
    # Ctrl+Enter in a settings field saves that settings table
    form = page.locator("#settings-HAD_GPS-0")  # type: ignore[attr-defined]
    form.locator("details.raw summary").click()
    text = form.locator("textarea").input_value()
    form.locator("textarea").fill(text + "added_by_keyboard = 1\n")
    with page.expect_navigation():  # type: ignore[attr-defined]
        page.keyboard.press("Control+Enter")  # type: ignore[attr-defined]
    assert "HAD_GPS:0 saved" in page.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    assert check.settings_for_module("HAD_GPS", "0", "Scout2").endswith("added_by_keyboard = 1\n")
    shot(request, page, full=False)
    page.context.close()  # type: ignore[attr-defined]


def test_an_error_is_shown_next_to_its_field_and_focused(
    browser: object, server: str, check: Store, request: pytest.FixtureRequest
) -> None:
    page = session(browser, server, viewport=PHONE)
    page.goto(robot_url(server, "Porter"))  # type: ignore[attr-defined]
    before = len(check.all_logical_devices("Porter"))
    form = page.locator("#sensor-form")  # type: ignore[attr-defined]
    form.locator("input[name=type]").fill("camera")
    form.locator("input[name=id]").fill("front")
    with page.expect_navigation():  # type: ignore[attr-defined]
        form.locator("input[name=id]").press("Control+Enter")
    assert page.evaluate("document.activeElement.id") == "sensor-id"  # type: ignore[attr-defined]
    field = page.locator("#sensor-id")  # type: ignore[attr-defined]
    assert field.get_attribute("aria-invalid") == "true"
    assert field.input_value() == "front"  # kept as typed
    note = page.locator("#sensor-id-error")  # type: ignore[attr-defined]
    assert note.inner_text() == "id 'front' is not a device id" and note.is_visible()
    gap = page.evaluate(  # type: ignore[attr-defined]
        "[...['#sensor-id', '#sensor-id-error']].map(q => document.querySelector(q)"
        ".getBoundingClientRect()).reduce((f, n) => n.top - f.bottom)"
    )
    assert 0 <= gap < 20  # right under the field
    page.locator("#sensor-form input[name=type]").focus()  # type: ignore[attr-defined]
    page.locator("#error a[href='#sensor-id']").click()  # type: ignore[attr-defined]
    assert page.evaluate("document.activeElement.id") == "sensor-id"  # type: ignore[attr-defined]
    assert len(check.all_logical_devices("Porter")) == before
    assert page_width(page) <= 390
    shot(request, page, full=False)  # the screen as it opens: on the field, its error under it
    page.context.close()  # type: ignore[attr-defined]
