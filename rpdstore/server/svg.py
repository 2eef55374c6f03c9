"""The editor's top view of a robot: its footprint and devices, as inline SVG.

x (forward) points right and y (left) points up, as in ``rpdstore plot``.
Every device group carries its robot-frame pose in ``data-*`` attributes, so
the editor's script can place a device being added live, on its base, while
its form is filled in; the server draws the same preview when asked without
JavaScript.  Drawn with presentation attributes only (no ``style``), so the
page's Content-Security-Policy needs no ``unsafe-inline``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from html import escape

from rpdstore import pose
from rpdstore.plot import type_colour
from rpdstore.view import RobotView

#: The picture's longer side, in pixels.
SIZE = 480.0
#: Heading ticks, in pixels.
TICK = 22.0
PAD = 0.35  # metres around everything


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
            Marker(
                d.id,
                d.type,
                f"{d.id} {d.type}",
                p.x,
                p.y,
                _heading_deg(p),
                d.inferred,
                d.base,
            )
        )
    return out


def _f(v: float) -> str:
    return f"{v:.1f}"


def top_view(view: RobotView, preview: Marker | None = None) -> str:
    """The SVG markup (a string safe to embed: every text is escaped)."""
    marks = markers(view)
    xs = [0.0] + [m.x for m in marks]
    ys = [0.0] + [m.y for m in marks]
    if view.shape is not None:
        xs += list(view.shape.x)
        ys += list(view.shape.y)
    if preview is not None:
        xs.append(preview.x)
        ys.append(preview.y)
    # Room for an edited device to move about without leaving the picture.
    x0, x1 = min(xs) - PAD, max(xs) + PAD
    y0, y1 = min(ys) - PAD, max(ys) + PAD
    scale = SIZE / max(x1 - x0, y1 - y0, 0.5)
    width, height = (x1 - x0) * scale, (y1 - y0) * scale

    def px(x: float, y: float) -> tuple[str, str]:
        return _f((x - x0) * scale), _f((y1 - y) * scale)

    ox, oy = px(0.0, 0.0)
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" id="topview" class="topview" '
        f'viewBox="0 0 {_f(width)} {_f(height)}" width="{_f(width)}" height="{_f(height)}" '
        f'data-x0="{x0!r}" data-y1="{y1!r}" data-scale="{scale!r}" role="img" '
        f'aria-label="top view of {escape(view.name)}">',
        f"<title>{escape(view.name)}: footprint and devices, seen from above</title>",
        f'<rect x="0" y="0" width="{_f(width)}" height="{_f(height)}" fill="#fafafa"/>',
    ]
    if view.shape is not None:
        points = " ".join(
            ",".join(px(x, y)) for x, y in zip(view.shape.x, view.shape.y, strict=True)
        )
        parts.append(
            f'<polygon class="footprint" points="{points}" fill="#e8eef7" stroke="#4a6fa5" '
            'stroke-width="2"/>'
        )
    parts += [
        f'<line x1="{ox}" y1="{oy}" x2="{_f(float(ox) + 30)}" y2="{oy}" stroke="#c00" '
        'stroke-width="1.5"/>',
        f'<line x1="{ox}" y1="{oy}" x2="{ox}" y2="{_f(float(oy) - 30)}" stroke="#080" '
        'stroke-width="1.5"/>',
    ]
    for m in marks:
        parts.append(_marker(m, px, "device"))
    if preview is not None:
        parts.append(_marker(preview, px, "device preview"))
    parts.append("</svg>")
    return "\n".join(parts)


def _marker(m: Marker, px: Callable[[float, float], tuple[str, str]], cls: str) -> str:
    cx, cy = px(m.x, m.y)
    a = math.radians(m.yaw)
    tx, ty = _f(float(cx) + TICK * math.cos(a)), _f(float(cy) - TICK * math.sin(a))
    colour = type_colour(m.type.lower())
    fill = "none" if m.inferred else colour
    dash = ' stroke-dasharray="4 3"' if "preview" in cls else ""
    base = "" if m.base is None else f' data-base="{m.base}"'
    return (
        f'<g class="{cls}" data-id="{escape(str(m.id))}" data-type="{escape(m.type)}" '
        f'data-x="{m.x!r}" data-y="{m.y!r}" data-yaw="{m.yaw!r}"{base}>'
        f"<title>{escape(m.label)} at x={m.x:.3g} y={m.y:.3g} m, heading {m.yaw:.3g}°</title>"
        f'<circle cx="{cx}" cy="{cy}" r="7" fill="{fill}" stroke="{colour}" '
        f'stroke-width="2"{dash}/>'
        f'<line x1="{cx}" y1="{cy}" x2="{tx}" y2="{ty}" stroke="{colour}" stroke-width="2"/>'
        f'<text x="{_f(float(cx) + 9)}" y="{_f(float(cy) - 9)}" font-size="11" '
        f'font-family="sans-serif" fill="#222">{escape(m.label)}</text></g>'
    )


def preview_marker(view: RobotView, base: int | None, rel: Sequence[float], kind: str) -> Marker:
    """Where a device being added would sit: ``rel`` (x, y, z, yaw, pitch, roll) on ``base``."""
    p = pose.Pose3D(*rel)
    if base is not None and base in view.placed:
        p = pose.compose(view.placed[base], p)
    return Marker("new", kind or "device", f"new {kind}", p.x, p.y, _heading_deg(p), False, base)
