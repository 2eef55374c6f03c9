"""The top view's rules, on the editor's page (a real store over HTTP), on ``rpdstore plot``
files and on the layout itself: no two labels overlap, every mark inside the drawing,
far poses flagged, devices at one spot apart, scale bar, grid, front, key, zoom links."""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from helpers import ok
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lxml import etree
from typer.testing import CliRunner

from rpdstore import label_layout, topview, topview_svg
from rpdstore.cli import app
from rpdstore.edit import NewDevice
from rpdstore.model import Shape2D
from rpdstore.plot import PlacedDevice, plot_robot
from rpdstore.server import asgi, svg
from rpdstore.store import Store, open_store
from rpdstore.topview_scene import Window

SVG = "{http://www.w3.org/2000/svg}"
SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
BASE = "http://127.0.0.1:8642"
TOKEN = "t" * 43
FOOTPRINT = [(0.3, 0.22), (0.3, -0.22), (-0.25, -0.22), (-0.25, 0.22)]
RING = [
    (round(0.26 * math.cos(math.radians(a)), 4), round(0.26 * math.sin(math.radians(a)), 4), a)
    for a in range(0, 360, 30)
]


# -- reading an SVG back -----------------------------------------------------------------


@dataclass(frozen=True)
class Drawn:
    view: tuple[float, float, float, float]
    labels: list[tuple[str, label_layout.Box]]
    marks: dict[str, tuple[float, float]]  # device id -> the middle of its mark
    devices: list[etree._Element]
    texts: list[str]
    root: etree._Element


def read_svg(markup: str | bytes) -> Drawn:
    data = markup.encode() if isinstance(markup, str) else markup
    root = etree.fromstring(data, etree.XMLParser(resolve_entities=False, no_network=True))
    view = tuple(float(v) for v in root.get("viewBox", "").split())
    assert len(view) == 4
    labels = []
    for t in root.iter(SVG + "text"):
        if "label" in t.get("class", "").split():
            text = text_of(t)
            box = label_layout.text_box(
                float(t.get("x", "")), float(t.get("y", "")), text, float(t.get("font-size", ""))
            )
            labels.append((text, box))
    devices = [g for g in root.iter(SVG + "g") if "device" in g.get("class", "").split()]
    marks = {g.get("data-id", ""): mark_middle(g) for g in devices}
    texts = [text_of(t) for t in root.iter(SVG + "text")]
    return Drawn((view[0], view[1], view[2], view[3]), labels, marks, devices, texts, root)


def text_of(t: etree._Element) -> str:
    return "".join(str(s) for s in t.itertext())


def mark_middle(g: etree._Element) -> tuple[float, float]:
    m = next(e for e in g if e.get("class") == "mark")
    if m.get("points") is not None:
        pts = [tuple(float(v) for v in p.split(",")) for p in m.get("points", "").split()]
        return sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts)
    return float(m.get("cx", "")), float(m.get("cy", ""))


def assert_legible(d: Drawn) -> None:
    """No two labels overlap; every label and mark lies inside the drawing."""
    x, y, w, h = d.view
    frame = label_layout.Box(x, y, x + w, y + h)
    for (a, box_a), (b, box_b) in itertools.combinations(d.labels, 2):
        assert not box_a.overlaps(box_b), f"labels {a!r} and {b!r} overlap"
    for text, box in d.labels:
        assert box.within(frame), f"label {text!r} leaves the drawing"
    for key, (mx, my) in d.marks.items():
        r = topview.MARK_R
        assert frame.x0 + r <= mx <= frame.x1 - r and frame.y0 + r <= my <= frame.y1 - r, key


def assert_apart(d: Drawn) -> None:
    for (a, p), (b, q) in itertools.combinations(d.marks.items(), 2):
        assert math.dist(p, q) >= 2 * topview.MARK_R, f"devices {a} and {b} drawn on each other"


# -- a crowded robot in a real store, on the editor's page -------------------------------


