"""The top view in a real browser (Playwright on Debian's Chromium, as test_browser.py):
the labels' boxes as Chromium draws them overlap nowhere, and are no wider than the
layout reckoned; zooming works by links, with scripts off.  Screenshots go under
``$RPDSTORE_TEST_ARTIFACTS``."""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Iterator
from typing import Any

import pytest
from browserkit import SAMPLE, launch, require_chromium, serving_editor, shot

from rpdstore import label_layout
from rpdstore.edit import NewDevice
from rpdstore.store import open_store

TOKEN = "b" * 43

require_chromium()

#: Each label of the top view: its text, font size and box on the page (CSS pixels).
LABELS = """() => [...document.querySelectorAll('#topview text.label')].map(t => {
  const r = t.getBoundingClientRect(), b = t.getBBox();
  return {text: t.textContent, size: parseFloat(t.getAttribute('font-size')),
          x: r.left, y: r.top, w: r.width, h: r.height, bw: b.width};
})"""
FRAME = "() => { const r = document.getElementById('topview').getBoundingClientRect();" + (
    " return {x: r.left, y: r.top, w: r.width, h: r.height}; }"
)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    path = tmp_path_factory.mktemp("topview") / "fleet.sqlite"
    with open_store(path) as s:
        s.import_file(SAMPLE)
        for k in range(12):  # a ring of sonars round Scout's edge
            a = math.radians(30 * k)
            s.add_device(
                "Scout", NewDevice("sonar", 0.2 * math.cos(a), 0.15 * math.sin(a), 0, 30 * k)
            )
        for kind, x in (("camera", 0.05), ("gps", 0.05), ("imu", 0.052)):
            s.add_device("Scout", NewDevice(kind, x, 0.0, 0.3))
        s.add_device("Scout", NewDevice("laser", 300.0, 20.0, 0.3))
    with open_store(path) as store, serving_editor(store, TOKEN) as url:
        yield url


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with launch() as b:
        yield b


def assert_drawn_apart(page: Any) -> list[dict[str, Any]]:
    # Both measured in one script: a page opened at #shape may still be scrolling
    # there (smooth scrolling), and two calls would see two scroll positions.
    both: dict[str, Any] = page.evaluate(f"() => ({{labels: ({LABELS})(), frame: ({FRAME})()}})")
    labels: list[dict[str, Any]] = both["labels"]
    frame: dict[str, float] = both["frame"]
    assert labels
    for a, b in itertools.combinations(labels, 2):
        apart = (
            a["x"] + a["w"] <= b["x"] + 0.5
            or b["x"] + b["w"] <= a["x"] + 0.5
            or a["y"] + a["h"] <= b["y"] + 0.5
            or b["y"] + b["h"] <= a["y"] + 0.5
        )
        assert apart, f"{a['text']!r} and {b['text']!r} overlap on the page"
    for t in labels:
        assert frame["x"] - 0.5 <= t["x"] and t["x"] + t["w"] <= frame["x"] + frame["w"] + 0.5
        assert frame["y"] - 0.5 <= t["y"] and t["y"] + t["h"] <= frame["y"] + frame["h"] + 0.5
        # the font Chromium drew is no wider than the layout reckoned
        assert t["bw"] <= label_layout.text_width(t["text"], t["size"]) + 0.5, t["text"]
    return labels


def test_labels_do_not_overlap_in_chromium(browser: Any, server: str) -> None:
    page = browser.new_page(viewport={"width": 1280, "height": 1000})
    page.goto(server + "/robots/Scout#shape")
    labels = assert_drawn_apart(page)
    assert len(labels) >= 12
    assert page.locator("#topview g.device.offmap").count() == 1
    assert "off the drawing:" in page.locator("#topview g.key").text_content()
    page.locator("#shape").screenshot(path=shot("test_labels_do_not_overlap_in_chromium"))
    page.close()


def test_zoom_by_links_with_scripts_off(browser: Any, server: str) -> None:
    ctx = browser.new_context(java_script_enabled=False, viewport={"width": 1280, "height": 1000})
    page = ctx.new_page()
    page.goto(server + "/robots/Scout")
    before = float(page.locator("#topview").get_attribute("data-scale"))
    page.click("nav.topview-zoom a[title='zoom in']")
    assert "zoom=2" in page.url
    assert float(page.locator("#topview").get_attribute("data-scale")) == pytest.approx(2 * before)
    page.click("#topview a.zoom-to")  # the ring of devices at one spot: closer still
    assert "zoom=8" in page.url
    assert_drawn_apart(page)
    page.locator("#shape").screenshot(path=shot("test_zoom_by_links_with_scripts_off"))
    ctx.close()


def test_ctrl_wheel_zooms_round_the_pointer(browser: Any, server: str) -> None:
    page = browser.new_page(viewport={"width": 1280, "height": 1000})
    page.goto(server + "/robots/Scout")
    box = page.locator("#topview").bounding_box()
    # the pointer a quarter of the way in: the new window centres there, left of the middle
    page.mouse.move(box["x"] + box["width"] / 4, box["y"] + 200)
    page.keyboard.down("Control")
    page.mouse.wheel(0, -100)
    page.keyboard.up("Control")
    page.wait_for_url("**zoom=2**")
    cx = float(re.search(r"cx=(-?[0-9.e-]+)", page.url).group(1))  # type: ignore[union-attr]
    assert cx < 0  # Scout's middle is at x = 0
    assert page.locator("#topview").get_attribute("data-zoom") == "2"
    page.close()
