"""The RPD domain as plain frozen dataclasses (no lxml, no SQLAlchemy here).

Strings are real Unicode text: the mapping decodes each robot's bytes with the
robot's ``encoding`` (see ``rpdstore.importers.csimpledb.mapping``) and the
exporter encodes them back with the same codec, so the bytes round-trip.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

#: Codecs a robot's or opaque table's bytes may be decoded with, tried in order.
#: Each is a bijection on the byte strings it accepts, so decode→encode is exact.
ENCODINGS = ("utf-8", "cp1252", "latin-1")


# GlobalParam and ModuleSettings are named tuples rather than frozen dataclasses:
# a large fleet has 10^5-10^6 of them and tuple construction is several times
# cheaper (import and export time).  Both are just as immutable and typed.


class GlobalParam(NamedTuple):
    """One record of ``<robot>:global_params``; duplicates are kept in order."""

    name: str
    value: str


class ModuleSettings(NamedTuple):
    """The ``config`` text of table ``<robot>:<module>:<alias>``, byte for byte."""

    module: str
    alias: str
    config: str


@dataclass(frozen=True, slots=True)
class Robot:
    """One RPD: a name from ``RPD_list``, its global parameters and module settings."""

    name: str
    params: tuple[GlobalParam, ...] = ()
    settings: tuple[ModuleSettings, ...] = ()
    encoding: str = "utf-8"


@dataclass(frozen=True, slots=True)
class OpaqueTable:
    """A table the mapping does not interpret, kept verbatim.

    ``robot`` names the robot whose prefix the table carries, if any: it travels
    (and is replaced) with that robot.
    """

    name: str
    fields: tuple[str, ...]
    records: tuple[tuple[str, ...], ...]
    encoding: str = "utf-8"
    robot: str | None = None


@dataclass(frozen=True, slots=True)
class Fleet:
    """Everything one legacy file (or one export) holds, in domain terms."""

    robots: tuple[Robot, ...] = ()
    selected: str | None = None
    opaque: tuple[OpaqueTable, ...] = ()
    warnings: tuple[str, ...] = field(default=(), compare=False)

    def bound(self) -> dict[str, tuple[OpaqueTable, ...]]:
        """Robot name -> the opaque tables travelling with it, in order."""
        out: dict[str, list[OpaqueTable]] = {}
        for o in self.opaque:
            if o.robot is not None:
                out.setdefault(o.robot, []).append(o)
        return {robot: tuple(tables) for robot, tables in out.items()}


@dataclass(frozen=True, slots=True)
class Shape2D:
    """A robot's 2D footprint: polygon vertices ``(x[i], y[i])`` in metres."""

    x: tuple[float, ...]
    y: tuple[float, ...]
