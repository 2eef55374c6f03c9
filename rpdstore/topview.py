"""A robot's top view laid out: footprint, devices, labels, grid, scale bar and key.

One layout for every picture of a robot: the editor's inline SVG and ``rpdstore
plot`` (.svg and .png) draw the :class:`Scene` :func:`layout` returns.  x (forward)
points right, y (left) up.  The rules:

* every mark stays inside the map: a device implausibly far from the robot
  (beyond ten times the footprint's reach, at least 5 m, at most 50 m) is drawn
  at the map's edge, pointing to where it is, and listed in the key ("off the
  drawing: ..."); it does not shrink the drawing; nor does a device outside a
  zoomed window, drawn at the edge the same way;
* devices at the same spot are spread on a small ring round that spot, which
  carries their count and links to a closer view;
* labels never overlap (``label_layout``): a label that fits nowhere shows the
  device's number only, and its full text goes to the key; labels, marks and
  the key are estimated with the same font metrics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from rpdstore import label_layout as ll
from rpdstore.topview_key import Key
from rpdstore.topview_scene import (
    WHOLE,
    Circle,
    Group,
    Item,
    Line,
    Poly,
    Rect,
    Scene,
    Text,
    Window,
    mark,
)
from rpdstore.topview_style import type_colour, type_shape

__all__ = ["Device", "Scene", "Window", "layout", "nice_at_least", "nice_at_most", "type_colour"]

MARK_R = 6.0
TICK = 15.0
LABEL_SIZE = 11.0
KEY_SIZE = 11.0
KEY_ROW = 18.0
PAD = 40.0  # px between everything and the map's edge, at zoom 1
FAR_TIMES, FAR_MIN, FAR_MAX = 10.0, 5.0, 50.0  # metres: a pose beyond this is implausible
MAX_ZOOM = 64.0
TITLE_SIZE = 14.0

MUTED = "#667085"
INK = "#1d2330"


@dataclass(frozen=True, slots=True)
class Device:
    """A device where it sits on the robot (metres, robot frame; ``yaw`` its heading in degrees)."""

    key: str  # its id as text: the short label when the full one does not fit
    type: str
    label: str
    x: float
    y: float
    yaw: float
    inferred: bool = False
    base: int | None = None
    preview: bool = False


def nice_at_least(v: float) -> float:
    """The smallest 1, 2 or 5 times a power of ten that is at least ``v`` (> 0)."""
    e = 10.0 ** math.floor(math.log10(v))
    return next(m * e for m in (1, 2, 5, 10) if m * e >= v * (1 - 1e-9))


def nice_at_most(v: float) -> float:
    """The largest 1, 2 or 5 times a power of ten that is at most ``v`` (> 0)."""
    e = 10.0 ** math.floor(math.log10(v))
    return next(m * e for m in (10, 5, 2, 1) if m * e <= v * (1 + 1e-9))


def metres(v: float) -> str:
    """A length or coordinate as the key writes it: ``250``, ``0.5``, ``-1.25``."""
    if not math.isfinite(v):
        return str(v)
    text = f"{v:.2f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _reach(footprint: Sequence[tuple[float, float]], devices: Sequence[Device]) -> float:
    """How far from the origin a device may plausibly sit (metres)."""
    if footprint:
        extent = max(math.hypot(x, y) for x, y in footprint)
    else:
        dists = sorted(
            math.hypot(d.x, d.y) for d in devices if math.isfinite(d.x) and math.isfinite(d.y)
        )
        extent = dists[len(dists) // 2] if dists else 0.0
    return min(FAR_MAX, max(FAR_MIN, FAR_TIMES * extent))


def layout(
    name: str,
    footprint: Sequence[tuple[float, float]] | None,
    devices: Sequence[Device],
    *,
    width: float = 640.0,
    map_height: float = 440.0,
    height: float | None = None,
    title: bool = False,
    window: Window = WHOLE,
) -> Scene:
    """The top view of ``name``: ``width`` px wide, the map ``map_height`` px high and
    the key below it as high as it needs; or, given ``height``, exactly that high
    (the map takes what the title and the key leave)."""
    top = 30.0 if title else 0.0
    if height is None:
        return _Builder(name, footprint, devices, width, top, map_height, None, window).scene
    # The key's height depends on the labels that miss the map, which depends on the
    # map's height: grow the key until it holds everything (or the map is as small as
    # allowed; then the key ends with "... and N more").
    key_h = 3 * KEY_ROW
    scene = None
    for _ in range(6):
        map_h = max(160.0, height - top - key_h - 12 - KEY_ROW)  # a row for "... more"
        b = _Builder(name, footprint, devices, width, top, map_h, height, window)
        scene = b.scene
        if b.key_needed <= key_h + 0.5 or map_h == 160.0:
            break
        key_h = max(key_h, b.key_needed)
    assert scene is not None
    return scene


def _rings(n: int) -> list[tuple[float, float]]:
    """Where ``n`` marks at one spot go, round it (px): one ring, or rings outwards when
    one would grow wider than two more rings of the same marks."""
    r, pitch = MARK_R, 2 * MARK_R + 4
    out: list[tuple[float, float]] = []
    radius = r + 7
    single = max(radius, pitch / (2 * math.sin(math.pi / n)))
    if single <= radius + 2 * pitch:
        radius = single
    while len(out) < n:
        per = min(n - len(out), max(1, int(2 * math.pi * radius / pitch)))
        for k in range(per):
            a = math.pi / 2 - 2 * math.pi * k / per
            out.append((radius * math.cos(a), -radius * math.sin(a)))
        radius += pitch
    return out


class _Builder:
    def __init__(
        self,
        name: str,
        footprint: Sequence[tuple[float, float]] | None,
        devices: Sequence[Device],
        width: float,
        top: float,
        map_h: float,
        height: float | None,
        window: Window,
    ) -> None:
        fp = [(x, y) for x, y in footprint or () if math.isfinite(x) and math.isfinite(y)]
        self.fp = fp
        self.devices = list(devices)
        self.top, self.W, self.mh = top, width, map_h
        reach = _reach(fp, self.devices)
        self.far = [
            not (math.isfinite(d.x) and math.isfinite(d.y)) or math.hypot(d.x, d.y) > reach
            for d in self.devices
        ]
        pts = [(0.0, 0.0), *fp]
        pts += [(d.x, d.y) for d, f in zip(self.devices, self.far, strict=True) if not f]
        bx0, bx1 = min(p[0] for p in pts), max(p[0] for p in pts)
        by0, by1 = min(p[1] for p in pts), max(p[1] for p in pts)
        spanx, spany = max(bx1 - bx0, 0.3), max(by1 - by0, 0.3)
        full = min((width - 2 * PAD) / spanx, (map_h - 2 * PAD) / spany)
        zoom = window.zoom if math.isfinite(window.zoom) else 1.0
        zoom = min(MAX_ZOOM, max(1.0, zoom))
        cx = (bx0 + bx1) / 2 if window.cx is None or not math.isfinite(window.cx) else window.cx
        cy = (by0 + by1) / 2 if window.cy is None or not math.isfinite(window.cy) else window.cy
        cx, cy = min(bx1, max(bx0, cx)), min(by1, max(by0, cy))
        self.scale = s = full * zoom
        self.x0 = cx - width / 2 / s
        self.y1 = cy + map_h / 2 / s
        self.window = Window(zoom, cx, cy) if zoom > 1 or window.cx is not None else Window()
        self.map = ll.Box(0.0, top, width, top + map_h)
        self.items: list[Item] = []
        self.obstacles: list[tuple[ll.Box, int]] = []
        self.segments: list[tuple[ll.Segment, int]] = []
        self.wants: list[tuple[ll.Want, str | None]] = []
        self.off: list[str] = []
        self.in_key: list[str] = []
        self._robot()
        self._devices()
        bottom = self._key(height)
        total = height if height is not None else bottom
        self.items.insert(0, Rect(0.0, 0.0, width, total, "#fafafa", cls="background"))
        self.items.insert(1, Rect(0.0, top, width, map_h, "#ffffff", "#d0d5dd", 1.0, "frame"))
        if top:
            self.items.append(Text(8.0, 20.0, name, TITLE_SIZE, INK, bold=True, cls="title"))
        self.scene = Scene(
            name,
            width,
            total,
            (0.0, top, width, map_h),
            self.x0,
            self.y1 + top / s,
            s,
            self.window,
            (width / s, map_h / s),
            self.items,
            self.off,
            self.in_key,
        )

    # -- coordinates -----------------------------------------------------------------------

    def px(self, x: float) -> float:
        return (x - self.x0) * self.scale

    def py(self, y: float) -> float:
        return self.top + (self.y1 - y) * self.scale

    # -- the map ---------------------------------------------------------------------------

    def _grid(self) -> None:
        self.step = step = nice_at_least(36.0 / self.scale)
        lines: list[Item] = []
        x_lo, x_hi = self.x0, self.x0 + self.W / self.scale
        y_lo, y_hi = self.y1 - self.mh / self.scale, self.y1
        for k in range(math.ceil(x_lo / step), math.floor(x_hi / step) + 1):
            x = self.px(k * step)
            lines.append(Line(x, self.map.y0, x, self.map.y1, *self._grid_style(k)))
        for k in range(math.ceil(y_lo / step), math.floor(y_hi / step) + 1):
            y = self.py(k * step)
            lines.append(Line(0.0, y, self.W, y, *self._grid_style(k)))
        self.items.append(Group("grid", tuple(lines), clip=True))

    @staticmethod
    def _grid_style(k: int) -> tuple[str, float]:
        if k == 0:
            return "#aab3bf", 1.0
        return ("#c9cfd8", 1.0) if k % 5 == 0 else ("#dfe3ea", 1.0)

    def _robot(self) -> None:
        if self.fp:
            pts = tuple((self.px(x), self.py(y)) for x, y in self.fp)
            poly = Poly(pts, "#e8eef7", "#4a6fa5", 2.0, cls="footprint")
            self.items.append(Group("robot", (poly,), clip=True))
        self._grid()  # over the footprint's fill, under everything else
        ox, oy = self.px(0.0), self.py(0.0)
        inner = self.map.grow(-30.0)
        if inner.x0 <= ox <= inner.x1 and inner.y0 <= oy <= inner.y1:
            axes = (
                Line(ox, oy, ox + 24, oy, "#cc0000", 1.5),
                Line(ox, oy, ox, oy - 24, "#008800", 1.5),
            )
            self.items.append(Group("origin", axes, title="origin: x forward, y left"))
            self.segments += [((ox, oy, ox + 24, oy), -3), ((ox, oy, ox, oy - 24), -3)]
        front = max((x for x, _ in self.fp), default=0.0)
        fx = self.px(front) + 6
        tip = (fx + 14, oy)
        wedge = ((fx, oy - 7), tip, (fx, oy + 7))
        box = ll.Box(fx, oy - 7, fx + 14, oy + 7)
        if box.within(self.map.grow(-4)):
            self.items.append(
                Group("front", (Poly(wedge, INK, INK, 1.0, cls="front"),), title="front (+x)")
            )
            self.obstacles.append((box.grow(1), -4))
            self.wants.append((ll.Want(tip[0], tip[1], 3.0, ("front",), LABEL_SIZE, 0.0, -4), None))

    # -- devices ---------------------------------------------------------------------------

    def _devices(self) -> None:
        r = MARK_R
        inset = self.map.grow(-(r + 4))
        mcx, mcy = (self.map.x0 + self.map.x1) / 2, (self.map.y0 + self.map.y1) / 2
        where: list[tuple[float, float]] = []
        edge: list[tuple[float, float] | None] = []  # the outward direction of an edge mark
        for d, far in zip(self.devices, self.far, strict=True):
            if far:
                self.off.append(f"{d.label} at ({metres(d.x)}, {metres(d.y)}) m")
            if not far:
                x, y = self.px(d.x), self.py(d.y)
                if inset.x0 <= x <= inset.x1 and inset.y0 <= y <= inset.y1:
                    where.append((x, y))
                    edge.append(None)
                    continue
                dx, dy = x - mcx, y - mcy
            else:
                dx = d.x if math.isfinite(d.x) else 1.0
                dy = -d.y if math.isfinite(d.y) else 0.0
            n = math.hypot(dx, dy) or 1.0
            dx, dy = dx / n, dy / n
            t = min(
                (inset.x1 - mcx) / dx if dx > 0 else (inset.x0 - mcx) / dx if dx < 0 else math.inf,
                (inset.y1 - mcy) / dy if dy > 0 else (inset.y0 - mcy) / dy if dy < 0 else math.inf,
            )
            where.append((mcx + t * dx, mcy + t * dy))
            edge.append((dx, dy))
        where = self._spread(where, inset, edge)
        ox, oy = self.px(0.0), self.py(0.0)
        crowd = [
            sum(1 for q in where if abs(q[0] - p[0]) < 60 and abs(q[1] - p[1]) < 60) for p in where
        ]
        for i, (x, y) in enumerate(where):
            self.obstacles.append((ll.Box(x - r - 1, y - r - 1, x + r + 1, y + r + 1), i))
            d = self.devices[i]
            out = edge[i]
            if out is None:
                a = math.radians(d.yaw) if math.isfinite(d.yaw) else 0.0
                self.segments.append(((x, y, x + TICK * math.cos(a), y - TICK * math.sin(a)), i))
        order = sorted(range(len(where)), key=lambda i: (-crowd[i], i))
        for i in order:
            x, y = where[i]
            d, out = self.devices[i], edge[i]
            cx, cy = self.spot_of.get(i, (ox, oy))
            if out is not None:
                toward = math.atan2(out[1], -out[0])  # inward: y up for Want
            elif (x, y) == (cx, cy):
                toward = 0.0
            else:
                toward = math.atan2(cy - y, x - cx)
            texts = (d.label,) if d.key in ("", d.label) else (d.label, d.key)
            self.wants.append((ll.Want(x, y, MARK_R + 1, texts, LABEL_SIZE, toward, i), str(i)))
        self._place(where, edge)

    def _spread(
        self,
        where: list[tuple[float, float]],
        inset: ll.Box,
        edge: list[tuple[float, float] | None],
    ) -> list[tuple[float, float]]:
        """Marks closer than they are wide go on a ring round their spot, in their order."""
        r = MARK_R
        parent = list(range(len(where)))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for i, p in enumerate(where):
            for j in range(i):
                q = where[j]
                if math.hypot(p[0] - q[0], p[1] - q[1]) < 2 * r + 3:
                    parent[root(i)] = root(j)
        groups: dict[int, list[int]] = {}
        for i in range(len(where)):
            groups.setdefault(root(i), []).append(i)
        self.spot_of: dict[int, tuple[float, float]] = {}
        out = list(where)
        for members in groups.values():
            if len(members) < 2:
                continue
            n = len(members)
            offsets = _rings(n)
            ring = max(math.hypot(*o) for o in offsets)
            sx = sum(where[i][0] for i in members) / n
            sy = sum(where[i][1] for i in members) / n
            lo_x, hi_x = inset.x0 + ring, inset.x1 - ring
            lo_y, hi_y = inset.y0 + ring, inset.y1 - ring
            cx = min(hi_x, max(lo_x, sx)) if lo_x <= hi_x else (inset.x0 + inset.x1) / 2
            cy = min(hi_y, max(lo_y, sy)) if lo_y <= hi_y else (inset.y0 + inset.y1) / 2
            spokes: list[Item] = [
                Circle(cx, cy, ring + r + 3, "none", "#98a2b3", 1.0, "3 2", "ring")
            ]
            for (ox, oy), i in zip(offsets, members, strict=True):
                # More devices than the map holds at one spot: the last ones pile up at its edge.
                px = min(inset.x1, max(inset.x0, cx + ox))
                py = min(inset.y1, max(inset.y0, cy + oy))
                out[i] = (px, py)
                self.spot_of[i] = (cx, cy)
                spokes.append(Line(cx, cy, px, py, "#98a2b3", 1.0))
                self.segments.append(((cx, cy, px, py), i))
            spokes.append(Circle(cx, cy, 2.0, "#475467", "#475467", 1.0, cls="spot"))
            self.obstacles.append((ll.Box(cx - 3, cy - 3, cx + 3, cy + 3), -5))
            near = [self.devices[i] for i in members if edge[i] is None]
            link = None
            apart = len({(d.x, d.y) for d in near}) > 1  # closer, they would come apart
            if len(near) == n and apart and self.window.zoom < MAX_ZOOM:
                wx = sum(d.x for d in near) / n
                wy = sum(d.y for d in near) / n
                link = Window(min(MAX_ZOOM, self.window.zoom * 4), wx, wy)
            count = f"×{n}"
            title = f"{n} devices here: " + ", ".join(self.devices[i].label for i in members)
            self.items.append(Group("spot", tuple(spokes), title=title, link=link))
            self.wants.insert(
                0, (ll.Want(cx, cy, ring + r + 4, (count,), LABEL_SIZE, math.pi / 4, -5), None)
            )
        return out

    def _place(
        self, where: list[tuple[float, float]], edge: list[tuple[float, float] | None]
    ) -> None:
        placed = ll.place([w for w, _ in self.wants], self.map, self.obstacles, self.segments)
        labels: dict[int, ll.Placed | None] = {}
        for (want, who), p in zip(self.wants, placed, strict=True):
            if who is not None:
                labels[int(who)] = p
            elif p is not None:
                cls = "label front" if p.text == "front" else "label count"
                self.items.append(Text(p.x, p.baseline, p.text, want.size, INK, cls=cls))
        r = MARK_R
        for i, d in enumerate(self.devices):
            x, y = where[i]
            colour = type_colour(d.type)
            parts: list[Item] = []
            out = edge[i]
            if out is not None:
                dx, dy = out
                nx, ny = -dy, dx
                tip = (x + dx * r * 1.4, y + dy * r * 1.4)
                back = (x - dx * r, y - dy * r)
                pts = (
                    tip,
                    (back[0] + nx * r, back[1] + ny * r),
                    (back[0] - nx * r, back[1] - ny * r),
                )
                parts.append(Poly(pts, colour, colour, 1.5, cls="mark"))
            else:
                fill = "none" if d.inferred else colour
                dash = "4 3" if d.preview else None
                parts.append(mark(type_shape(d.type), x, y, r, fill, colour, 2.0, dash))
                a = math.radians(d.yaw) if math.isfinite(d.yaw) else 0.0
                parts.append(
                    Line(x, y, x + TICK * math.cos(a), y - TICK * math.sin(a), colour, 2.0)
                )
            p = labels.get(i)
            if p is not None:
                if p.leader is not None:
                    parts.append(Line(*p.leader, "#98a2b3", 1.0, cls="leader"))
                bold = d.preview
                parts.append(
                    Text(p.x, p.baseline, p.text, LABEL_SIZE, INK, bold, d.inferred, "label")
                )
            if p is None or p.which > 0:
                self.in_key.append(d.label)
            cls = "device" + (" preview" if d.preview else "") + (" offmap" if out else "")
            attrs = [("id", d.key), ("type", d.type), ("x", repr(d.x)), ("y", repr(d.y))]
            attrs.append(("yaw", repr(d.yaw)))
            if d.base is not None:
                attrs.append(("base", str(d.base)))
            where_text = f"x={d.x:.3g} y={d.y:.3g} m, heading {d.yaw:.3g}°"
            title = f"{d.label} at {where_text}" + (" (off the drawing)" if out else "")
            self.items.append(Group(cls, tuple(parts), tuple(attrs), title))

    # -- the key ---------------------------------------------------------------------------

    def _key(self, height: float | None) -> float:
        key = Key(self.W, self.map.y1 + 6, None if height is None else height - 4)
        length = nice_at_most(130.0 / self.scale)
        key.scale_bar(length, length * self.scale, metres(length) + " m")
        key.text(f"grid {metres(self.step)} m", MUTED)
        key.front()
        for t in sorted({d.type for d in self.devices}, key=str.lower):
            key.swatch(t, type_shape(t), type_colour(t))
        if any(d.inferred for d in self.devices):
            key.swatch("hollow: inferred", "circle", "#555555", hollow=True)
        if not self.fp:
            key.newline()
            key.text("no shape_2D", MUTED, italic=True)
        for line in self.off:
            key.newline()
            key.text("off the drawing: " + line, "#b42318", cls="key warn")
        if self.in_key:
            key.newline()
            key.text("labels by number:", MUTED)
            for label in self.in_key:
                key.text(label, INK)
        self.items.append(key.group())
        self.key_needed = key.needed - self.map.y1
        return key.bottom
