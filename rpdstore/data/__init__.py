"""Data shipped with rpdstore: a sample RPD database (MRPT's own saveAsXML output)."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def sample_path() -> Path:
    """The bundled sample ``roboticPlatformDescriptors.db``: 4 robots, Picasso selected."""
    return Path(str(files("rpdstore.data") / "sample.db"))
