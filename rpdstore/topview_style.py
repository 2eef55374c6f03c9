"""How each device type looks in every picture: one colour and one mark shape per type.

The usual types keep theirs; any other type hashes into the rest, so a type's look
never depends on which other types are in the picture (the key, the editor and
``rpdstore plot`` agree, and so do two robots' pictures).
"""

from __future__ import annotations

import zlib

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
SHAPES = ("circle", "square", "diamond", "triangle", "triangle-down", "pentagon", "hexagon")
_TYPE_SHAPES = {
    "sonar": "circle",
    "laser": "diamond",
    "camera": "square",
    "ptu": "triangle",
    "gps": "pentagon",
    "imu": "hexagon",
    "bumper": "triangle-down",
    "odometry": "hexagon",
    "joystick": "square",
    "compass": "diamond",
}


def type_colour(device_type: str) -> str:
    """The colour (``#rrggbb``) every picture uses for ``device_type``."""
    key = device_type.strip().lower()
    known = _TYPE_COLOURS.get(key)
    if known is not None:
        return known
    return _OTHER_COLOURS[zlib.crc32(key.encode()) % len(_OTHER_COLOURS)]


def type_shape(device_type: str) -> str:
    """The mark (one of :data:`SHAPES`) every picture uses for ``device_type``."""
    key = device_type.strip().lower()
    return _TYPE_SHAPES.get(key) or SHAPES[zlib.crc32(key.encode()) % len(SHAPES)]
