"""Pictures of a robot and of device counts, written as real files under tmp_path."""

from __future__ import annotations

import struct
import subprocess
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest
from lxml import etree

from rpdstore.errors import OutputError
from rpdstore.model import Shape2D
from rpdstore.plot import PlacedDevice, plot_counts, plot_robot, type_colour

SVG_TEXT = "{http://www.w3.org/2000/svg}text"

SHAPE = Shape2D(x=(0.3, 0.3, -0.25, -0.25), y=(0.22, -0.22, -0.22, 0.22))
DEVICES = [
    PlacedDevice("3 laser (HAD_LASER:0)", "laser", 0.25, 0.0, 0.0),
    PlacedDevice("1 sonar (HAD_SONAR:1)", "sonar", 0.2, 0.2, 45.0, inferred=True),
    PlacedDevice("2 camera (HAD_CAMERA:0)", "camera", 0.0, 0.1, 90.0),
    PlacedDevice("4 ptu (HAD_PTU:0)", "ptu", -0.1, -0.1, 180.0),
]


@pytest.fixture(autouse=True)
def no_warnings() -> Iterator[None]:
    # matplotlib reports layout trouble (labels that do not fit, ignored limits)
    # only as warnings; a picture that triggers one is a picture to fix.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert (length, kind) == (13, b"IHDR")
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def svg_texts(path: Path) -> list[str]:
    parser = etree.XMLParser(resolve_entities=False, no_network=True)
    root = etree.fromstring(path.read_bytes(), parser)
    return ["".join(str(s) for s in t.itertext()) for t in root.iter(SVG_TEXT)]


def test_robot_png_is_800_by_600(tmp_path: Path) -> None:
    out = tmp_path / "sancho.png"
    plot_robot("Sancho", SHAPE, DEVICES, out)
    assert png_size(out) == (800, 600)


def test_suffix_is_case_insensitive(tmp_path: Path) -> None:
    plot_robot("Sancho", SHAPE, DEVICES, tmp_path / "a.PNG")
    plot_robot("Sancho", SHAPE, DEVICES, tmp_path / "a.Svg")
    assert png_size(tmp_path / "a.PNG") == (800, 600)
    assert "Sancho" in svg_texts(tmp_path / "a.Svg")


def test_robot_svg_holds_title_labels_and_types_as_text(tmp_path: Path) -> None:
    out = tmp_path / "sancho.svg"
    plot_robot("Sancho", SHAPE, DEVICES, out)
    texts = svg_texts(out)
    assert "Sancho" in texts
    for d in DEVICES:
        assert d.label in texts
        assert d.type in texts  # the legend
    assert "hollow: inferred" in texts
    assert "no shape_2D" not in texts


def test_no_inferred_devices_means_no_inferred_legend(tmp_path: Path) -> None:
    out = tmp_path / "r.svg"
    plot_robot("Sancho", SHAPE, [d for d in DEVICES if not d.inferred], out)
    assert "hollow: inferred" not in svg_texts(out)


@pytest.mark.parametrize("shape", [None, Shape2D(x=(), y=())], ids=["none", "empty"])
def test_robot_without_shape_still_draws(tmp_path: Path, shape: Shape2D | None) -> None:
    plot_robot("Shapeless", shape, DEVICES, tmp_path / "r.svg")
    plot_robot("Shapeless", shape, [], tmp_path / "r.png")
    texts = svg_texts(tmp_path / "r.svg")
    assert "no shape_2D" in texts
    assert "3 laser (HAD_LASER:0)" in texts
    assert png_size(tmp_path / "r.png") == (800, 600)


