"""The editor on a phone-sized screen, in dark mode and from the keyboard: Playwright
driving Debian's Chromium, one server and one browser for the module (see
test_browser.py for the set-up and ``$RPDSTORE_TEST_BROWSER``).  Screenshots go to
``$RPDSTORE_TEST_ARTIFACTS`` (default ``test-artifacts/``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from browserkit import SAMPLE, artifacts, launch, require_chromium, serving_editor
from fleet_sample import grow

from rpdstore.store import Store, open_store

TOKEN = "p" * 43
#: A robot whose every name and value is longer than a phone is wide, with no space to break at.
LONG = "Warehouse-North-Forklift-" + "X" * 60
PHONE = {"width": 390, "height": 844}
MODEL = "Model-" + "M" * 80

require_chromium()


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
        s.set_param("model", MODEL, robots=[LONG])
        grow(s, 260, prefix=LONG[:-5])  # three pages, their names as long
    return path


@pytest.fixture(scope="module")
def server(db: Path) -> Iterator[str]:
    with open_store(db) as store, serving_editor(store, TOKEN) as url:
        yield url


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    with launch() as b:
        yield b


@pytest.fixture
def check(db: Path) -> Iterator[Store]:
    """The store as another process sees it."""
    with open_store(db) as s:
        yield s


def shot(request: pytest.FixtureRequest, page: object, what: str = "", full: bool = True) -> None:
    path = artifacts() / f"{request.node.name}{what}.png"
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


def fits(page: object, what: str) -> None:
    """No horizontal page overflow: the page is no wider than the phone."""
    wide = page.evaluate(  # type: ignore[attr-defined]
        """() => [...document.querySelectorAll('main *')].filter(e => {
               const r = e.getBoundingClientRect();
               return r.width && r.right > 391 && !e.closest('table, pre, .topview-frame');
           }).map(e => e.tagName + '.' + e.className).slice(0, 5)"""
    )
    assert not wide, f"{what}: {wide} wider than the screen"
    assert page_width(page) <= 390, what


def test_the_fleet_confirm_and_merge_pages_fit_a_390_px_phone(
    browser: object, server: str, check: Store, request: pytest.FixtureRequest
) -> None:
    page = session(browser, server, viewport=PHONE)
    page.goto(f"{server}/?page=2")  # type: ignore[attr-defined]
    fits(page, "fleet")
    # long names and models wrap in their cells: the table fits, nothing to scroll
    name = page.locator("#robots tbody td a").first  # type: ignore[attr-defined]
    assert name.inner_text().startswith(LONG[:-5])
    # long names wrap in their cells (the table may scroll inside itself, the page not)
    box = name.bounding_box()
    assert box["width"] < 250 and box["height"] > 30, "the long name does not wrap"
    lines = page.evaluate(  # type: ignore[attr-defined]
        """() => [...document.querySelectorAll('#robots tbody td:nth-child(2)')]
               .filter(td => td.textContent.trim() === 'PatrolBot').map(td => {
                   const r = document.createRange(); r.selectNodeContents(td);
                   return r.getClientRects().length; })"""
    )
    assert lines and set(lines) == {1}, "a usual model is broken in two"
    ends = "as => as.map(a => a.getBoundingClientRect().right)"
    links = page.locator("#pages a").evaluate_all(ends)  # type: ignore[attr-defined]
    assert links and max(links) <= 390
    shot(request, page, "-fleet")
    page.goto(f"{server}/?model={MODEL}")  # type: ignore[attr-defined]
    chip = page.locator("#matched .chip").bounding_box()  # type: ignore[attr-defined]
    assert chip["x"] + chip["width"] <= 390
    fits(page, "fleet by a long model")
    cs = check.history(LONG)[0].id
    for url, what in (
        (f"/robots/{LONG}/remove", "-remove"),
        (f"/changesets/{cs}/revert", "-revert"),
    ):
        page.goto(server + url)  # type: ignore[attr-defined]
        assert page.locator("#confirm button.danger").is_visible()  # type: ignore[attr-defined]
        fits(page, url)
        shot(request, page, what)
    # a merged conflict: the table saved meanwhile by someone else
    form = "#settings-HAD_GPS-0"
    page.goto(robot_url(server, "Guide"))  # type: ignore[attr-defined]
    page.locator(f"{form} details.raw summary").click()  # type: ignore[attr-defined]
    text = page.locator(f"{form} textarea").input_value()  # type: ignore[attr-defined]
    check.set_settings(
        "HAD_GPS", "0", text.replace("baud_rate = 4800", "baud_rate = 1"), robots=["Guide"]
    )
    page.locator(f"{form} textarea").fill(text.replace("baud_rate = 4800", "baud_rate = 2"))  # type: ignore[attr-defined]
    page.locator(f"{form} button[value=save]").click()  # type: ignore[attr-defined]
    assert page.locator(f"{form} .merge-choices").count() == 1  # type: ignore[attr-defined]
    fits(page, "merged conflict")
    shot(request, page, "-merge")
    page.context.close()  # type: ignore[attr-defined]


def param(check: Store) -> str | None:
    """Scout2's parameter by_keyboard, None without it."""
    return next(
        (p.value for p in check.robot_view("Scout2").params if p.name == "by_keyboard"), None
    )


