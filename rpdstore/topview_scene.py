"""The drawing primitives of a top view, in pixels (y down), that both renderers draw:
SVG markup (``topview_svg``) for the editor and ``rpdstore plot``'s .svg, and
matplotlib for ``rpdstore plot``'s .png.  No renderer decides anything: where
every mark and label goes is decided once, in ``topview``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class Window:
    """What part of the robot is shown: ``zoom`` (1: all of it) around ``(cx, cy)`` (metres;
    None: the middle of everything)."""

    zoom: float = 1.0
    cx: float | None = None
    cy: float | None = None


#: The whole robot, at zoom 1.
WHOLE = Window()


@dataclass(frozen=True, slots=True)
class Line:
    x1: float
    y1: float
    x2: float
    y2: float
    stroke: str
    width: float = 1.0
    dash: str | None = None
    cls: str | None = None


@dataclass(frozen=True, slots=True)
class Poly:
    points: tuple[tuple[float, float], ...]
    fill: str
    stroke: str
    width: float = 1.0
    dash: str | None = None
    cls: str | None = None


@dataclass(frozen=True, slots=True)
class Circle:
    cx: float
    cy: float
    r: float
    fill: str
    stroke: str
    width: float = 1.0
    dash: str | None = None
    cls: str | None = None


@dataclass(frozen=True, slots=True)
class Rect:
    x: float
    y: float
    w: float
    h: float
    fill: str
    stroke: str = "none"
    width: float = 1.0
    cls: str | None = None


@dataclass(frozen=True, slots=True)
class Text:
    x: float  # where it starts (text-anchor start)
    y: float  # its baseline
    text: str
    size: float
    fill: str = "#222222"
    bold: bool = False
    italic: bool = False
    cls: str | None = None


@dataclass(frozen=True, slots=True)
class Group:
    """Items drawn together; ``attrs`` are SVG ``data-*`` attributes (name without
    ``data-``), ``title`` its tooltip, ``link`` a window to show when clicked."""

    cls: str
    items: tuple[Item, ...]
    attrs: tuple[tuple[str, str], ...] = ()
    title: str | None = None
    link: Window | None = None
    clip: bool = False  # cut to the map's rectangle


Item = Line | Poly | Circle | Rect | Text | Group


@dataclass(slots=True)
class Scene:
    """A whole picture: ``width`` x ``height`` px, the map at ``map_box`` (x, y, w, h);
    robot metres to pixels: ``px = mx + (x - x0) * scale``, ``py = my + (y1 - y) * scale``."""

    name: str
    width: float
    height: float
    map_box: tuple[float, float, float, float]
    x0: float
    y1: float
    scale: float
    window: Window
    #: The window's size in metres (for pan links) and the zoom's limits.
    span: tuple[float, float]
    items: list[Item] = field(default_factory=list)
    #: Devices drawn at the edge because they lie off the drawing (implausibly far).
    off: list[str] = field(default_factory=list)
    #: The device labels that did not fit on the map (they are in the key).
    in_key: list[str] = field(default_factory=list)


def mark(
    shape: str,
    x: float,
    y: float,
    r: float,
    fill: str,
    stroke: str,
    width: float = 2.0,
    dash: str | None = None,
) -> Circle | Poly:
    """A device's mark: ``shape`` centred on ``(x, y)`` with about radius ``r``."""
    if shape == "circle":
        return Circle(x, y, r, fill, stroke, width, dash, "mark")
    if shape == "square":
        s = r * 0.88
        pts = ((x - s, y - s), (x + s, y - s), (x + s, y + s), (x - s, y + s))
        return Poly(pts, fill, stroke, width, dash, "mark")
    corners, start, size = {
        "diamond": (4, 90.0, 1.2),
        "triangle": (3, 90.0, 1.25),
        "triangle-down": (3, -90.0, 1.25),
        "pentagon": (5, 90.0, 1.1),
        "hexagon": (6, 0.0, 1.08),
    }.get(shape, (4, 90.0, 1.2))
    step = 360.0 / corners
    corner_pts = tuple(
        (
            x + r * size * math.cos(math.radians(start + k * step)),
            y - r * size * math.sin(math.radians(start + k * step)),
        )
        for k in range(corners)
    )
    return Poly(corner_pts, fill, stroke, width, dash, "mark")
