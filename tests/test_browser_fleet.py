"""The fleet table in a real browser at 20,000 robots: pages, sorting, a count that filters.

One store (20,000 synthetic robots, built once for the module through the import's
bulk write), one server and one Chromium for the whole module, as in
tests/test_browser.py; each test saves a full-page screenshot under
``$RPDSTORE_TEST_ARTIFACTS`` (default ``test-artifacts/``).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from browserkit import artifacts, launch, require_chromium, serving_editor
from fleet_sample import MODELS, grow

from rpdstore.store import open_store

pytestmark = pytest.mark.browser

TOKEN = "c" * 43
ROBOTS = 20_000

require_chromium()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """20,000 robots, two of them changed later by alice; served on a free port."""
    db = tmp_path_factory.mktemp("fleet") / "fleet.sqlite"
    store = open_store(db)
    grow(store, ROBOTS)
    store.set_param("max_speed", "0.5", robots=["B12345", "B00042"], actor="alice")
    with store, serving_editor(store, TOKEN) as url:
        yield url


@pytest.fixture(scope="module")
def page(server: str) -> Iterator[object]:
    with launch() as b:
        ctx = b.new_context(viewport={"width": 1280, "height": 900})
        yield ctx.new_page()


def shot(page: object, name: str) -> None:
    page.screenshot(path=str(artifacts() / f"{name}.png"), full_page=True)  # type: ignore[attr-defined]


def robots(page: object) -> list[str]:
    cells = page.locator("#robots tbody tr td:first-child a")  # type: ignore[attr-defined]
    return list(cells.all_inner_texts())


def test_pages_and_sort_at_20000_robots(page: object, server: str) -> None:
    p = page
    p.goto(server + "/")  # type: ignore[attr-defined]
    assert f"{ROBOTS:,} of {ROBOTS:,} robots" in p.locator("#matched").inner_text()  # type: ignore[attr-defined]
    assert robots(p) == [f"B{i:05d}" for i in range(100)]
    p.click("a[rel=next]")  # type: ignore[attr-defined]
    p.wait_for_url(server + "/?page=2")  # type: ignore[attr-defined]
    assert robots(p)[0] == "B00100"
    p.click("a[rel=last]")  # type: ignore[attr-defined]
    p.wait_for_url(server + "/?page=200")  # type: ignore[attr-defined]
    assert robots(p) == [f"B{i:05d}" for i in range(19_900, 20_000)]
    assert p.locator("#pages strong").inner_text() == "200"  # type: ignore[attr-defined]
    # Sort by the last change, newest first: alice's two robots lead, in store order.
    p.click("#robots th a:text('Last change')")  # type: ignore[attr-defined]
    p.wait_for_url(server + "/?sort=changed")  # type: ignore[attr-defined]
    p.click("#robots th a:text('Last change')")  # type: ignore[attr-defined]
    p.wait_for_url(server + "/?sort=changed&desc=1")  # type: ignore[attr-defined]
    assert robots(p)[:3] == ["B00042", "B12345", "B00000"]
    by = p.locator("#robots tbody tr:first-child td").all_inner_texts()  # type: ignore[attr-defined]
    assert by[-1] == "alice" and by[-2].startswith("20")
    shot(p, "test_fleet_sorted_by_last_change_at_20000")
    # A model count filters, and the sort stays.
    p.click("#by-model a:text('SENA')")  # type: ignore[attr-defined]
    p.wait_for_url(server + "/?model=SENA&sort=changed&desc=1")  # type: ignore[attr-defined]
    sena = ROBOTS // len(MODELS)
    assert f"{sena:,} of {ROBOTS:,} robots" in p.locator("#matched").inner_text()  # type: ignore[attr-defined]
    assert all(int(n[1:]) % len(MODELS) == MODELS.index("SENA") for n in robots(p))
    shot(p, "test_fleet_filtered_by_model_at_20000")
