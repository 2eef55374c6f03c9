"""Label placement for pictures: text boxes estimated from the font size and the
characters, placed greedily around their anchors so that no two overlap.

Deterministic (no randomness, no font files): the boxes come from DejaVu Sans'
advance widths, the font the pictures ask for first, rounded up; a narrower
fallback font only leaves more room between labels.  Each label tries positions
all round its anchor, nearest first (then a leader line joins it to its anchor);
when its text fits nowhere, its short form (a device's number) is tried; when
that does not fit either, it is left to the caller's legend.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

#: DejaVu Sans advance widths, in em (rounded up to the hundredth).
_WIDTHS: dict[str, float] = {
    **dict.fromkeys("0123456789", 0.64),
    **dict(
        zip(
            "abcdefghijklmnopqrstuvwxyz",
            (
                0.62,
                0.64,
                0.56,
                0.64,
                0.62,
                0.36,
                0.64,
                0.64,
                0.28,
                0.28,
                0.58,
                0.28,
                0.98,
                0.64,
                0.62,
                0.64,
                0.64,
                0.42,
                0.53,
                0.40,
                0.64,
                0.60,
                0.82,
                0.60,
                0.60,
                0.53,
            ),
            strict=True,
        )
    ),
    **dict.fromkeys("ABCDEFGHJKLNOPQRSTUVXYZ", 0.78),
    "I": 0.30,
    "M": 0.87,
    "W": 0.99,
    " ": 0.32,
    ".": 0.32,
    ",": 0.32,
    ":": 0.34,
    ";": 0.34,
    "(": 0.40,
    ")": 0.40,
    "[": 0.40,
    "]": 0.40,
    "-": 0.37,
    "_": 0.50,
    "'": 0.28,
    "|": 0.34,
    "/": 0.34,
    "×": 0.84,
    "°": 0.50,
}
#: Any other character (wide on purpose: CJK and symbols are wider still, but rare).
_OTHER = 0.84
#: A text's box: ascent above the baseline and the line's height, in em.
ASCENT = 0.95
LINE = 1.2
#: The gap kept between two labels, and between a label and anything else, in px.
GAP = 1.5


def text_width(text: str, size: float) -> float:
    """The width of ``text`` at ``size`` px, at least what DejaVu Sans draws."""
    return size * sum(_WIDTHS.get(c, _OTHER) for c in text)


@dataclass(frozen=True, slots=True)
class Box:
    x0: float
    y0: float
    x1: float
    y1: float

    def overlaps(self, o: Box, gap: float = 0.0) -> bool:
        return (
            self.x0 < o.x1 + gap
            and o.x0 < self.x1 + gap
            and self.y0 < o.y1 + gap
            and o.y0 < self.y1 + gap
        )

    def within(self, o: Box) -> bool:
        return self.x0 >= o.x0 and self.y0 >= o.y0 and self.x1 <= o.x1 and self.y1 <= o.y1

    def grow(self, d: float) -> Box:
        return Box(self.x0 - d, self.y0 - d, self.x1 + d, self.y1 + d)


def text_box(x: float, baseline: float, text: str, size: float) -> Box:
    """The box of ``text`` drawn from ``x`` on ``baseline`` (text-anchor start)."""
    top = baseline - ASCENT * size
    return Box(x, top, x + text_width(text, size), top + LINE * size)


Segment = tuple[float, float, float, float]


def segment_hits(b: Box, s: Segment) -> bool:
    """Whether segment ``s`` passes through box ``b`` (Liang-Barsky clipping)."""
    x1, y1, x2, y2 = s
    dx, dy = x2 - x1, y2 - y1
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, x1 - b.x0), (dx, b.x1 - x1), (-dy, y1 - b.y0), (dy, b.y1 - y1)):
        if p == 0:
            if q < 0:
                return False
            continue
        t = q / p
        if p < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
        if t0 > t1:
            return False
    return True


@dataclass(frozen=True, slots=True)
class Want:
    """A label to place: ``texts`` (best first) near the anchor ``(x, y)``.

    ``radius``: what the anchor's mark covers; ``toward``: the preferred direction
    (radians, counter-clockwise from +x, y up as on the robot); ``owner``: the
    obstacles that are the label's own mark (a leader may start on them).
    """

    x: float
    y: float
    radius: float
    texts: tuple[str, ...]
    size: float
    toward: float = 0.0
    owner: int = -1


@dataclass(frozen=True, slots=True)
class Placed:
    text: str
    which: int  # index in Want.texts: 0 the full text, 1 its short form
    x: float  # where the text starts
    baseline: float
    box: Box
    leader: Segment | None  # from the anchor's mark to the box, when placed apart


#: How far from its mark a label may sit, in px beyond the mark: near first.
RINGS = (2.0, 10.0, 22.0, 38.0, 60.0, 90.0)
DIRECTIONS = 16
_CELL = 48.0


class _Index:
    """Boxes and segments bucketed on a grid, to test a candidate against its neighbours only."""

    def __init__(self) -> None:
        self.cells: dict[tuple[int, int], list[int]] = {}
        self.boxes: list[tuple[Box, int]] = []
        self.segments: list[tuple[Segment, int]] = []
        self.seg_cells: dict[tuple[int, int], list[int]] = {}

    @staticmethod
    def _span(b: Box) -> Iterator[tuple[int, int]]:
        for i in range(math.floor(b.x0 / _CELL), math.floor(b.x1 / _CELL) + 1):
            for j in range(math.floor(b.y0 / _CELL), math.floor(b.y1 / _CELL) + 1):
                yield i, j

    def add_box(self, b: Box, owner: int) -> None:
        self.boxes.append((b, owner))
        for c in self._span(b):
            self.cells.setdefault(c, []).append(len(self.boxes) - 1)

    def add_segment(self, s: Segment, owner: int) -> None:
        self.segments.append((s, owner))
        b = Box(min(s[0], s[2]), min(s[1], s[3]), max(s[0], s[2]), max(s[1], s[3]))
        for c in self._span(b):
            self.seg_cells.setdefault(c, []).append(len(self.segments) - 1)

    def box_free(self, b: Box) -> bool:
        grown = b.grow(GAP)
        seen: set[int] = set()
        for c in self._span(grown):
            for k in self.cells.get(c, ()):
                if k not in seen:
                    seen.add(k)
                    if self.boxes[k][0].overlaps(b, GAP):
                        return False
            for k in self.seg_cells.get(c, ()):
                if segment_hits(grown, self.segments[k][0]):
                    return False
        return True

    def segment_free(self, s: Segment, owner: int) -> bool:
        b = Box(min(s[0], s[2]), min(s[1], s[3]), max(s[0], s[2]), max(s[1], s[3]))
        for c in self._span(b):
            for k in self.cells.get(c, ()):
                box, who = self.boxes[k]
                if who != owner and segment_hits(box, s):
                    return False
        return True


def _candidates(w: Want, width: float, height: float) -> Iterator[tuple[float, float, bool]]:
    """Top-left corners of the text's box all round the anchor, nearest first; and
    whether the box sits apart (then a leader joins it to its anchor)."""
    step = 2 * math.pi / DIRECTIONS
    angles = [w.toward]
    for k in range(1, DIRECTIONS // 2 + 1):
        angles += [w.toward + k * step, w.toward - k * step]
    angles = angles[:DIRECTIONS]
    for ring, gap in enumerate(RINGS):
        d = w.radius + gap
        for a in angles:
            c, s = math.cos(a), math.sin(a)
            # The box touches the ring on the side facing the anchor: right of it
            # when the direction is east, centred over it when north, and in between.
            cx = w.x + d * c + width / 2 * max(-1.0, min(1.0, 2 * c))
            cy = w.y - d * s - height / 2 * max(-1.0, min(1.0, 2 * s))
            yield cx - width / 2, cy - height / 2, ring > 1


def _leader(w: Want, b: Box) -> Segment:
    """From the anchor's mark to the nearest point of the box."""
    nx, ny = min(max(w.x, b.x0), b.x1), min(max(w.y, b.y0), b.y1)
    d = math.hypot(nx - w.x, ny - w.y) or 1.0
    r = min(w.radius + 1, d)
    return (w.x + (nx - w.x) * r / d, w.y + (ny - w.y) * r / d, nx, ny)


