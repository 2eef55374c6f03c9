"""Pictures: a robot's footprint and devices seen from above, and a fleet's device counts.

Rendering uses matplotlib's object API (``Figure`` + ``FigureCanvasAgg``), never
pyplot, so no figure outlives a call; matplotlib is imported inside the functions
so ``import rpdstore`` does not pay for it.  The format follows the file suffix
(``.png`` or ``.svg``) and the file is replaced atomically.
"""

from __future__ import annotations

import io
import math
import threading
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from rpdstore.atomic import atomic_write
from rpdstore.errors import OutputError
from rpdstore.model import Shape2D

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PlacedDevice", "plot_counts", "plot_robot"]

# 800x600 pixels in a PNG; SVG gets the same 8x6 inch page.
_FIGSIZE = (8.0, 6.0)
_DPI = 100

# rc_context changes matplotlib's process-wide rcParams while it is open; the lock
# keeps two plots rendered at once (threads in a server) from seeing each other's.
_RC_LOCK = threading.Lock()

# The usual device types keep one colour each (tab10); any other type hashes into
# tab20, so a type's colour never depends on which other types are in the picture.
_TYPE_COLOURS = {
    "sonar": "#1f77b4",
    "laser": "#d62728",
    "camera": "#2ca02c",
    "ptu": "#9467bd",
    "gps": "#ff7f0e",
    "imu": "#8c564b",
    "bumper": "#e377c2",
    "odometry": "#7f7f7f",
    "joystick": "#bcbd22",
    "compass": "#17becf",
}
_OTHER_COLOURS = (
    "#aec7e8",
    "#ffbb78",
    "#98df8a",
    "#ff9896",
    "#c5b0d5",
    "#c49c94",
    "#f7b6d2",
    "#c7c7c7",
    "#dbdb8d",
    "#9edae5",
    "#393b79",
    "#637939",
    "#8c6d31",
    "#843c39",
    "#7b4173",
)


@dataclass(frozen=True, slots=True)
class PlacedDevice:
    """A device where it sits on the robot, as :func:`plot_robot` draws it."""

    label: str  # drawn next to the marker, e.g. "3 laser (HAD_LASER:0)"
    type: str  # sonar, laser, camera, ptu, ...
    x: float  # metres, robot frame (x forward, y left)
    y: float
    yaw: float  # degrees, heading in the robot frame (counter-clockwise from +x)
    inferred: bool = False  # position guessed rather than configured: drawn hollow


def type_colour(device_type: str) -> str:
    """The colour (``#rrggbb``) every picture uses for ``device_type``."""
    key = device_type.strip().lower()
    known = _TYPE_COLOURS.get(key)
    if known is not None:
        return known
    return _OTHER_COLOURS[zlib.crc32(key.encode()) % len(_OTHER_COLOURS)]


def plot_robot(
    robot: str, shape: Shape2D | None, devices: Sequence[PlacedDevice], out: Path
) -> None:
    """Draw ``robot`` from above (x forward to the right, y left upwards) into ``out``.

    The footprint polygon, the robot origin with its +x heading, and each device as
    a marker coloured by type with a heading arrow and its label; inferred devices
    are hollow with a dashed arrow.  Raises :class:`OutputError` for a suffix other
    than ``.png``/``.svg`` or a file that cannot be written.
    """
    fmt = _format(out)

    def draw(fig: Figure) -> None:
        _draw_robot(fig, robot, shape, devices)

    atomic_write(out, _render(draw, fmt))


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


def _render(draw: Callable[[Figure], None], fmt: Literal["png", "svg"]) -> bytes:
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
        fig = Figure(figsize=_FIGSIZE, dpi=_DPI, layout="constrained", facecolor="white")
        canvas = FigureCanvasAgg(fig)
        draw(fig)
        canvas.print_figure(buf, format=fmt, dpi=_DPI, facecolor="white", metadata=metadata)
    return buf.getvalue()