def test_keyboard_on_the_bulk_edit_and_the_confirm_pages(
    browser: object, server: str, check: Store, request: pytest.FixtureRequest
) -> None:
    page = session(browser, server)
    page.goto(f"{server}/?q=Scout2")  # type: ignore[attr-defined]
    form = page.locator("#bulk form")  # type: ignore[attr-defined]
    form.locator("input[name=name]").fill("by_keyboard")
    form.locator("input[name=value]").fill("7")
    with page.expect_navigation():  # type: ignore[attr-defined]
        form.locator("input[name=value]").press("Control+Enter")  # the preview: nothing saved
    assert page.locator("h1").inner_text() == "Bulk edit: preview"  # type: ignore[attr-defined]
    assert param(check) is None
    # the preview's focus order: the message, the save, cancel; Ctrl+S saves
    page.locator("#confirm input[name=message]").focus()  # type: ignore[attr-defined]
    order = []
    for _ in range(2):
        page.keyboard.press("Tab")  # type: ignore[attr-defined]
        order.append(page.evaluate("document.activeElement.textContent.trim()"))  # type: ignore[attr-defined]
    assert order == ["Save: change 1 robot", "cancel"]
    page.locator("#confirm input[name=message]").fill("set by keyboard")  # type: ignore[attr-defined]
    with page.expect_navigation():  # type: ignore[attr-defined]
        page.keyboard.press("Control+s")  # type: ignore[attr-defined]
    assert "bulk edit: 1 robot changed" in page.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    assert param(check) == "7"
    # a removal's confirm page is never confirmed from the keyboard shortcut
    pressed = (
        "el => { const e = new KeyboardEvent('keydown', {key: KEY, ctrlKey: true,"
        " bubbles: true, cancelable: true}); el.dispatchEvent(e); return e.defaultPrevented; }"
    )
    page.goto(f"{server}/robots/Scout2/remove")  # type: ignore[attr-defined]
    why = page.locator("#confirm input[name=message]")  # type: ignore[attr-defined]
    why.fill("not by a keystroke")
    for key in ("s", "Enter"):
        assert why.evaluate(pressed.replace("KEY", repr(key))) is False
    page.keyboard.press("Control+s")  # type: ignore[attr-defined]
    page.keyboard.press("Control+Enter")  # type: ignore[attr-defined]
    page.wait_for_timeout(150)  # type: ignore[attr-defined]
    assert page.url.endswith("/robots/Scout2/remove")  # type: ignore[attr-defined]
    assert "Scout2" in check.robots()
    assert page.locator("#confirm button").get_attribute("aria-keyshortcuts") is None  # type: ignore[attr-defined]
    order = []
    for _ in range(2):
        page.keyboard.press("Tab")  # type: ignore[attr-defined]
        order.append(page.evaluate("document.activeElement.textContent.trim()"))  # type: ignore[attr-defined]
    assert order == ["Remove robot Scout2", "Cancel"]
    # a bulk removal's preview is not either
    page.goto(f"{server}/?q=Scout2")  # type: ignore[attr-defined]
    form.locator("select[name=op]").select_option("unset_param")
    form.locator("input[name=name]").fill("by_keyboard")
    form.locator("button.primary").click()
    why = page.locator("#confirm input[name=message]")  # type: ignore[attr-defined]
    assert why.evaluate(pressed.replace("KEY", "'s'")) is False
    assert param(check) == "7"
    page.context.close()  # type: ignore[attr-defined]


def test_the_fleet_and_login_errors_sit_next_to_their_field(
    browser: object, server: str, request: pytest.FixtureRequest
) -> None:
    page = session(browser, server, viewport=PHONE)
    form = page.locator("form[action='/robots']")  # type: ignore[attr-defined]
    form.locator("input[name=name]").fill("Guide")
    with page.expect_navigation():  # type: ignore[attr-defined]
        form.locator("input[name=name]").press("Control+Enter")
    assert page.evaluate("document.activeElement.id") == "add-name"  # type: ignore[attr-defined]
    note = page.locator("#add-name-error")  # type: ignore[attr-defined]
    assert note.inner_text() == "robot 'Guide' is already in the store" and note.is_visible()
    gap = page.evaluate(  # type: ignore[attr-defined]
        "[...['#add-name', '#add-name-error']].map(q => document.querySelector(q)"
        ".getBoundingClientRect()).reduce((f, n) => n.top - f.bottom)"
    )
    assert 0 <= gap < 20
    fits(page, "fleet with an error")
    shot(request, page, "-fleet", full=False)
    page.context.close()  # type: ignore[attr-defined]
    ctx = browser.new_context(viewport=PHONE)  # type: ignore[attr-defined]
    page = ctx.new_page()
    page.goto(f"{server}/login")
    page.locator("input[name=name]").fill("Ann")
    page.locator("input[name=token]").fill("not the token")
    with page.expect_navigation():
        page.locator("input[name=token]").press("Enter")
    assert page.evaluate("document.activeElement.id") == "login-token"
    assert page.locator("#login-token-error").inner_text() == "wrong token"
    assert page.locator("input[name=name]").input_value() == "Ann"
    fits(page, "login with an error")
    shot(request, page, "-login", full=False)
    ctx.close()