def place(
    wants: Sequence[Want],
    bounds: Box,
    obstacles: Sequence[tuple[Box, int]] = (),
    segments: Sequence[tuple[Segment, int]] = (),
) -> list[Placed | None]:
    """Place each label of ``wants``, in that order (the first ones get the best spots).

    No two labels overlap, none covers an obstacle (marks: ``(box, owner)``) or crosses a
    segment (heading ticks), and all lie inside ``bounds``.  None: the label fits nowhere.
    """
    index = _Index()
    for b, owner in obstacles:
        index.add_box(b, owner)
    for s, owner in segments:
        index.add_segment(s, owner)
    out: list[Placed | None] = []
    for w in wants:
        out.append(_place_one(w, bounds, index))
    return out


def _place_one(w: Want, bounds: Box, index: _Index) -> Placed | None:
    height = LINE * w.size
    for which, text in enumerate(w.texts):
        width = text_width(text, w.size)
        for x, y, apart in _candidates(w, width, height):
            b = Box(x, y, x + width, y + height)
            if not b.within(bounds) or not index.box_free(b):
                continue
            leader = _leader(w, b) if apart else None
            if leader is not None and not index.segment_free(leader, w.owner):
                continue
            index.add_box(b, -2)
            if leader is not None:
                index.add_segment(leader, -2)
            return Placed(text, which, x, y + ASCENT * w.size, b, leader)
    return None