def test_fifty_devices(tmp_path: Path) -> None:
    devices = [
        PlacedDevice(
            f"{i} sonar (HAD_SONAR:{i})", "sonar", 0.3 * (i % 10), 0.2 * (i // 10), i * 7.2
        )
        for i in range(50)
    ]
    plot_robot("Crowded", SHAPE, devices, tmp_path / "r.svg")
    plot_robot("Crowded", SHAPE, devices, tmp_path / "r.png")
    texts = svg_texts(tmp_path / "r.svg")
    assert all(d.label in texts for d in devices)
    assert png_size(tmp_path / "r.png") == (800, 600)


def test_xml_and_mathtext_characters_stay_literal(tmp_path: Path) -> None:
    # '<' and '&' must be escaped in the SVG; '$' must not switch on mathtext.
    label = "5 laser <front> & $rear"
    devices = [PlacedDevice(label, "a<b&c", 0.1, 0.0, 0.0)]
    out = tmp_path / "r.svg"
    plot_robot("R&D <1> $x$", SHAPE, devices, out)
    raw = out.read_bytes()
    assert b"5 laser &lt;front&gt; &amp; $rear" in raw
    assert b"<front>" not in raw
    texts = svg_texts(out)
    assert label in texts
    assert "a<b&c" in texts
    assert "R&D <1> $x$" in texts


def test_same_input_same_svg_bytes(tmp_path: Path) -> None:
    plot_robot("Sancho", SHAPE, DEVICES, tmp_path / "a.svg")
    plot_robot("Sancho", SHAPE, DEVICES, tmp_path / "b.svg")
    assert (tmp_path / "a.svg").read_bytes() == (tmp_path / "b.svg").read_bytes()
    plot_counts("Fleet", {"laser": 2, "sonar": 5}, tmp_path / "c.svg")
    plot_counts("Fleet", {"laser": 2, "sonar": 5}, tmp_path / "d.svg")
    assert (tmp_path / "c.svg").read_bytes() == (tmp_path / "d.svg").read_bytes()


def test_counts_chart_holds_every_type(tmp_path: Path) -> None:
    counts = {"laser": 3, "sonar": 12, "camera": 2, "ptu": 1, "gps": 1, "imu": 1, "x&<y": 4}
    plot_counts("Fleet $devices", counts, tmp_path / "c.svg")
    plot_counts("Fleet $devices", counts, tmp_path / "c.png")
    texts = svg_texts(tmp_path / "c.svg")
    assert "Fleet $devices" in texts
    for name, n in counts.items():
        assert name in texts
        assert str(n) in texts  # the number over the bar
    assert png_size(tmp_path / "c.png") == (800, 600)


def test_counts_chart_with_no_types(tmp_path: Path) -> None:
    plot_counts("Empty fleet", {}, tmp_path / "c.svg")
    assert "no devices" in svg_texts(tmp_path / "c.svg")


@pytest.mark.parametrize("name", ["robot.pdf", "robot.jpg", "robot", "robot.png.txt"])
def test_bad_suffix_is_an_output_error_naming_the_file(tmp_path: Path, name: str) -> None:
    out = tmp_path / name
    with pytest.raises(OutputError, match=r"\.png or \.svg") as robot_err:
        plot_robot("Sancho", SHAPE, DEVICES, out)
    with pytest.raises(OutputError) as counts_err:
        plot_counts("Fleet", {"laser": 1}, out)
    for err in (robot_err, counts_err):
        message = str(err.value)
        assert str(out) in message
        assert "\n" not in message
    assert not out.exists()


def test_missing_folder_is_an_output_error(tmp_path: Path) -> None:
    out = tmp_path / "nowhere" / "r.png"
    with pytest.raises(OutputError, match="does not exist"):
        plot_robot("Sancho", SHAPE, DEVICES, out)
    with pytest.raises(OutputError, match="does not exist"):
        plot_counts("Fleet", {"laser": 1}, tmp_path / "nowhere" / "c.svg")


def test_rewriting_replaces_the_file(tmp_path: Path) -> None:
    out = tmp_path / "r.svg"
    plot_robot("First", SHAPE, DEVICES, out)
    plot_robot("Second", SHAPE, DEVICES, out)
    texts = svg_texts(out)
    assert "Second" in texts and "First" not in texts
    assert [p.name for p in tmp_path.iterdir()] == ["r.svg"]  # no temporary left


def test_type_colours_are_stable() -> None:
    assert type_colour("laser") == type_colour("Laser") == type_colour("laser")
    assert type_colour("laser") != type_colour("sonar")
    assert type_colour("widget") == type_colour("widget")
    assert type_colour("widget").startswith("#") and len(type_colour("widget")) == 7


def test_importing_plot_does_not_import_matplotlib() -> None:
    code = "import sys, rpdstore, rpdstore.plot; print('matplotlib' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