def _draw_robot(
    fig: Figure, robot: str, shape: Shape2D | None, devices: Sequence[PlacedDevice]
) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    ax = fig.add_subplot()
    # parse_math=False everywhere a name from the data is drawn: a '$' in a label
    # must stay a dollar sign, not start (or break on) mathtext.
    ax.set_title(robot, parse_math=False)
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.grid(True, color="#dddddd", linewidth=0.5)
    ax.set_axisbelow(True)

    xs: list[float] = [0.0]
    ys: list[float] = [0.0]
    has_shape = shape is not None and len(shape.x) > 0 and len(shape.y) > 0
    if shape is not None and has_shape:
        vertices = list(zip(shape.x, shape.y, strict=True))
        ax.add_patch(
            Polygon(
                vertices,
                closed=True,
                facecolor="#cfd8e3",
                edgecolor="#4a5a70",
                alpha=0.6,
                linewidth=1.2,
            )
        )
        xs += list(shape.x)
        ys += list(shape.y)
    else:
        ax.text(
            0.02,
            0.98,
            "no shape_2D",
            transform=ax.transAxes,
            ha="left",
            va="top",
            color="#888888",
            style="italic",
        )
    xs += [d.x for d in devices]
    ys += [d.y for d in devices]

    xs = [v for v in xs if math.isfinite(v)]
    ys = [v for v in ys if math.isfinite(v)]
    span = max(max(xs) - min(xs), max(ys) - min(ys), 0.5)
    # One arrow length for the whole picture, scaled to the robot.
    arrow = 0.1 * span

    ax.plot([0.0], [0.0], marker="+", markersize=12, color="black", linestyle="none")
    ax.annotate(
        "",
        xy=(2 * arrow, 0.0),
        xytext=(0.0, 0.0),
        arrowprops={"arrowstyle": "-|>", "color": "black", "linewidth": 1.5},
    )

    types: dict[str, str] = {}
    for d in devices:
        colour = types.setdefault(d.type, type_colour(d.type))
        ax.plot(
            [d.x],
            [d.y],
            marker="o",
            markersize=7,
            linestyle="none",
            markeredgecolor=colour,
            markerfacecolor="none" if d.inferred else colour,
            markeredgewidth=1.5,
            zorder=3,
        )
        heading = math.radians(d.yaw)
        ax.annotate(
            "",
            xy=(d.x + arrow * math.cos(heading), d.y + arrow * math.sin(heading)),
            xytext=(d.x, d.y),
            arrowprops={
                "arrowstyle": "->",
                "color": colour,
                "linewidth": 1.2,
                "linestyle": "--" if d.inferred else "-",
                "shrinkA": 0,
                "shrinkB": 0,
            },
        )
        ax.annotate(
            d.label,
            xy=(d.x, d.y),
            xytext=(6, 4),
            textcoords="offset points",
            fontsize=7,
            style="italic" if d.inferred else "normal",
            parse_math=False,
            annotation_clip=False,
        )

    # Room for the arrows all round, and more on the right where labels run.
    pad = 0.15 * span + arrow
    # Widen the data limits, not fix the view: with an equal aspect matplotlib then
    # grows one axis to fill the box (fixed xlim and ylim would be ignored, with a warning).
    ax.update_datalim([(min(xs) - pad, min(ys) - pad), (max(xs) + pad + 0.3 * span, max(ys) + pad)])
    ax.margins(0)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()

    handles = [
        Line2D([], [], marker="+", markersize=10, color="black", linestyle="none", label="origin")
    ]
    handles += [
        Line2D([], [], marker="o", color=c, linestyle="none", label=t)
        for t, c in sorted(types.items())
    ]
    if any(d.inferred for d in devices):
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                linestyle="none",
                markeredgecolor="#555555",
                markerfacecolor="none",
                label="hollow: inferred",
            )
        )
    legend = fig.legend(handles=handles, loc="outside right upper", fontsize=8, frameon=False)
    for text in legend.get_texts():
        text.set_parse_math(False)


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
