"""A top view's :class:`Scene` as SVG markup: inline in the editor's page, or a file.

Presentation attributes only (no ``style``), so a page's Content-Security-Policy
needs no ``unsafe-inline``; every text is escaped.  Deterministic: the same scene
gives the same bytes.
"""

from __future__ import annotations

from collections.abc import Callable
from html import escape

from rpdstore.topview_scene import Circle, Group, Item, Line, Poly, Rect, Scene, Window

#: The font the label boxes are measured for first (``label_layout``).
FONT = "DejaVu Sans, Bitstream Vera Sans, Verdana, sans-serif"


def _f(v: float) -> str:
    text = f"{v:.1f}"
    return "0.0" if text == "-0.0" else text


def _stroke(stroke: str, width: float, dash: str | None) -> str:
    out = f' stroke="{stroke}" stroke-width="{width:g}"'
    return out + (f' stroke-dasharray="{dash}"' if dash else "")


def _cls(cls: str | None) -> str:
    return f' class="{escape(cls)}"' if cls else ""


def render(
    scene: Scene,
    *,
    svg_id: str = "topview",
    link: Callable[[Window], str] | None = None,
    standalone: bool = False,
) -> str:
    """The SVG of ``scene``; ``link`` makes the zoom targets (a spot of several devices)
    links; ``standalone``: a file of its own (with the XML declaration)."""
    w, h = _f(scene.width), _f(scene.height)
    mx, my, mw, mh = scene.map_box
    win = scene.window
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" id="{escape(svg_id)}" class="topview" '
        f'viewBox="0 0 {w} {h}" width="{w}" height="{h}" '
        f'data-x0="{scene.x0!r}" data-y1="{scene.y1!r}" data-scale="{scene.scale!r}" '
        f'data-zoom="{win.zoom:g}" role="img" aria-label="top view of {escape(scene.name)}">',
        f"<title>{escape(scene.name)}: footprint and devices, seen from above</title>",
        f'<defs><clipPath id="{escape(svg_id)}-map"><rect x="{_f(mx)}" y="{_f(my)}" '
        f'width="{_f(mw)}" height="{_f(mh)}"/></clipPath></defs>',
    ]
    clip = f' clip-path="url(#{escape(svg_id)}-map)"'
    for item in scene.items:
        _item(item, parts, clip, link)
    parts.append("</svg>")
    text = "\n".join(parts)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + text + "\n" if standalone else text


def _item(item: Item, out: list[str], clip: str, link: Callable[[Window], str] | None) -> None:
    if isinstance(item, Group):
        attrs = "".join(f' data-{k}="{escape(v)}"' for k, v in item.attrs)
        href = link(item.link) if link is not None and item.link is not None else None
        if href is not None:
            out.append(f'<a href="{escape(href)}" class="zoom-to">')
        out.append(f'<g class="{escape(item.cls)}"{attrs}{clip if item.clip else ""}>')
        if item.title is not None:
            out.append(f"<title>{escape(item.title)}</title>")
        for child in item.items:
            _item(child, out, clip, link)
        out.append("</g>")
        if href is not None:
            out.append("</a>")
    elif isinstance(item, Line):
        out.append(
            f'<line x1="{_f(item.x1)}" y1="{_f(item.y1)}" x2="{_f(item.x2)}" y2="{_f(item.y2)}"'
            f"{_stroke(item.stroke, item.width, item.dash)}{_cls(item.cls)}/>"
        )
    elif isinstance(item, Poly):
        points = " ".join(f"{_f(x)},{_f(y)}" for x, y in item.points)
        out.append(
            f'<polygon points="{points}" fill="{item.fill}"'
            f"{_stroke(item.stroke, item.width, item.dash)}{_cls(item.cls)}/>"
        )
    elif isinstance(item, Circle):
        out.append(
            f'<circle cx="{_f(item.cx)}" cy="{_f(item.cy)}" r="{_f(item.r)}" fill="{item.fill}"'
            f"{_stroke(item.stroke, item.width, item.dash)}{_cls(item.cls)}/>"
        )
    elif isinstance(item, Rect):
        stroke = "" if item.stroke == "none" else _stroke(item.stroke, item.width, None)
        out.append(
            f'<rect x="{_f(item.x)}" y="{_f(item.y)}" width="{_f(item.w)}" height="{_f(item.h)}" '
            f'fill="{item.fill}"{stroke}{_cls(item.cls)}/>'
        )
    else:
        weight = ' font-weight="bold"' if item.bold else ""
        style = ' font-style="italic"' if item.italic else ""
        out.append(
            f'<text x="{_f(item.x)}" y="{_f(item.y)}" font-size="{item.size:g}" '
            f'font-family="{FONT}" fill="{item.fill}"{weight}{style}{_cls(item.cls)}>'
            f"{escape(item.text, quote=False)}</text>"
        )
