"""The key under a top view: scale bar, grid step, the front, one swatch per device
type, and the lines that do not fit on the map (devices off the drawing, labels
by number).  Entries flow left to right in rows; a key with a fixed bottom ends
with "... and N more" instead of running past it."""

from __future__ import annotations

from rpdstore import label_layout as ll
from rpdstore.topview_scene import Group, Item, Line, Poly, Text, mark

KEY_SIZE = 11.0
ROW = 18.0
MARGIN = 8.0
INK = "#1d2330"


class Key:
    def __init__(self, width: float, top: float, bottom: float | None) -> None:
        self.W, self.top, self.limit = width, top, bottom
        self.x, self.y = MARGIN, top
        self.items: list[Item] = []
        self.hidden = 0
        self.full = False

    @property
    def needed(self) -> float:
        """Where the key would end with every entry drawn."""
        return self.y + ROW + 4

    @property
    def bottom(self) -> float:
        return min(self.needed, self.limit) if self.limit is not None else self.needed

    def newline(self) -> None:
        if self.x > MARGIN:
            self.x, self.y = MARGIN, self.y + ROW

    def _room(self, width: float) -> bool:
        """Move to where an entry ``width`` wide goes; False: past the bottom (not drawn)."""
        if self.x > MARGIN and self.x + width > self.W - MARGIN:
            self.newline()
        if self.limit is not None and self.y + 2 * ROW > self.limit:
            self.full = True
        if self.full:
            self.hidden += 1
        return not self.full

    def _advance(self, width: float) -> None:
        self.x += width + 14

    def _fit(self, text: str) -> str:
        """``text``, cut with an ellipsis if wider than the key."""
        room = self.W - 2 * MARGIN - 20
        if ll.text_width(text, KEY_SIZE) <= room:
            return text
        while text and ll.text_width(text + "…", KEY_SIZE) > room:
            text = text[:-1]
        return text + "…"

    def text(self, text: str, fill: str, *, italic: bool = False, cls: str = "key") -> None:
        text = self._fit(text)
        width = ll.text_width(text, KEY_SIZE)
        if self._room(width):
            self.items.append(
                Text(self.x, self.y + 13, text, KEY_SIZE, fill, italic=italic, cls=cls)
            )
        self._advance(width)

    def scale_bar(self, length: float, px: float, label: str) -> None:
        width = px + 6 + ll.text_width(label, KEY_SIZE)
        if self._room(width):
            x, y = self.x, self.y + 9
            bar: tuple[Item, ...] = (
                Line(x, y, x + px, y, INK, 2.0, cls="bar"),
                Line(x, y - 4, x, y + 4, INK, 1.5),
                Line(x + px, y - 4, x + px, y + 4, INK, 1.5),
                Text(x + px + 6, self.y + 13, label, KEY_SIZE, INK, cls="key"),
            )
            attrs = (("length", repr(length)), ("px", f"{px:.1f}"))
            self.items.append(Group("scalebar", bar, attrs, f"scale: {label}"))
        self._advance(width)

    def front(self) -> None:
        label = "front (+x)"
        width = 16 + ll.text_width(label, KEY_SIZE)
        if self._room(width):
            x, y = self.x, self.y + 9
            wedge = Poly(((x, y - 5), (x + 10, y), (x, y + 5)), INK, INK, 1.0, cls="front")
            self.items.append(Text(x + 16, self.y + 13, label, KEY_SIZE, INK, cls="key"))
            self.items.append(wedge)
        self._advance(width)

    def swatch(self, label: str, shape: str, colour: str, *, hollow: bool = False) -> None:
        label = self._fit(label)
        width = 16 + ll.text_width(label, KEY_SIZE)
        if self._room(width):
            x, y = self.x, self.y + 9
            fill = "none" if hollow else colour
            sw = mark(shape, x + 5, y, 4.5, fill, colour, 1.5)
            text = Text(x + 16, self.y + 13, label, KEY_SIZE, INK, cls="key legend")
            self.items.append(Group("legend-type", (sw, text), (("type", label),)))
        self._advance(width)

    def group(self) -> Group:
        items = list(self.items)
        if self.hidden:
            y = self.y if self.limit is None else min(self.y, self.limit - ROW)
            more = f"… and {self.hidden} more (see the device table)"
            items.append(Text(MARGIN, y + 13, self._fit(more), KEY_SIZE, "#667085", cls="key"))
        return Group("key", tuple(items))
