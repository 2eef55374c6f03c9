"""Destructive actions in a real browser (Playwright on Debian's Chromium): the confirm
page before a fleet-wide revert, then confirm, then the banner's Undo (confirmed too);
removing a robot from its page through its confirm page.

One server and one browser for the module; the store is checked through a second
store object, as another process would.  Screenshots go to ``$RPDSTORE_TEST_ARTIFACTS``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from browserkit import SAMPLE, logged_in_page, require_chromium, serving_editor, shot
from helpers import rpd_file

from rpdstore.store import Store, open_store

if TYPE_CHECKING:
    from playwright.sync_api import Page

TOKEN = "d" * 43
FLEET = 500

require_chromium()


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The device sample, then one import of FLEET more robots."""
    work = tmp_path_factory.mktemp("confirm")
    names = [f"R{i:04d}" for i in range(FLEET)]
    more = rpd_file(
        work / "more.xml",
        names,
        params={n: [("model", "Patrol")] for n in names},
        settings={n: {("HAD_GPS", "0"): "a = 1\n"} for n in names},
    )
    path = work / "fleet.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
        s.import_file(more)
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
    """One logged-in page for the module."""
    with logged_in_page(server, TOKEN) as tab:
        yield tab


def test_a_fleet_wide_revert_is_confirmed_then_undone(
    page: Page, server: str, check: Store
) -> None:
    p = page
    imported = check.history("R0000")[0].id
    p.goto(f"{server}/robots/R0000")
    p.click(f'#history a[href^="/changesets/{imported}/revert"]')
    summary = p.locator("#summary").inner_text()
    assert summary == (
        f"Reverting changeset {imported} removes 500 robots, 500 settings tables, 500 parameters."
    )
    assert p.locator("pre.diff span.del").count() < FLEET  # cut, and the rest counted
    assert "more lines not shown" in p.locator("#more").inner_text()
    p.screenshot(path=shot("confirm_before_a_fleet_wide_revert"), full_page=True)
    assert len(check.robots()) == FLEET + 4  # the page wrote nothing
    p.fill("#confirm input[name=message]", "that file was not ours")
    p.click("#confirm button[type=submit]")
    # R0000's page is gone with the robot: the banner is on the fleet page.
    p.wait_for_url(f"{server}/?*")
    said = p.locator(".banner.ok").inner_text()
    assert said.startswith(f"changeset {imported} reverted: removed 500 robots")
    assert sorted(check.robots()) == ["Guide", "Porter", "Scout", "Scout2"]
    assert check.history()[0].message == "that file was not ours"
    p.click(".banner.ok a.undo")
    assert (
        p.locator("#summary")
        .inner_text()
        .startswith(f"Reverting changeset {check.history()[0].id} restores 500 robots")
    )
    assert len(check.robots()) == 4  # the undo is confirmed too
    p.click("#confirm button[type=submit]")
    assert "restored 500 robots" in p.locator(".banner.ok").inner_text()
    assert len(check.robots()) == FLEET + 4


def test_remove_a_robot_from_its_page_through_the_confirm_page(
    page: Page, server: str, check: Store
) -> None:
    p = page
    view = check.robot_view("R0001")
    p.goto(f"{server}/robots/R0001")
    p.click("#remove-robot")
    assert p.locator("#summary").inner_text() == (
        f"Removes robot R0001 with {len(view.settings)} settings table, "
        f"{len(view.devices)} device and {len(view.params)} parameter."
    )
    assert "R0001" in check.robots()
    p.click("#confirm button[type=submit]")
    assert p.locator(".banner.ok").inner_text().startswith("removed robot R0001")
    assert "R0001" not in check.robots()
    p.screenshot(path=shot("removed_robot_banner"), full_page=True)
    p.click(".banner.ok a.undo")
    assert (
        p.locator("#summary")
        .inner_text()
        .startswith(f"Reverting changeset {check.history()[0].id} restores robot R0001")
    )
    p.click("#confirm button[type=submit]")
    assert "R0001" in check.robots()