@pytest.fixture(scope="module")
def crowded_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Scout with 12 sonars in a ring, 3 devices at one spot (two of them exactly) and a
    laser 250 m ahead, in a store file built once (the picture does not depend on the
    backend; the store's own tests cover both)."""
    path = tmp_path_factory.mktemp("topview") / "fleet.sqlite"
    with open_store(path) as store:
        store.import_file(SAMPLE)
        store.set_param(
            "shape_2D", "[0.3 0.3 -0.25 -0.25; 0.22 -0.22 -0.22 0.22]", robots=["Scout"]
        )
        for x, y, yaw in RING:
            store.add_device("Scout", NewDevice("sonar", x, y, 0.2, yaw))
        for kind, x in (("camera", 0.1), ("gps", 0.1), ("imu", 0.102)):  # one spot
            store.add_device("Scout", NewDevice(kind, x, 0.05, 0.4))
        store.add_device("Scout", NewDevice("laser", 250.0, 0.0, 0.3))
    return path


@pytest.fixture(scope="module")
def crowded(crowded_db: Path) -> Iterator[Store]:
    with open_store(crowded_db) as store:
        yield store


@pytest.fixture(scope="module")
def web(crowded: Store) -> Iterator[TestClient]:
    with TestClient(asgi(crowded, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        yield client


def page_svg(web: TestClient, url: str) -> tuple[str, str]:
    r = web.get(url)
    assert r.status_code == 200
    m = re.search(r"<svg.*?</svg>", r.text, re.S)
    assert m
    return r.text, m.group(0)


def test_a_crowded_robot_is_legible_on_the_page(crowded: Store, web: TestClient) -> None:
    _, markup = page_svg(web, "/robots/Scout")
    d = read_svg(markup)
    devices = crowded.all_logical_devices("Scout")
    assert len(d.devices) == len(devices)
    assert_legible(d)
    assert_apart(d)
    assert len(d.labels) >= len(devices) - 3  # nearly all on the map, the rest by number
    # the three at one spot: a ring carrying their count
    assert "×3" in d.texts
    spot = next(g for g in d.root.iter(SVG + "g") if g.get("class") == "spot")
    assert spot.find(SVG + "title") is not None
    # no style attribute anywhere (the CSP's style-src 'self' would block it)
    assert " style=" not in markup


def test_a_far_pose_is_flagged_not_stretching_the_drawing(crowded: Store, web: TestClient) -> None:
    _, markup = page_svg(web, "/robots/Scout")
    d = read_svg(markup)
    laser = crowded.all_logical_devices("Scout")[-1]
    far = next(g for g in d.devices if g.get("data-id") == str(laser.id))
    assert "offmap" in far.get("class", "").split()
    assert f"off the drawing: {laser.id} laser at (250, 0) m" in d.texts
    # drawn at the map's right edge, pointing on, inside the drawing
    mx, _ = d.marks[str(laser.id)]
    assert mx > d.view[2] - 3 * topview.MARK_R
    # the robot keeps its size: the scale is what it is without the far laser
    view = crowded.robot_view("Scout")
    without = svg.scene_of(dataclasses.replace(view, devices=view.devices[:-1]))
    scale = float(d.root.get("data-scale", ""))
    assert scale == pytest.approx(without.scale)
    assert scale > 500  # pixels a metre: a 0.55 m robot fills the picture


def test_scale_bar_grid_front_and_key(crowded: Store, web: TestClient) -> None:
    _, markup = page_svg(web, "/robots/Scout")
    d = read_svg(markup)
    scale = float(d.root.get("data-scale", ""))
    bar = next(g for g in d.root.iter(SVG + "g") if g.get("class") == "scalebar")
    length, px = float(bar.get("data-length", "")), float(bar.get("data-px", ""))
    mantissa = length / 10 ** math.floor(math.log10(length))
    assert round(mantissa, 6) in (1.0, 2.0, 5.0)  # a round length
    assert px == pytest.approx(length * scale, abs=0.06)
    assert 40 <= px <= 130
    line = next(e for e in bar if e.get("class") == "bar")
    assert float(line.get("x2", "")) - float(line.get("x1", "")) == pytest.approx(px, abs=0.1)
    assert f"{topview.metres(length)} m" in d.texts
    # the grid's step is a round number too, and says so
    step = next(t for t in d.texts if t.startswith("grid "))
    assert re.fullmatch(r"grid (0\.0[125]|0\.[125]|[125]|[125]0) m", step)
    # the front: a wedge pointing +x, ahead of the footprint, on the robot's axis
    wedge = next(e for e in d.root.iter(SVG + "polygon") if e.get("class") == "front")
    pts = [tuple(float(v) for v in p.split(",")) for p in wedge.get("points", "").split()]
    tip = max(pts)
    assert all(tip[0] > p[0] for p in pts if p != tip)
    front_px = float(d.root.get("data-x0", "")) * -scale + 0.3 * scale
    assert tip[0] > front_px
    assert "front" in d.texts and "front (+x)" in d.texts
    # the key: one swatch per device type, shaped as the type's marks
    legend = {
        g.get("data-type"): g for g in d.root.iter(SVG + "g") if g.get("class") == "legend-type"
    }
    kinds = {dev.type for dev in crowded.all_logical_devices("Scout")}
    assert kinds <= set(legend)
    for g in d.devices:
        swatch = legend[g.get("data-type")][0]
        own = next(e for e in g if e.get("class") == "mark")
        if "offmap" not in g.get("class", ""):
            assert swatch.tag == own.tag
            assert len(swatch.get("points", "").split()) == len(own.get("points", "").split())


def test_zoom_and_pan_are_links(crowded: Store, web: TestClient) -> None:
    html, markup = page_svg(web, "/robots/Scout")
    whole = read_svg(markup)
    zoom_in = re.search(r'<a href="([^"]+)" title="zoom in"', html)
    assert zoom_in and "zoom=2" in zoom_in.group(1)
    html2, markup2 = page_svg(web, zoom_in.group(1).replace("&amp;", "&").split("#")[0])
    zoomed = read_svg(markup2)
    assert zoomed.root.get("data-zoom") == "2"
    assert float(zoomed.root.get("data-scale", "")) == pytest.approx(
        2 * float(whole.root.get("data-scale", ""))
    )
    assert zoomed.view[2] == whole.view[2]  # the same picture width, another window
    assert_legible(zoomed)
    for title in ("zoom out", "pan left (towards the back)", "show the whole robot"):
        assert f'title="{title}"' in html2
    # pan: the window's centre moves by a third of its width
    pan = re.search(r'<a href="([^"]+)" title="pan right', html2)
    assert pan
    _, markup3 = page_svg(web, pan.group(1).replace("&amp;", "&").split("#")[0])
    panned = read_svg(markup3)
    assert float(panned.root.get("data-x0", "")) > float(zoomed.root.get("data-x0", ""))
    # the ring of devices at one spot links to a closer view of it
    spot_link = zoomed.root.find(f"{SVG}a")
    assert spot_link is not None and "zoom=8" in spot_link.get("href", "")
    # unreadable or huge values: the whole robot, or the closest zoom
    for query in ("zoom=abc", "zoom=inf&cx=nan", "zoom=1e999", "cx=1e308&cy=-1e308"):
        odd = read_svg(page_svg(web, f"/robots/Scout?{query}")[1]).root
        assert odd.get("data-zoom") == "1"
        assert odd.get("data-scale") == whole.root.get("data-scale")
    huge = read_svg(page_svg(web, "/robots/Scout?zoom=100000")[1])
    assert huge.root.get("data-zoom") == f"{topview.MAX_ZOOM:g}"


def test_the_preview_is_laid_out_with_the_others(crowded: Store, web: TestClient) -> None:
    r = web.post("/login", data={"token": TOKEN}, follow_redirects=False)
    assert r.status_code == 303
    html = web.get("/robots/Scout").text
    csrf = re.search(r'name="csrf" value="([^"]+)"', html)
    rev = re.search(r'name="rev" value="(\d+)"', html)
    assert csrf and rev
    form = {"csrf": csrf.group(1), "rev": rev.group(1), "type": "laser", "x": "0.1"}
    r = web.post("/robots/Scout/sensors", data={**form, "y": "0.05", "action": "preview"})
    m = re.search(r"<svg.*?</svg>", r.text, re.S)
    assert r.status_code == 200 and m
    d = read_svg(m.group(0))
    assert "×4" in d.texts  # the new laser joins the spot of three
    assert_legible(d)
    assert_apart(d)
    # the zoom links lead to the robot page, not to the form's URL
    assert re.search(r'href="/robots/Scout\?zoom=2', r.text)


# -- rpdstore plot follows the same rules --------------------------------------------------


def test_plot_draws_the_same_rules(crowded: Store, crowded_db: Path, tmp_path: Path) -> None:
    out = tmp_path / "scout.svg"
    result = CliRunner().invoke(app, ["--db", str(crowded_db), "plot", "Scout", "-o", str(out)])
    assert ok(result).startswith(f"{out}: Scout, ")
    d = read_svg(out.read_bytes())
    assert d.view == (0.0, 0.0, 800.0, 600.0)
    assert_legible(d)
    assert_apart(d)
    laser = crowded.all_logical_devices("Scout")[-1]
    assert f"off the drawing: {laser.id} laser (HAD_LASER:0) at (250, 0) m" in d.texts or any(
        t.startswith(f"off the drawing: {laser.id} laser") and t.endswith("at (250, 0) m")
        for t in d.texts
    )
    assert "×3" in d.texts and "Scout" in d.texts
    assert any(g.get("class") == "scalebar" for g in d.root.iter(SVG + "g"))


def test_plot_of_fifty_devices_keeps_every_label(tmp_path: Path) -> None:
    shape = Shape2D(x=tuple(p[0] for p in FOOTPRINT), y=tuple(p[1] for p in FOOTPRINT))
    devices = [
        PlacedDevice(f"{i} sonar (HAD_SONAR:{i})", "sonar", 0.1 * (i % 10), 0.05 * (i // 10), i)
        for i in range(50)
    ]
    plot_robot("Crowded", shape, devices, tmp_path / "c.svg")
    d = read_svg((tmp_path / "c.svg").read_bytes())
    assert_legible(d)
    assert_apart(d)
    for dev in devices:  # on the map, or in the key by number
        assert dev.label in d.texts or (dev.label.split()[0] in d.texts and dev.label in d.texts)


# -- the layout itself, over random robots -------------------------------------------------

coordinate = st.floats(-1.0, 1.0, allow_nan=False).map(lambda v: round(v, 2))
far_coordinate = st.sampled_from([-300.0, 80.0, 1e6, math.inf, math.nan])
device = st.tuples(
    st.sampled_from(["sonar", "laser", "camera", "gps", "x<&y", "a-very-long-device-type-name"]),
    st.one_of(coordinate, coordinate, coordinate, far_coordinate),
    coordinate,
    st.floats(-360, 360, allow_nan=False),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(device, max_size=36),
    st.booleans(),
    st.sampled_from([1.0, 2.0, 8.0]),
    st.booleans(),
)
def test_any_layout_is_legible(
    devices: list[tuple[str, float, float, float]], shaped: bool, zoom: float, fixed: bool
) -> None:
    placed = [
        topview.Device(str(i), kind, f"{i} {kind}", x, y, yaw)
        for i, (kind, x, y, yaw) in enumerate(devices)
    ]
    placed += [topview.Device("99", "sonar", "99 sonar", 0.1, 0.1, 0.0)] * 2  # one spot
    window = Window(zoom, 0.2, -0.1) if zoom > 1 else Window()
    scene = topview.layout(
        "R",
        FOOTPRINT if shaped else None,
        placed,
        height=600.0 if fixed else None,
        title=fixed,
        window=window,
    )
    d = read_svg(topview_svg.render(scene, standalone=True))
    assert len(d.devices) == len(placed)
    assert_legible(d)
    x, y, w, h = d.view
    for t in d.root.iter(SVG + "text"):  # the key too
        box = label_layout.text_box(
            float(t.get("x", "")),
            float(t.get("y", "")),
            text_of(t),
            float(t.get("font-size", "")),
        )
        assert box.x1 <= x + w + 0.5 and box.y1 <= y + h + 0.5


def test_nice_lengths() -> None:
    assert [topview.nice_at_least(v) for v in (0.03, 0.1, 0.11, 0.3, 7.0)] == pytest.approx(
        [0.05, 0.1, 0.2, 0.5, 10.0]
    )
    assert [topview.nice_at_most(v) for v in (0.03, 0.1, 0.19, 0.3, 7.0)] == pytest.approx(
        [0.02, 0.1, 0.1, 0.2, 5.0]
    )


def test_the_same_robot_gives_the_same_markup() -> None:
    devices = [
        topview.Device(str(i), "sonar", f"{i} sonar", x, y, a) for i, (x, y, a) in enumerate(RING)
    ]
    first = topview_svg.render(topview.layout("R", FOOTPRINT, devices))
    assert first == topview_svg.render(topview.layout("R", FOOTPRINT, devices))


@pytest.mark.parametrize("n", [2, 12, 40, 400])
def test_many_devices_at_one_spot_stay_apart_and_inside(n: int) -> None:
    devices = [topview.Device(str(i), "gps", f"{i} gps", 0.1, 0.0, 0.0) for i in range(n)]
    d = read_svg(topview_svg.render(topview.layout("R", FOOTPRINT, devices)))
    assert_legible(d)
    if n <= 40:
        assert_apart(d)
    assert f"×{n}" in d.texts
