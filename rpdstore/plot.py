"""Pictures: a robot's footprint and devices seen from above, and a fleet's device counts.

A robot is laid out by :mod:`rpdstore.topview`, as the editor's top view is: its
.svg is the same markup (``topview_svg``), its .png that scene drawn by matplotlib.
Rendering uses matplotlib's object API (``Figure`` + ``FigureCanvasAgg``), never
pyplot, so no figure outlives a call; matplotlib is imported inside the functions
so ``import rpdstore`` does not pay for it.  The format follows the file suffix
(``.png`` or ``.svg``) and the file is replaced atomically.
"""

from __future__ import annotations

import io
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from rpdstore import topview, topview_svg
from rpdstore.atomic import atomic_write
from rpdstore.errors import OutputError
from rpdstore.model import Shape2D
from rpdstore.topview_scene import Circle, Group, Item, Line, Poly, Scene, Text
from rpdstore.topview_style import type_colour

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PlacedDevice", "plot_counts", "plot_robot", "robot_scene", "type_colour"]

# 800x600 pixels in a PNG; SVG gets the same 8x6 inch page.
_FIGSIZE = (8.0, 6.0)
_DPI = 100

# rc_context changes matplotlib's process-wide rcParams while it is open; the lock
# keeps two plots rendered at once (threads in a server) from seeing each other's.
_RC_LOCK = threading.Lock()


@dataclass(frozen=True, slots=True)
class PlacedDevice:
    """A device where it sits on the robot, as :func:`plot_robot` draws it."""

    label: str  # drawn next to the marker, e.g. "3 laser (HAD_LASER:0)"
    type: str  # sonar, laser, camera, ptu, ...
    x: float  # metres, robot frame (x forward, y left)
    y: float
    yaw: float  # degrees, heading in the robot frame (counter-clockwise from +x)
    inferred: bool = False  # position guessed rather than configured: drawn hollow


def plot_robot(
    robot: str, shape: Shape2D | None, devices: Sequence[PlacedDevice], out: Path
) -> None:
    """Draw ``robot`` from above (x forward to the right, y left upwards) into ``out``.

    The same picture as the editor's top view (:func:`rpdstore.topview.layout`): the
    footprint on a grid, the front, each device as a mark shaped and coloured by type
    with its heading and a label that overlaps no other (its number only where the
    label does not fit, the full label then in the key), devices at one spot spread on
    a ring, devices implausibly far drawn at the edge and listed, a scale bar and a key
    of device types; inferred devices are hollow.  Raises :class:`OutputError` for a
    suffix other than ``.png``/``.svg`` or a file that cannot be written.
    """
    fmt = _format(out)
    scene = robot_scene(robot, shape, devices)
    if fmt == "svg":
        atomic_write(out, topview_svg.render(scene, standalone=True).encode("utf-8"))
        return

    def draw(fig: Figure) -> None:
        _draw_scene(fig, scene)

    # The scene is laid out in pixels already: no layout engine moves it.
    atomic_write(out, _render(draw, fmt, constrained=False))


def robot_scene(robot: str, shape: Shape2D | None, devices: Sequence[PlacedDevice]) -> Scene:
    """What :func:`plot_robot` draws, laid out on its 800x600 page."""
    footprint = None if shape is None else list(zip(shape.x, shape.y, strict=False))
    placed = [
        topview.Device(_number(d.label), d.type, d.label, d.x, d.y, d.yaw, d.inferred)
        for d in devices
    ]
    width, height = _FIGSIZE[0] * _DPI, _FIGSIZE[1] * _DPI
    return topview.layout(robot, footprint, placed, width=width, height=height, title=True)


def _number(label: str) -> str:
    """A label's short form, drawn where the whole label does not fit: its first word
    (the device's id in ``"3 laser (HAD_LASER:0)"``)."""
    words = label.split()
    return words[0][:8] if words else ""


def plot_counts(
    title: str,
    counts: Mapping[str, int],
    out: Path,
    *,
    xlabel: str | None = None,
    ylabel: str = "devices",
) -> None:
    """Draw a bar chart of device type -> count into ``out``, bars in ``counts``' order.

    ``xlabel``, ``ylabel``: what the axes show.  Raises :class:`OutputError`
    like :func:`plot_robot`.
    """
    fmt = _format(out)

    def draw(fig: Figure) -> None:
        _draw_counts(fig, title, counts, xlabel, ylabel)

    atomic_write(out, _render(draw, fmt))


def _format(out: Path) -> Literal["png", "svg"]:
    suffix = Path(out).suffix.lower()
    if suffix == ".png":
        return "png"
    if suffix == ".svg":
        return "svg"
    what = f"suffix {Path(out).suffix!r}" if suffix else "no suffix"
    raise OutputError(f"{out}: cannot draw a picture with {what}; name the file .png or .svg")


