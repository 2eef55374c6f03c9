"""The fleet table in a real browser at 20,000 robots: pages, sorting, a count that filters.

One store (20,000 synthetic robots, built once for the module through the import's
bulk write), one server and one Chromium for the whole module, as in
tests/test_browser.py; each test saves a full-page screenshot under
``$RPDSTORE_TEST_ARTIFACTS`` (default ``test-artifacts/``).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import uvicorn
from fleet_sample import MODELS, grow

from rpdstore.server import asgi
from rpdstore.store import open_store

pytestmark = pytest.mark.browser

CHROMIUM = Path("/usr/bin/chromium")
TOKEN = "c" * 43
ROBOTS = 20_000
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]

if not CHROMIUM.exists():
    if os.environ.get("RPDSTORE_TEST_BROWSER") == "1":
        raise RuntimeError(f"$RPDSTORE_TEST_BROWSER=1 but there is no {CHROMIUM}")
    pytest.skip(f"no {CHROMIUM} (apt-get install chromium)", allow_module_level=True)

sync_api = pytest.importorskip("playwright.sync_api")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """20,000 robots, two of them changed later by alice; served on a free port."""
    db = tmp_path_factory.mktemp("fleet") / "fleet.sqlite"
    store = open_store(db)
    grow(store, ROBOTS)
    store.set_param("max_speed", "0.5", robots=["B12345", "B00042"], actor="alice")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    config = uvicorn.Config(
        asgi(store, "127.0.0.1", port, TOKEN), host="127.0.0.1", port=port, log_level="warning"
    )
    srv = uvicorn.Server(config)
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
def page(server: str) -> Iterator[object]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        ctx = b.new_context(viewport={"width": 1280, "height": 900})
        yield ctx.new_page()
        b.close()


def shot(page: object, name: str) -> None:
    root = Path(os.environ.get("RPDSTORE_TEST_ARTIFACTS", "test-artifacts"))
    root.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(root / f"{name}.png"), full_page=True)  # type: ignore[attr-defined]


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
