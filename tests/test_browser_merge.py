"""Two people editing one robot in two real browsers (issue 14, part 5): a save to
another table goes through, a save to the same table merges, and only the field
both changed is asked.  Playwright on Debian's Chromium, one server and one
browser for the module; screenshots under ``$RPDSTORE_TEST_ARTIFACTS``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from browserkit import SAMPLE, launch, require_chromium, serving_editor, shot

from rpdstore.store import Store, open_store

pytestmark = pytest.mark.browser

TOKEN = "g" * 43

require_chromium()


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("merge") / "fleet.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
    return path


@pytest.fixture(scope="module")
def server(db: Path) -> Iterator[str]:
    with open_store(db) as store, serving_editor(store, TOKEN) as url:
        yield url


@pytest.fixture
def check(db: Path) -> Iterator[Store]:
    """The store as another process sees it."""
    with open_store(db) as s:
        yield s


@pytest.fixture(scope="module")
def two(server: str) -> Iterator[tuple[object, object]]:
    """Ann's and Bob's pages: two browser contexts (two sessions), both logged in."""
    with launch() as browser:
        pages = []
        for _who in ("ann", "bob"):
            page = browser.new_context(viewport={"width": 1280, "height": 900}).new_page()
            page.goto(f"{server}/login")
            page.fill("input[name=token]", TOKEN)
            page.click("button[type=submit]")
            page.wait_for_url(f"{server}/?msg=logged+in")
            pages.append(page)
        yield pages[0], pages[1]


@pytest.fixture
def shots(request: pytest.FixtureRequest) -> Path:
    return Path(shot(request.node.name))


def field(page: object, form: str, key: str) -> object:
    """The typed field of ``key`` in a settings form."""
    target = page.locator(f"{form} label", has_text=key).first.get_attribute("for")  # type: ignore[attr-defined]
    return page.locator(f"#{target}")  # type: ignore[attr-defined]


def test_a_save_to_another_table_meanwhile_goes_through(
    two: tuple[object, object], server: str, check: Store, shots: Path
) -> None:
    ann, bob = two
    for page in two:
        page.goto(server + "/robots/Guide")  # type: ignore[attr-defined]
    field(bob, "#settings-HAD_SONAR-1", "max_range").fill("5.5")  # type: ignore[attr-defined]
    bob.locator("#settings-HAD_SONAR-1 button[value=save]").click()  # type: ignore[attr-defined]
    assert "HAD_SONAR:1 saved" in bob.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    field(ann, "#settings-HAD_GPS-0", "baud_rate").fill("9600")  # type: ignore[attr-defined]
    ann.locator("#settings-HAD_GPS-0 button[value=save]").click()  # type: ignore[attr-defined]
    assert "HAD_GPS:0 saved" in ann.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    assert ann.locator("#conflict").count() == 0  # type: ignore[attr-defined]
    assert "baud_rate = 9600" in check.settings_for_module("HAD_GPS", "0", "Guide")
    assert "max_range = 5.5" in check.settings_for_module("HAD_SONAR", "1", "Guide")
    ann.screenshot(path=str(shots), full_page=True)  # type: ignore[attr-defined]


def test_a_save_to_the_same_table_merges_and_asks_only_the_clash(
    two: tuple[object, object], server: str, check: Store, shots: Path
) -> None:
    ann, bob = two
    form = "#settings-HAD_GPS-0"
    for page in two:
        page.goto(server + "/robots/Porter")  # type: ignore[attr-defined]
    field(bob, form, "baud_rate").fill("19200")  # type: ignore[attr-defined]
    bob.locator(f"{form} button[value=save]").click()  # type: ignore[attr-defined]
    assert "saved" in bob.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    field(ann, form, "baud_rate").fill("38400")  # type: ignore[attr-defined]
    field(ann, form, "COM_port").fill("COM5")  # type: ignore[attr-defined]
    ann.locator(f"{form} button[value=save]").click()  # type: ignore[attr-defined]
    banner = ann.locator("#conflict").inner_text()  # type: ignore[attr-defined]
    assert "your change to [gps] COM_port merged in" in banner
    rows = ann.locator(f"{form} .merge-choices tr[data-field]")  # type: ignore[attr-defined]
    assert rows.count() == 1 and rows.first.get_attribute("data-field") == "[gps] baud_rate"
    assert field(ann, form, "COM_port").input_value() == "COM5"  # type: ignore[attr-defined]
    ann.screenshot(path=str(shots), full_page=True)  # type: ignore[attr-defined]
    stored = check.settings_for_module("HAD_GPS", "0", "Porter")
    # Saving without a choice: the browser asks for one (the radios are required).
    ann.locator(f"{form} button[value=save]").click()  # type: ignore[attr-defined]
    assert ann.locator("#conflict").count() == 1  # type: ignore[attr-defined]
    assert check.settings_for_module("HAD_GPS", "0", "Porter") == stored
    ann.locator(f"{form} input[name=pick0][value=mine]").check()  # type: ignore[attr-defined]
    ann.locator(f"{form} button[value=save]").click()  # type: ignore[attr-defined]
    assert "HAD_GPS:0 saved" in ann.locator(".banner.ok").inner_text()  # type: ignore[attr-defined]
    assert check.settings_for_module("HAD_GPS", "0", "Porter") == (
        "[gps]\nCOM_port = COM5\nbaud_rate = 38400"
    )
    ann.screenshot(path=str(shots).replace(".png", "-saved.png"), full_page=True)  # type: ignore[attr-defined]
