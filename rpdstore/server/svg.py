"""The editor's top view of a robot: its footprint and devices, as inline SVG.

The picture is laid out by :mod:`rpdstore.topview` (the same layout ``rpdstore
plot`` draws) and written by :mod:`rpdstore.topview_svg`.  Every device group
carries its robot-frame pose in ``data-*`` attributes, and the ``<svg>`` the
metres-to-pixels transform (``data-x0``, ``data-y1``, ``data-scale``), so the
editor's script can place a device being added live, on its base, while its
form is filled in; the server draws the same preview when asked without
JavaScript.  Zoom and pan are plain links (``?zoom=2&cx=0.1&cy=0``): the server
draws the other window, no script needed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from urllib.parse import urlencode

from rpdstore import pose, topview, topview_svg
from rpdstore.topview_scene import WHOLE, Scene, Window
from rpdstore.view import RobotView

#: The map's size in pixels (the key goes below it).
WIDTH = 640.0
MAP_HEIGHT = 440.0


@dataclass(frozen=True, slots=True)
class Marker:
    id: int | str
    type: str
    label: str
    x: float  # metres, robot frame
    y: float
    yaw: float  # heading in the robot frame, degrees
    inferred: bool = False
    base: int | None = None


def _heading_deg(p: pose.Pose3D) -> float:
    """Where ``p`` points, seen from above (degrees; its yaw when it points straight down)."""
    hx, hy, _ = pose.heading(p)
    return math.degrees(math.atan2(hy, hx)) if (hx or hy) else p.yaw


def markers(view: RobotView) -> list[Marker]:
    out = []
    for d in view.devices:
        p = view.placed[d.id]
        out.append(
            Marker(d.id, d.type, f"{d.id} {d.type}", p.x, p.y, _heading_deg(p), d.inferred, d.base)
        )
    return out


def window_of(query: Mapping[str, str]) -> Window:
    """The zoom window a robot page's query asks for (``zoom``, ``cx``, ``cy``); anything
    unreadable is ignored (the whole robot)."""

    def number(name: str) -> float | None:
        text = query.get(name, "")
        if not text or len(text) > 24:
            return None
        try:
            v = float(text)
        except ValueError:
            return None
        return v if math.isfinite(v) else None

    zoom = number("zoom")
    return Window(1.0 if zoom is None else zoom, number("cx"), number("cy"))


def _query(w: Window) -> str:
    if w.zoom <= 1 and w.cx is None:
        return ""
    q = {"zoom": f"{w.zoom:g}"}
    if w.cx is not None and w.cy is not None:
        q |= {"cx": f"{w.cx:.4g}", "cy": f"{w.cy:.4g}"}
    return "?" + urlencode(q)


def zoom_links(scene: Scene, url: str) -> list[tuple[str, str, str]]:
    """The links under the picture: (text, title, href) to zoom in or out, pan, reset."""
    w = scene.window
    cx = w.cx if w.cx is not None else scene.x0 + scene.span[0] / 2
    cy = w.cy if w.cy is not None else scene.y1 - scene.map_box[1] / scene.scale - scene.span[1] / 2
    dx, dy = scene.span[0] / 3, scene.span[1] / 3

    def href(zoom: float, x: float, y: float) -> str:
        return url + _query(Window(zoom, x, y) if zoom > 1 else Window()) + "#shape"

    links = [("+", "zoom in", href(min(topview.MAX_ZOOM, w.zoom * 2), cx, cy))]
    if w.zoom > 1:
        links += [
            ("−", "zoom out", href(w.zoom / 2, cx, cy)),
            ("←", "pan left (towards the back)", href(w.zoom, cx - dx, cy)),
            ("→", "pan right (towards the front)", href(w.zoom, cx + dx, cy)),
            ("↑", "pan up (to the left side)", href(w.zoom, cx, cy + dy)),
            ("↓", "pan down (to the right side)", href(w.zoom, cx, cy - dy)),
            ("whole robot", "show the whole robot", url + "#shape"),
        ]
    return links


def scene_of(view: RobotView, preview: Marker | None = None, window: Window = WHOLE) -> Scene:
    devices = [_device(m, False) for m in markers(view)]
    if preview is not None:
        devices.append(_device(preview, True))
    footprint = None if view.shape is None else list(zip(view.shape.x, view.shape.y, strict=True))
    return topview.layout(
        view.name, footprint, devices, width=WIDTH, map_height=MAP_HEIGHT, window=window
    )


def top_view(
    view: RobotView,
    preview: Marker | None = None,
    window: Window = WHOLE,
    url: str | None = None,
) -> str:
    """The SVG markup (a string safe to embed: every text is escaped); ``url``: the robot
    page, which the picture's zoom links (a spot of several devices) lead to."""
    scene = scene_of(view, preview, window)
    return render(scene, url)


def render(scene: Scene, url: str | None) -> str:
    link = None if url is None else (lambda w: url + _query(w) + "#shape")
    return topview_svg.render(scene, link=link)


def _device(m: Marker, preview: bool) -> topview.Device:
    return topview.Device(
        str(m.id), m.type, m.label, m.x, m.y, m.yaw, m.inferred, m.base, preview=preview
    )


def preview_marker(view: RobotView, base: int | None, rel: Sequence[float], kind: str) -> Marker:
    """Where a device being added would sit: ``rel`` (x, y, z, yaw, pitch, roll) on ``base``."""
    p = pose.Pose3D(*rel)
    if base is not None and base in view.placed:
        p = pose.compose(view.placed[base], p)
    return Marker("new", kind or "device", f"new {kind}", p.x, p.y, _heading_deg(p), False, base)
