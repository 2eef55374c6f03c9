"""Profiles in a real browser (Playwright on Debian's Chromium, as tests/test_browser_history.py):
the nav's Profiles page lists a profile with its robot count, the profile's page shows
what it holds and who inherits it, a robot's page shows the layer of each value (its own
override marked as such), and "reset to profile" goes through its confirm page to one
changeset after which the robot reads the profile's value.

One server and one browser for the module; the store is checked through a second store
object, as another process would.  Screenshots go to ``$RPDSTORE_TEST_ARTIFACTS``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from browserkit import SAMPLE, logged_in_page, require_chromium, serving_editor, shot

from rpdstore.store import Store, open_store

if TYPE_CHECKING:
    from playwright.sync_api import Locator, Page

TOKEN = "p" * 43
BOT = "model/PatrolBot"
#: How the page draws an inherited row (--muted) and an own one (bold name).
MUTED = "rgb(93, 103, 121)"
BOLD = "600"

require_chromium()
pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The device sample; Scout and Scout2 inherit model/PatrolBot: parameters fleet and
    vendor, Scout2's GPS table, then a key on it (a profile edit reaching both).  Scout's
    GPS differs in baud_rate (that key stays its own); its own fleet overrides the
    profile's."""
    path = tmp_path_factory.mktemp("profiles") / "fleet.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
        s.create_profile(BOT)
        s.profile_set_param(BOT, "fleet", "north")
        s.profile_set_param(BOT, "vendor", "acme")
        s.profile_set_settings(BOT, "HAD_GPS", "0", s.settings_for_module("HAD_GPS", "0", "Scout2"))
        for r in ("Scout", "Scout2"):
            s.set_robot_profiles(r, [BOT])
        s.profile_set_key(BOT, "HAD_GPS", "0", "COM_port", "COM3", section="gps")
        s.set_param("fleet", "south", robots=["Scout"])
    return path


@pytest.fixture(scope="module")
def server(db: Path) -> Iterator[str]:
    with open_store(db) as store, serving_editor(store, TOKEN) as url:
        yield url


@pytest.fixture(scope="module")
def check(db: Path) -> Iterator[Store]:
    with open_store(db) as s:
        yield s


@pytest.fixture(scope="module")
def page(server: str) -> Iterator[Page]:
    """One logged-in page for the module (a reset needs a session)."""
    with logged_in_page(server, TOKEN) as tab:
        yield tab


def style(cell: Locator, prop: str) -> str:
    return str(cell.evaluate(f"e => getComputedStyle(e).{prop}"))


def layer_row(p: Page, table: str, first: str) -> Locator:
    """The row of ``table`` (param-layers, table-layers) whose first cell is ``first``."""
    rows = p.locator(f"table#{table} tr").filter(has=p.locator("td:first-child", has_text=first))
    assert rows.count() == 1, (table, first)
    return rows.first


