"""A deterministic fleet shaped as copied descriptors really are: profiles waiting to be found.

usage: layered_fleet.py N OUT [--seed S]

Where ``fleet.py`` draws every value at random, here each robot is a copy of its
model's descriptor, adjusted for its site: ``N`` robots ``R00000``… of 4 models
and 10 sites.  Each model has a fixed set of module tables (``fleet.MODULES``,
1 or 2 aliases each: 8 to 12 tables) with fixed values, each a multi-line
``.ini`` text with a comment line and a ``[section]``; each site has its own
``HAD_GPS`` ``COM_port`` and a ``map_file`` parameter.  Parameters, in order:
``model``, ``shape_2D`` (the model's footprint), ``site``, ``map_file``,
``max_speed`` (per robot, random).  About 3 % of the robots drift in one or two
keys of one table and about 1 % have a table of their own.  The same
``(n, seed)`` always gives the same fleet (``profile extract`` tests and
benchmarks use it).
"""

from __future__ import annotations

import argparse
import random
from pathlib import Path
from typing import Final

from fleet import MODELS, MODULES

from rpdstore.importers.csimpledb.mapping import fleet_to_document
from rpdstore.importers.csimpledb.writer import write_xml
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, Robot

SITES: Final = (
    "lab-1", "lab-2", "lab-3", "hall-A", "hall-B",
    "warehouse-1", "warehouse-2", "dock", "campus-N", "campus-S",
)  # fmt: skip
DRIFT: Final = 0.03
EXTRA: Final = 0.01

#: (module, alias, section, [(key, value)]) of one model's tables.
Table = tuple[str, str, str, list[tuple[str, str]]]


def _text(model: str, module: str, alias: str, section: str, keys: list[tuple[str, str]]) -> str:
    lines = [f"// {module} alias {alias} of a {model}, as shipped", f"[{section}]"]
    return "\n".join(lines + [f"{k} = {v}" for k, v in keys]) + "\n"


def _model_tables(rnd: random.Random) -> list[Table]:
    out: list[Table] = []
    for module, max_alias, section, keys in MODULES:
        for alias in range(rnd.randint(1, min(max_alias, 2))):
            values = [(k, f"{round(rnd.uniform(-5, 500), 3)}") for k in keys]
            out.append((module, str(alias), section, values))
    return out


def _shape(rnd: random.Random) -> str:
    w, length = rnd.uniform(0.2, 0.5), rnd.uniform(0.2, 0.6)
    xs, ys = (-length, -length, length, length), (-w, w, w, -w)
    return "[ " + " ".join(f"{v:.2f}" for v in xs) + "; " + " ".join(f"{v:.2f}" for v in ys) + " ]"


def layered_fleet(n: int, seed: int = 1) -> Fleet:
    """``n`` robots as the module doc says; the first is the selected one.  Equal to
    what importing :func:`layered_fleet_xml` gives (``read_fleet``)."""
    if n < 1:
        raise ValueError(f"a fleet needs at least one robot, not {n}")
    rnd = random.Random(seed)
    models = {m: (_shape(rnd), _model_tables(rnd)) for m in MODELS}
    ports = {s: f"/dev/ttyUSB{i}" if i % 2 else f"COM{i + 3}" for i, s in enumerate(SITES)}
    robots = []
    for i in range(n):
        model, site = rnd.choice(MODELS), rnd.choice(SITES)
        shape, tables = models[model]
        params = (
            GlobalParam("model", model),
            GlobalParam("shape_2D", shape),
            GlobalParam("site", site),
            GlobalParam("map_file", f"maps/{site}.gridmap"),
            GlobalParam("max_speed", f"{rnd.uniform(0.3, 1.5):.2f}"),
        )
        drift = rnd.randrange(len(tables)) if rnd.random() < DRIFT else -1
        settings = []
        for t, (module, alias, section, keys) in enumerate(tables):
            if module == "HAD_GPS":
                keys = [(k, ports[site] if k == "COM_port" else v) for k, v in keys]
            if t == drift:
                keys = list(keys)
                for j in rnd.sample(range(len(keys)), rnd.randint(1, min(2, len(keys)))):
                    keys[j] = (keys[j][0], f"{round(rnd.uniform(-5, 500), 3)}")
            settings.append(
                ModuleSettings(module, alias, _text(model, module, alias, section, keys))
            )
        if rnd.random() < EXTRA:
            keys = [("serial", f"SN-{i:05d}"), ("rate_hz", str(rnd.randint(1, 50)))]
            settings.append(
                ModuleSettings(
                    "HAD_THERMAL", "0", _text(model, "HAD_THERMAL", "0", "thermal", keys)
                )
            )
        # In the file's (bytewise) table order, so the fleet is what importing it gives.
        settings.sort(key=lambda s: f"{s.module}:{s.alias}".encode())
        robots.append(Robot(f"R{i:05d}", params, tuple(settings)))
    return Fleet(tuple(robots), robots[0].name)


def layered_fleet_xml(n: int, seed: int = 1) -> bytes:
    """The fleet as the legacy XML file MRPT's ``saveAsXML`` writes (rpdstore's writer)."""
    return write_xml(fleet_to_document(layered_fleet(n, seed)))


def main() -> None:
    ap = argparse.ArgumentParser(description="Write a layered synthetic fleet as MRPT XML.")
    ap.add_argument("n", type=int, help="number of robots")
    ap.add_argument("out", type=Path, help="XML file to write")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    data = layered_fleet_xml(args.n, args.seed)
    args.out.write_bytes(data)
    print(f"{args.out}: {args.n} robots, {len(data):,} bytes")


if __name__ == "__main__":
    main()
