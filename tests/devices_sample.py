"""The bundled device sample ``rpdstore/data/devices.db``, as code (rebuild: run this file).

Four robots: Guide (a pan-tilt camera on its base, a laser, two sonars),
Porter (a three-joint arm carrying a wrist camera, a free parameter
``payload_kg``), and Scout and Scout2 with no device table (their inventories
are inferred from their HAD_* modules).  Written with rpdstore's MRPT-layout
writer; ``test_devices.py`` checks the shipped file is exactly this.
"""

from __future__ import annotations

from pathlib import Path

from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.writer import write_xml


def cfg(*lines: str) -> str:
    return "\n".join(lines)


DEV_FIELDS = (
    "id",
    "type",
    "chaining",
    "base",
    "x",
    "y",
    "z",
    "yaw",
    "pitch",
    "roll",
    "joint",
    "module",
    "alias",
    "label",
)
TABLES = [
    LegacyTable("RPD_list", ("robot_name",), (("Guide",), ("Porter",), ("Scout",), ("Scout2",))),
    LegacyTable("selected_RPD", ("selected_robot",), (("Guide",),)),
    LegacyTable(
        "Guide:global_params",
        ("param", "value"),
        (
            ("shape_2D", "[ -0.30 -0.30 0.35 0.35; -0.25 0.25 0.25 -0.25 ]"),
            ("model", "PatrolBot"),
            ("robot_description", "Museum guide with a pan-tilt camera"),
        ),
    ),
    LegacyTable(
        "Guide:RPD_logical_devices",
        DEV_FIELDS,
        (
            (
                "1",
                "mobile_base",
                "1",
                "",
                "0",
                "0",
                "0",
                "0",
                "0",
                "0",
                "",
                "HAD_BASE",
                "0",
                "base",
            ),
            (
                "2",
                "laser",
                "0",
                "1",
                "0.25",
                "0",
                "0.30",
                "0",
                "0",
                "0",
                "",
                "HAD_LASER",
                "0",
                "front laser",
            ),
            (
                "3",
                "ptu",
                "1",
                "1",
                "0.10",
                "0",
                "1.10",
                "0",
                "0",
                "0",
                "yaw",
                "HAD_PTU",
                "0",
                "pan",
            ),
            (
                "4",
                "ptu",
                "1",
                "3",
                "0",
                "0",
                "0.08",
                "0",
                "0",
                "0",
                "pitch",
                "HAD_PTU",
                "0",
                "tilt",
            ),
            (
                "5",
                "camera",
                "0",
                "4",
                "0.05",
                "0",
                "0",
                "0",
                "0",
                "0",
                "",
                "HAD_CAMERA",
                "0",
                "head camera",
            ),
            (
                "6",
                "sonar",
                "0",
                "1",
                "0.30",
                "0.20",
                "0.20",
                "30",
                "0",
                "0",
                "",
                "HAD_SONAR",
                "0",
                "front-left",
            ),
            (
                "7",
                "sonar",
                "0",
                "1",
                "0.30",
                "-0.20",
                "0.20",
                "-30",
                "0",
                "0",
                "",
                "HAD_SONAR",
                "1",
                "front-right",
            ),
        ),
    ),
    LegacyTable(
        "Guide:HAD_BASE:0", ("config",), ((cfg("[base]", "COM_port = COM1", "wheel_base = 0.40"),),)
    ),
    LegacyTable(
        "Guide:HAD_LASER:0",
        ("config",),
        ((cfg("// SICK LMS-200", "[laser]", "COM_port = COM3", "baud_rate = 38400"),),),
    ),
    LegacyTable(
        "Guide:HAD_PTU:0",
        ("config",),
        (
            (
                cfg(
                    "[ptu]",
                    "COM_port = COM4",
                    "baud_rate = 9600",
                    "pan_min = -160",
                    "pan_max = 160",
                ),
            ),
        ),
    ),
    LegacyTable(
        "Guide:HAD_CAMERA:0",
        ("config",),
        ((cfg("[camera]", "device = /dev/video0", "width = 640", "height = 480"),),),
    ),
    LegacyTable(
        "Guide:HAD_SONAR:0", ("config",), ((cfg("[sonar]", "COM_port = COM5", "max_range = 3.0"),),)
    ),
    LegacyTable(
        "Guide:HAD_SONAR:1", ("config",), ((cfg("[sonar]", "COM_port = COM6", "max_range = 3.0"),),)
    ),
    LegacyTable(
        "Guide:HAD_GPS:0",
        ("config",),
        ((cfg("[gps]", "COM_port = COM2", "baud_rate = 4800 // NMEA"),),),
    ),
    LegacyTable(
        "Porter:global_params",
        ("param", "value"),
        (("shape_2D", "[ -0.40 -0.40 0.40 0.40; -0.30 0.30 0.30 -0.30 ]"), ("model", "Rhino")),
    ),
    LegacyTable(
        "Porter:RPD_logical_devices",
        (*DEV_FIELDS, "payload_kg"),
        (
            (
                "1",
                "arm",
                "1",
                "",
                "0.20",
                "0",
                "0.50",
                "0",
                "0",
                "0",
                "yaw",
                "HAD_ARM",
                "0",
                "shoulder yaw",
                "5",
            ),
            (
                "2",
                "arm",
                "1",
                "1",
                "0",
                "0",
                "0.10",
                "0",
                "0",
                "0",
                "pitch",
                "HAD_ARM",
                "0",
                "shoulder pitch",
                "",
            ),
            (
                "3",
                "arm",
                "1",
                "2",
                "0.40",
                "0",
                "0",
                "0",
                "0",
                "0",
                "pitch",
                "HAD_ARM",
                "0",
                "elbow",
                "",
            ),
            (
                "4",
                "camera",
                "0",
                "3",
                "0.30",
                "0",
                "0",
                "0",
                "0",
                "0",
                "",
                "HAD_CAMERA",
                "0",
                "wrist camera",
                "",
            ),
            (
                "5",
                "laser",
                "0",
                "",
                "0.40",
                "0",
                "0.25",
                "0",
                "0",
                "0",
                "",
                "HAD_LASER",
                "0",
                "front laser",
                "",
            ),
        ),
    ),
    LegacyTable(
        "Porter:HAD_ARM:0", ("config",), ((cfg("[arm]", "COM_port = COM7", "joints = 3"),),)
    ),
    LegacyTable(
        "Porter:HAD_CAMERA:0",
        ("config",),
        ((cfg("[camera]", "device = /dev/video1", "width = 1280", "height = 720"),),),
    ),
    LegacyTable(
        "Porter:HAD_LASER:0",
        ("config",),
        ((cfg("[laser]", "COM_port = COM3", "baud_rate = 38400"),),),
    ),
    LegacyTable(
        "Porter:HAD_GPS:0", ("config",), ((cfg("[gps]", "COM_port = COM2", "baud_rate = 9600"),),)
    ),
    LegacyTable(
        "Scout:global_params",
        ("param", "value"),
        (("shape_2D", "[ -0.20 -0.20 0.20 0.20; -0.15 0.15 0.15 -0.15 ]"), ("model", "PatrolBot")),
    ),
    LegacyTable(
        "Scout:HAD_LASER:0",
        ("config",),
        (
            (
                cfg(
                    "[laser]",
                    "COM_port = COM3",
                    "baud_rate = 38400",
                    "pose_x = 0.15",
                    "pose_z = 0.20",
                ),
            ),
        ),
    ),
    LegacyTable(
        "Scout:HAD_SONAR:0",
        ("config",),
        ((cfg("[sonar]", "pose_x = 0.18", "pose_y = 0.10", "pose_yaw = 45"),),),
    ),
    LegacyTable(
        "Scout:HAD_SONAR:1",
        ("config",),
        ((cfg("[sonar]", "pose_x = 0.18", "pose_y = -0.10", "pose_yaw = -45"),),),
    ),
    LegacyTable(
        "Scout:HAD_GPS:0", ("config",), ((cfg("[gps]", "COM_port = COM2", "baud_rate = 4800"),),)
    ),
    LegacyTable(
        "Scout2:global_params",
        ("param", "value"),
        (("shape_2D", "[ -0.20 -0.20 0.20 0.20; -0.15 0.15 0.15 -0.15 ]"), ("model", "PatrolBot")),
    ),
    LegacyTable(
        "Scout2:HAD_LASER:0",
        ("config",),
        (
            (
                cfg(
                    "[laser]",
                    "COM_port = COM3",
                    "baud_rate = 38400",
                    "pose_x = 0.15",
                    "pose_z = 0.20",
                ),
            ),
        ),
    ),
    LegacyTable(
        "Scout2:HAD_GPS:0", ("config",), ((cfg("[gps]", "COM_port = COM2", "baud_rate = 9600"),),)
    ),
    LegacyTable("NAV_PARAMS", ("param", "value"), (("max_v", "0.5"),)),
]


def sample_bytes() -> bytes:
    return write_xml(LegacyDocument(tuple(TABLES)))


if __name__ == "__main__":
    out = Path(__file__).resolve().parents[1] / "rpdstore" / "data" / "devices.db"
    out.write_bytes(sample_bytes())
