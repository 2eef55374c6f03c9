"""The scaffolding of the browser tests (tests/test_browser*.py): Playwright on Debian's Chromium.

Each test module calls :func:`require_chromium` at module level: without
``/usr/bin/chromium`` (or without Playwright) the module skips, unless
``$RPDSTORE_TEST_BROWSER=1`` (CI sets it): then a missing browser is an error.
A module serves its own store with :func:`serving_editor` (rpdstore's app on
uvicorn in a thread, on a :func:`free_port`; :func:`serving` takes any ASGI app),
opens one Chromium for the module with :func:`launch`, and saves screenshots at
:func:`shot` paths, under ``$RPDSTORE_TEST_ARTIFACTS`` (default ``test-artifacts/``).
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
import uvicorn

from rpdstore.server import asgi

if TYPE_CHECKING:
    from playwright.sync_api import Browser, Page

    from rpdstore.store import Store

CHROMIUM = Path("/usr/bin/chromium")
#: The device sample shipped with rpdstore: most modules' store starts from it.
SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
HOST = "127.0.0.1"
#: Chromium without a sandbox, a GPU, or its background traffic (updates, sync, QUIC).
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
#: How long a server may take to start: 0.02 s polls.
START_POLLS = 500


def require_chromium() -> None:
    """Skip the calling module without Chromium or Playwright; with
    ``$RPDSTORE_TEST_BROWSER=1`` a missing Chromium raises instead."""
    if not CHROMIUM.exists():
        if os.environ.get("RPDSTORE_TEST_BROWSER") == "1":
            raise RuntimeError(f"$RPDSTORE_TEST_BROWSER=1 but there is no {CHROMIUM}")
        pytest.skip(f"no {CHROMIUM} (apt-get install chromium)", allow_module_level=True)
    pytest.importorskip("playwright.sync_api")


def free_port() -> int:
    """A TCP port free on the loopback now."""
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def serving(app: Any, port: int | None = None) -> Iterator[str]:
    """Serve the ASGI ``app`` on uvicorn in a thread, on ``port`` (the one the app was
    made for, if it needs one; a free one by default); yields its URL.  The caller
    keeps the store and closes it after."""
    port = free_port() if port is None else port
    server = uvicorn.Server(uvicorn.Config(app, host=HOST, port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        for _ in range(START_POLLS):
            if server.started:
                break
            time.sleep(0.02)
        else:
            raise RuntimeError("the server did not start")
        yield f"http://{HOST}:{port}"
    finally:
        server.should_exit = True
        thread.join(10)


@contextlib.contextmanager
def serving_editor(store: Store, token: str) -> Iterator[str]:
    """:func:`serving` rpdstore's app (:func:`rpdstore.server.asgi`, the one
    ``rpdstore serve`` runs) over ``store`` with ``token``, on a free port."""
    port = free_port()
    with serving(asgi(store, HOST, port, token), port) as url:
        yield url


@contextlib.contextmanager
def launch() -> Iterator[Browser]:
    """Chromium under Playwright, for a module-scoped ``browser`` fixture."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            yield browser
        finally:
            browser.close()


def artifacts() -> Path:
    """The screenshots' folder, made if missing."""
    root = Path(os.environ.get("RPDSTORE_TEST_ARTIFACTS", "test-artifacts"))
    root.mkdir(parents=True, exist_ok=True)
    return root


def shot(name: str) -> str:
    """The path of screenshot ``name`` (``.png`` added) in :func:`artifacts`."""
    return str(artifacts() / f"{name}.png")


@contextlib.contextmanager
def logged_in_page(server: str, token: str) -> Iterator[Page]:
    """A Chromium page logged in to the editor at ``server`` (a write needs a session)."""
    with launch() as browser:
        tab = browser.new_page(viewport={"width": 1280, "height": 900})
        tab.goto(f"{server}/login")
        tab.fill("input[name=token]", token)
        tab.click("button[type=submit]")
        tab.wait_for_url(f"{server}/?msg=logged+in")
        yield tab
