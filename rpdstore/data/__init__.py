"""Data shipped with rpdstore: sample RPD databases.

``sample.db`` is MRPT's own ``saveAsXML`` output (4 robots); ``devices.db`` a fleet with
``RPD_logical_devices`` tables (written by rpdstore, see tests/devices_sample.py).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def sample_path() -> Path:
    """The bundled sample ``roboticPlatformDescriptors.db``: 4 robots, Picasso selected."""
    return Path(str(files("rpdstore.data") / "sample.db"))


def devices_sample_path() -> Path:
    """The bundled device sample: 4 robots, 2 with RPD_logical_devices tables, Guide selected."""
    return Path(str(files("rpdstore.data") / "devices.db"))