def _render(
    draw: Callable[[Figure], None], fmt: Literal["png", "svg"], *, constrained: bool = True
) -> bytes:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    buf = io.BytesIO()
    # SVG: no date, so the same picture gives the same bytes.
    metadata: dict[str, Any] = {"Date": None} if fmt == "svg" else {}
    # SVG text stays <text> (searchable, selectable); the same salt every time
    # makes the SVG element ids, and so the bytes, repeat run to run.
    with _RC_LOCK, matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "rpdstore"}):
        # Constrained layout fits titles, tick labels and the outside legend into
        # the fixed page; bbox_inches="tight" would change the page size instead.
        fig = Figure(
            figsize=_FIGSIZE,
            dpi=_DPI,
            layout="constrained" if constrained else None,
            facecolor="white",
        )
        canvas = FigureCanvasAgg(fig)
        draw(fig)
        canvas.print_figure(buf, format=fmt, dpi=_DPI, facecolor="white", metadata=metadata)
    return buf.getvalue()


def _draw_scene(fig: Figure, scene: Scene) -> None:
    """Rasterise ``scene`` with matplotlib: one axes over the whole page, one unit a pixel."""
    from matplotlib.patches import Circle as MplCircle
    from matplotlib.patches import Polygon, Rectangle

    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0, scene.width)
    ax.set_ylim(scene.height, 0)
    ax.set_axis_off()
    mx, my, mw, mh = scene.map_box
    clip = Rectangle((mx, my), mw, mh, transform=ax.transData)
    points = 72.0 / _DPI  # a pixel in points (line widths, font sizes)
    order = [0]

    def z() -> int:
        order[0] += 1
        return order[0]

    def colour(c: str) -> str:
        return "none" if c == "none" else c

    def dashes(d: str | None) -> Any:
        if not d:
            return "solid"
        on, off = (float(v) for v in d.split())
        return (0, (on / 1.0, off / 1.0))

    def draw(item: Item, clipped: bool) -> None:
        artist: Any
        if isinstance(item, Group):
            for child in item.items:
                draw(child, clipped or item.clip)
            return
        if isinstance(item, Text):
            artist = ax.text(
                item.x,
                item.y,
                item.text,
                fontsize=item.size * points,
                family=["DejaVu Sans"],
                color=item.fill,
                fontweight="bold" if item.bold else "normal",
                fontstyle="italic" if item.italic else "normal",
                va="baseline",
                ha="left",
                parse_math=False,
                zorder=z(),
            )
        elif isinstance(item, Line):
            (artist,) = ax.plot(
                [item.x1, item.x2],
                [item.y1, item.y2],
                color=item.stroke,
                linewidth=item.width * points,
                linestyle=dashes(item.dash),
                solid_capstyle="butt",
                zorder=z(),
            )
        elif isinstance(item, Poly):
            artist = ax.add_patch(
                Polygon(
                    list(item.points),
                    closed=True,
                    facecolor=colour(item.fill),
                    edgecolor=colour(item.stroke),
                    linewidth=item.width * points,
                    linestyle=dashes(item.dash),
                    zorder=z(),
                )
            )
        elif isinstance(item, Circle):
            artist = ax.add_patch(
                MplCircle(
                    (item.cx, item.cy),
                    item.r,
                    facecolor=colour(item.fill),
                    edgecolor=colour(item.stroke),
                    linewidth=item.width * points,
                    linestyle=dashes(item.dash),
                    zorder=z(),
                )
            )
        else:
            artist = ax.add_patch(
                Rectangle(
                    (item.x, item.y),
                    item.w,
                    item.h,
                    facecolor=colour(item.fill),
                    edgecolor=colour(item.stroke),
                    linewidth=item.width * points if item.stroke != "none" else 0,
                    zorder=z(),
                )
            )
        if clipped:
            artist.set_clip_path(clip)

    for item in scene.items:
        draw(item, False)


def _draw_counts(
    fig: Figure, title: str, counts: Mapping[str, int], xlabel: str | None, ylabel: str
) -> None:
    from matplotlib.ticker import MaxNLocator

    ax: Axes = fig.add_subplot()
    ax.set_title(title, parse_math=False)
    ax.set_ylabel(ylabel, parse_math=False)
    if xlabel is not None:
        ax.set_xlabel(xlabel, parse_math=False)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    names = list(counts)
    if not names:
        ax.text(0.5, 0.5, "no devices", transform=ax.transAxes, ha="center", va="center")
        ax.set_xticks([])
        return
    values = [counts[n] for n in names]
    bars = ax.bar(range(len(names)), values, color=[type_colour(n) for n in names])
    ax.bar_label(bars, fontsize=8)
    many = len(names) > 6
    ax.set_xticks(
        range(len(names)),
        names,
        rotation=45 if many else 0,
        ha="right" if many else "center",
        rotation_mode="anchor",
        parse_math=False,
    )
    ax.set_ylim(min(0, *values), max(max(values), 1) * 1.12)
    ax.grid(True, axis="y", color="#dddddd", linewidth=0.5)
    ax.set_axisbelow(True)
