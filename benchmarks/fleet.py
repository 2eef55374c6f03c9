"""A deterministic synthetic robot fleet, written as MRPT's ``saveAsXML`` writes it.

usage: fleet.py N OUT [--seed S] [--prefix P]

The benchmarks generate their own data with this module: ``N`` robots named
``R00000``…, an ``RPD_list``, a ``selected_RPD`` (the first robot), and per
robot a ``<robot>:global_params`` table (``shape_2D``, ``max_speed``,
``model``) and about ten ``<robot>:<module>:<alias>`` tables, each holding a
multi-line ``.ini`` block.  Modules with aliases (``HAD_SONAR`` up to 8,
``HAD_IR`` up to 4, …) get several tables; each module is missing from ~15 %
of robots.  The same ``(n, seed, prefix)`` always gives the same bytes.

The file is written with rpdstore's own XML writer, which reproduces MRPT's
layout byte for byte: UTF-8 BOM, ``<?xml version="1.0" encoding="utf-8"?>``,
one TAB per level, LF only, tables in bytewise-sorted name order.  At 20,000
robots it is about 72 MB.
"""

from __future__ import annotations

import argparse
import random
import time
from pathlib import Path
from typing import Final

from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.writer import write_xml
from rpdstore.store import open_store

#: (module, most aliases, ini section, keys of the section)
MODULES: Final[tuple[tuple[str, int, str, tuple[str, ...]], ...]] = (
    ("HAD_GPS", 1, "gps", ("COM_port", "baud_rate", "protocol")),
    ("HAD_SONAR", 8, "sonar", ("pose_x", "pose_y", "pose_yaw", "max_range", "beam_width")),
    ("HAD_LASER", 2, "laser", ("COM_port", "pose_x", "pose_y", "pose_z", "fov_deg", "resolution")),
    ("HAD_CAMERA", 3, "camera", ("device", "width", "height", "fps", "focal_length")),
    ("HAD_PTU", 1, "ptu", ("COM_port", "pan_min", "pan_max", "tilt_min", "tilt_max")),
    ("HAD_BASE", 1, "base", ("wheel_radius", "wheel_base", "max_v", "max_w")),
    ("HAD_IR", 4, "infrared", ("pose_x", "pose_y", "max_range")),
    ("NAV_REACTIVE", 1, "nav", ("robot_radius", "max_v", "max_w", "holonomic")),
)
MODELS: Final = ("PatrolBot", "Pioneer3", "SENA", "Rhino")
#: Probability that a robot lacks a given module.
MISSING: Final = 0.15


def _row(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.2f}" for v in values)


def robot_names(n: int, prefix: str = "R") -> list[str]:
    return [f"{prefix}{i:05d}" for i in range(n)]


def fleet_tables(n: int, seed: int = 1, prefix: str = "R") -> list[LegacyTable]:
    """The fleet's tables, in generation order (the document sorts them)."""
    if n < 1:
        raise ValueError(f"a fleet needs at least one robot, not {n}")
    rnd = random.Random(seed)
    robots = robot_names(n, prefix)
    tables = [
        LegacyTable("RPD_list", ("robot_name",), tuple((r,) for r in robots)),
        LegacyTable("selected_RPD", ("selected_robot",), ((robots[0],),)),
    ]
    for r in robots:
        # The draws happen in a fixed order: that order is what makes the data.
        w, length = rnd.uniform(0.2, 0.5), rnd.uniform(0.2, 0.6)
        xs, ys = (-length, -length, length, length), (-w, w, w, -w)
        shape = f"[ {_row(xs)}; {_row(ys)} ]"
        speed = f"{rnd.uniform(0.3, 1.5):.2f}"
        model = rnd.choice(MODELS)
        params = (("shape_2D", shape), ("max_speed", speed), ("model", model))
        tables.append(LegacyTable(f"{r}:global_params", ("param", "value"), params))
        for module, max_alias, section, keys in MODULES:
            if rnd.random() < MISSING:
                continue
            for alias in range(rnd.randint(1, max_alias)):
                lines = [f"// Configuration block for {module} alias {alias}", f"[{section}]"]
                lines += [f"{k} = {round(rnd.uniform(-5, 500), 3)}" for k in keys]
                tables.append(
                    LegacyTable(f"{r}:{module}:{alias}", ("config",), (("\n".join(lines),),))
                )
    return tables


def fleet_document(n: int, seed: int = 1, prefix: str = "R") -> LegacyDocument:
    """The fleet as a document: tables in MRPT's (bytewise) map order."""
    return LegacyDocument.from_tables(fleet_tables(n, seed, prefix))


def fleet_xml(n: int, seed: int = 1, prefix: str = "R") -> bytes:
    """The bytes of the fleet's XML file."""
    return write_xml(fleet_document(n, seed, prefix))


def write_fleet(path: str | Path, n: int, seed: int = 1, prefix: str = "R") -> int:
    """Write the fleet's XML file to ``path``; returns its size in bytes."""
    data = fleet_xml(n, seed, prefix)
    Path(path).write_bytes(data)
    return len(data)


def make_store(db: str | Path, n: int, xml: str | Path, seed: int = 1) -> float:
    """Write the fleet to ``xml`` and import it into a fresh store ``db``; the import's seconds."""
    write_fleet(xml, n, seed)
    t = time.perf_counter()
    with open_store(db) as store:
        store.import_file(xml)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description="Write a synthetic fleet as MRPT XML.")
    ap.add_argument("n", type=int, help="number of robots")
    ap.add_argument("out", type=Path, help="XML file to write")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--prefix", default="R")
    args = ap.parse_args()
    size = write_fleet(args.out, args.n, args.seed, args.prefix)
    print(f"{args.out}: {args.n} robots, {size:,} bytes")


if __name__ == "__main__":
    main()