def test_from_the_profiles_page_to_a_robot_inheriting_the_profile(page: Page) -> None:
    p = page
    p.click("header nav >> text=Profiles")
    assert p.locator("h1").inner_text() == "Profiles"
    row = p.locator("table#profiles tr").filter(has=p.locator(f"a:text-is('{BOT}')"))
    # name, robots, parameters, tables, keys
    assert row.locator("td").all_inner_texts() == [BOT, "2", "2", "1", "1"]
    p.screenshot(path=shot("profiles_list"), full_page=True)
    row.locator("a").click()
    assert p.locator("h1").inner_text() == f"Profile {BOT}"
    assert p.locator("#profile-robots li").all_inner_texts() == ["Scout", "Scout2"]
    params = p.locator("#profile-params tr").all_inner_texts()
    assert params[1:] == ["fleet\tnorth", "vendor\tacme"]
    assert p.locator("#profile-settings h3").first.inner_text() == "HAD_GPS:0"
    assert "baud_rate = 9600" in p.locator("#profile-settings pre.config").inner_text()
    keys = p.locator("#profile-keys tr").all_inner_texts()
    assert keys[1:] == ["HAD_GPS:0\tgps\tCOM_port\tCOM3"]
    p.screenshot(path=shot("profile_page"), full_page=True)
    p.click("#profile-robots a:text-is('Scout2')")  # a robot that overrides nothing
    assert p.locator("#robot-profiles").inner_text().startswith(f"Scout2 inherits {BOT}")
    for name in ("fleet", "vendor"):
        r = layer_row(p, "param-layers", name)
        assert r.get_attribute("class") == "inherited"
        assert r.locator("td").nth(2).inner_text() == BOT
        assert style(r.locator("td").first, "color") == MUTED
        assert r.locator("a.override").count() == 1 and r.locator("a.reset").count() == 0
    gps = layer_row(p, "table-layers", "HAD_GPS:0")
    assert gps.locator("td").nth(1).inner_text() == f"{BOT}, keys from {BOT}"
    laser = layer_row(p, "table-layers", "HAD_LASER:0")  # no profile has it
    assert laser.locator("td").nth(1).inner_text() == "this robot"
    assert style(laser.locator("td").first, "fontWeight") == BOLD
    p.screenshot(path=shot("robot_layers_inherited"), full_page=True)


def test_an_override_is_marked_and_reset_to_profile_through_its_confirm_page(
    page: Page, server: str, check: Store
) -> None:
    p = page
    p.goto(f"{server}/profiles/{BOT}")
    p.click("#profile-robots a:text-is('Scout')")
    fleet = layer_row(p, "param-layers", "fleet")
    assert fleet.get_attribute("class") == "own"
    assert fleet.locator("td").nth(1).inner_text() == "south"
    assert fleet.locator("td").nth(2).inner_text() == f"this robot (overrides {BOT})"
    name = fleet.locator("td").first
    assert style(name, "fontWeight") == BOLD and style(name, "color") != MUTED
    vendor = layer_row(p, "param-layers", "vendor")
    assert vendor.get_attribute("class") == "inherited"
    assert style(vendor.locator("td").first, "color") == MUTED
    # Its GPS differs from the profile's in one key: that key is its own, on the profile's.
    gps = layer_row(p, "table-layers", "HAD_GPS:0")
    assert gps.locator("td").nth(1).inner_text() == f"{BOT}, keys from {BOT}, this robot"
    assert gps.locator("a.reset").count() == 1
    p.screenshot(path=shot("robot_layers_override"), full_page=True)

    before = [c.id for c in check.history()]
    fleet.locator("a.reset").click()
    assert p.locator("h1").inner_text() == "Reset parameter fleet of Scout to its profile?"
    assert "param fleet: 'south' -> 'north'" in p.locator("#effect pre.diff").inner_text()
    p.screenshot(path=shot("confirm_reset_to_profile"), full_page=True)
    assert check.get_param("fleet", "Scout") == "south"  # the confirm page wrote nothing
    p.fill("#confirm input[name=message]", "Scout follows the fleet again")
    p.click("#confirm button[type=submit]")
    p.wait_for_url(f"{server}/robots/Scout?*")
    assert "parameter fleet reset to profile" in p.locator(".banner.ok").inner_text()
    fleet = layer_row(p, "param-layers", "fleet")
    assert fleet.get_attribute("class") == "inherited"
    assert fleet.locator("td").nth(1).inner_text() == "north"
    assert fleet.locator("td").nth(2).inner_text() == BOT
    assert style(fleet.locator("td").first, "color") == MUTED
    assert fleet.locator("a.reset").count() == 0
    p.screenshot(path=shot("robot_after_reset_to_profile"), full_page=True)

    assert check.get_param("fleet", "Scout") == "north"
    assert check.get_param("fleet", "Scout2") == "north"
    history = check.history()
    assert [c.id for c in history[1:]] == before  # one changeset
    assert history[0].message == "Scout follows the fleet again" and history[0].robots == 1
    assert check.explain("Scout", param="fleet").setters[0].layer == BOT
