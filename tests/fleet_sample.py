"""Synthetic fleets for the fleet-table tests: many small robots, written in one import.

The robots go through the store's own bulk write (``pipeline.write_import``, the
import's write half) from an in-memory fleet, not a file: 20,000 robots take
about a second and a half.  Robot ``i`` is named ``{prefix}{i:05d}``; its model
cycles through :data:`MODELS` (``""``: no model parameter); every robot has a
laser (``HAD_LASER:0``), one in three two sonars (``HAD_SONAR:0``, ``:1``), one
in seven a GPS.
"""

from __future__ import annotations

from rpdstore.db.load import Source
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, Robot
from rpdstore.pipeline import ReadFile, write_import
from rpdstore.store import Store

MODELS = ("PatrolBot", "Pioneer3", "SENA", "Rhino", "")
SHAPE = "[ -0.3 -0.3 0.3 0.3; -0.2 0.2 0.2 -0.2 ]"


def robot(i: int, prefix: str) -> Robot:
    model = MODELS[i % len(MODELS)]
    params = [GlobalParam("shape_2D", SHAPE), GlobalParam("max_speed", "1.0")]
    if model:
        params.insert(1, GlobalParam("model", model))
    settings = [ModuleSettings("HAD_LASER", "0", "[laser]\npose_x = 0.1\n")]
    if i % 3 == 0:
        settings += [
            ModuleSettings("HAD_SONAR", "0", "[sonar]\npose_x = 0.2\n"),
            ModuleSettings("HAD_SONAR", "1", "[sonar]\npose_x = -0.2\n"),
        ]
    if i % 7 == 0:
        settings.append(ModuleSettings("HAD_GPS", "0", "[gps]\nbaud_rate = 4800\n"))
    return Robot(f"{prefix}{i:05d}", tuple(params), tuple(settings))


def grow(store: Store, n: int, prefix: str = "B") -> list[str]:
    """Add ``n`` synthetic robots to ``store`` in one changeset; their names."""
    robots = tuple(robot(i, prefix) for i in range(n))
    source = Source(f"synthetic-{prefix}", "0" * 64, "xml")
    read = ReadFile(source.path, source.path, source, 0, Fleet(robots))
    write_import(store.engine(write=True), read, durable=False)
    return [r.name for r in robots]
