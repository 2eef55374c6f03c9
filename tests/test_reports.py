"""Built-in reports, ``rpdstore sql`` and ``rpdstore plot``, on real stores of each backend.

Expected values are worked out here from the files the stores were imported
from (``devices_sample.TABLES``, a small drift fleet written below) or through
the store's own services (``settings_for_module`` + ``ini.entries``), never by
running the reports' SQL another way.  ``test_readonly.py`` owns the attacks on
the read-only runner; here a write is only shown to be refused.
"""

from __future__ import annotations

import csv
import io
import json
import struct
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import devices_sample
import pytest
from helpers import ok, one_error, row_counts, rpd_file, usage_error
from lxml import etree
from typer.testing import CliRunner, Result

from rpdstore import ini, open_store
from rpdstore.cli import app
from rpdstore.db import migrate
from rpdstore.db.engine import make_engine, resolve_url
from rpdstore.errors import NotFoundError, UsageError
from rpdstore.store import Store

SAMPLE = Path(__file__).resolve().parents[1] / "rpdstore" / "data" / "devices.db"
FLEET_200 = Path(__file__).parent / "fixtures" / "legacy" / "fleet_200.db"
RUNNER = CliRunner()
SVG_TEXT = "{http://www.w3.org/2000/svg}text"
REPORTS = {
    "device-inventory": [],
    "drift": [("module", None), ("key", None), ("section", ""), ("model_param", "model")],
    "fleet-summary": [("model_param", "model")],
    "profile-drift": [],
    "settings-key": [("module", None), ("key", None), ("section", "")],
}
VIEW_COLUMNS = {
    "v_params": ["robot", "position", "name", "value"],
    "v_settings": ["robot", "module", "alias", "section", "key", "value", "value_num", "line"],
    "v_devices": [
        "robot",
        "device_id",
        "type",
        "base_id",
        "chaining",
        "x",
        "y",
        "z",
        "yaw",
        "pitch",
        "roll",
        "joint",
        "module",
        "alias",
        "inferred",
    ],
    "v_device_inventory": ["robot", "type", "count", "inferred"],
}


@pytest.fixture(autouse=True)
def _no_ambient_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # A store named by the developer's environment or cwd must not leak in.
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    monkeypatch.chdir(tmp_path)


def invoke(*args: str | Path) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args])


def imported(url: str, path: Path) -> str:
    with open_store(url) as store:
        store.import_file(path)
    return url


@pytest.fixture
def sample(store_url: str) -> str:
    """The bundled device sample, imported."""
    return imported(store_url, SAMPLE)


@pytest.fixture
def sample_store(sample: str) -> Iterator[Store]:
    with open_store(sample) as store:
        yield store


def run_json(db: str, *args: str) -> Any:
    return json.loads(ok(invoke("--db", db, *args, "--json")))


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    length, kind, width, height = struct.unpack(">I4sII", data[8:24])
    assert (length, kind) == (13, b"IHDR")
    return width, height


def svg_texts(path: Path) -> dict[str, tuple[float, float]]:
    """Each <text> of the SVG: its string -> its (x, y) on the page."""
    root = etree.fromstring(path.read_bytes(), etree.XMLParser(resolve_entities=False))
    return {
        "".join(str(s) for s in t.itertext()): (float(t.get("x", "nan")), float(t.get("y", "nan")))
        for t in root.iter(SVG_TEXT)
    }


def svg_marks(path: Path) -> dict[str, tuple[float, float]]:
    """Each device's mark in the SVG: its id -> the middle of its mark on the page."""
    root = etree.fromstring(path.read_bytes(), etree.XMLParser(resolve_entities=False))
    out = {}
    for g in root.iter("{http://www.w3.org/2000/svg}g"):
        if "device" in g.get("class", "").split():
            m = next(e for e in g if e.get("class") == "mark")
            if m.get("points") is not None:
                pts = [tuple(map(float, p.split(","))) for p in m.get("points", "").split()]
                out[g.get("data-id", "")] = (
                    sum(p[0] for p in pts) / len(pts),
                    sum(p[1] for p in pts) / len(pts),
                )
            else:
                out[g.get("data-id", "")] = (float(m.get("cx", "nan")), float(m.get("cy", "nan")))
    return out


# -- what the sample holds, read from devices_sample.TABLES ----------------------------


def sample_robots() -> list[str]:
    listed = next(t for t in devices_sample.TABLES if t.name == "RPD_list")
    return [r[0] for r in listed.records]


def sample_modules(robot: str) -> list[tuple[str, str]]:
    """(module, alias) of each of the robot's settings tables."""
    out = []
    for t in devices_sample.TABLES:
        parts = t.name.split(":")
        if len(parts) == 3 and parts[0] == robot:
            out.append((parts[1], parts[2]))
    return out


def sample_device_table(robot: str) -> list[dict[str, str]] | None:
    for t in devices_sample.TABLES:
        if t.name == f"{robot}:RPD_logical_devices":
            return [dict(zip(t.fields, r, strict=True)) for r in t.records]
    return None


def sample_inventory() -> dict[str, tuple[int, Counter[str]]]:
    """robot -> (inferred, device count per type)."""
    out: dict[str, tuple[int, Counter[str]]] = {}
    for robot in sample_robots():
        table = sample_device_table(robot)
        if table is not None:
            out[robot] = (0, Counter(d["type"].lower() for d in table))
        else:  # one device per HAD_* table, typed by the module (these need no MODULE_TYPES)
            out[robot] = (
                1,
                Counter(m[4:].lower() for m, _ in sample_modules(robot) if m.startswith("HAD_")),
            )
    return out


def sample_param(robot: str, name: str) -> str | None:
    for t in devices_sample.TABLES:
        if t.name == f"{robot}:global_params":
            return next((v for p, v in t.records if p == name), None)
    return None


# -- report list -----------------------------------------------------------------------


def test_report_list_json_shape() -> None:
    listed = json.loads(ok(invoke("report", "list", "--json")))
    assert [r["name"] for r in listed] == sorted(REPORTS)
    for r in listed:
        assert set(r) == {"name", "title", "description", "params"}
        assert r["title"] and r["description"]
        assert [(p["name"], p["default"]) for p in r["params"]] == REPORTS[r["name"]]
        assert all(set(p) == {"name", "default", "help"} and p["help"] for p in r["params"])


def test_report_list_table_names_reports_and_required_params() -> None:
    text = ok(invoke("report", "list"))
    for name in REPORTS:
        assert name in text
    settings_row = next(line for line in text.splitlines() if "settings-key" in line)
    assert "module key" in settings_row


def test_report_list_table_shows_optional_params_in_brackets() -> None:
    text = ok(invoke("report", "list"))
    assert "[section]" in text and "[model_param]" in text


# -- device-inventory ------------------------------------------------------------------


def expected_inventory() -> tuple[list[str], list[list[Any]]]:
    inventory = sample_inventory()
    kinds = sorted({k for _, counts in inventory.values() for k in counts})
    rows = [
        [robot, inferred, *(counts.get(k, 0) for k in kinds)]
        for robot, (inferred, counts) in inventory.items()
    ]
    return ["robot", "inferred", *kinds], rows


def test_device_inventory_pivot(sample_store: Store) -> None:
    columns, rows = expected_inventory()
    ran = sample_store.report("device-inventory")
    assert list(ran.table.columns) == columns
    assert [list(r) for r in ran.table.rows] == rows
    # The sample's robots: two with tables, two inferred; absent types are filled with 0.
    assert [r[1] for r in rows] == [0, 0, 1, 1]
    assert sum(v == 0 for r in rows for v in r[2:]) >= 10


def test_device_inventory_csv_and_json(sample: str) -> None:
    columns, rows = expected_inventory()
    out = ok(invoke("--db", sample, "report", "run", "device-inventory", "--csv"))
    parsed = list(csv.reader(io.StringIO(out)))
    assert parsed == [columns, *[[str(v) for v in r] for r in rows]]
    assert run_json(sample, "report", "run", "device-inventory") == [
        dict(zip(columns, r, strict=True)) for r in rows
    ]


def test_device_inventory_chart(sample: str, tmp_path: Path) -> None:
    png, svg = tmp_path / "c.png", tmp_path / "c.svg"
    ok(invoke("--db", sample, "report", "run", "device-inventory", "--chart", png))
    assert png_size(png) == (800, 600)
    ok(invoke("--db", sample, "report", "run", "device-inventory", "--chart", svg))
    texts = svg_texts(svg)
    totals: Counter[str] = Counter()
    for _, counts in sample_inventory().values():
        totals.update(counts)
    for kind, n in totals.items():
        assert kind in texts
        assert str(n) in texts  # the bar's label


def test_a_chart_says_what_it_shows_and_that_it_was_written(sample: str, tmp_path: Path) -> None:
    svg = tmp_path / "c.svg"
    totals: Counter[str] = Counter()
    for _, counts in sample_inventory().values():
        totals.update(counts)
    line = f"wrote {svg} (bar chart of the sum of count per type, {len(totals)} bars)\n"
    result = invoke("--db", sample, "report", "run", "device-inventory", "--chart", svg)
    assert "Devices per robot" in ok(result)  # the table, as without --chart
    assert result.stderr == line  # on stderr: --csv and --json output stay clean
    texts = svg_texts(svg)
    assert f"device-inventory ({sample}): sum of count per type" in texts  # the title
    assert {"type", "count"} <= set(texts)  # the axes
    out = ok(invoke("--db", sample, "report", "run", "device-inventory", "--chart", svg, "--csv"))
    assert out.splitlines()[0].startswith("robot,")
    # --quiet: the chart and its line, no table.
    svg.unlink()
    result = invoke("--db", sample, "report", "run", "device-inventory", "--chart", svg, "-q")
    assert ok(result) == "" and result.stderr == line and svg.exists()
    line = one_error(invoke("--db", sample, "report", "run", "device-inventory", "-q"), code=2)
    assert line == "error: --quiet goes with --chart: it leaves out the table"


def test_chart_on_a_report_without_one(sample: str, tmp_path: Path) -> None:
    out = tmp_path / "c.png"
    line = one_error(
        invoke("--db", sample, "report", "run", "fleet-summary", "--chart", out), code=2
    )
    assert "has no chart" in line and "fleet-summary" in line
    assert not out.exists()


def test_csv_with_json_draws_nothing(sample: str, tmp_path: Path) -> None:
    out = tmp_path / "c.png"
    args = ("report", "run", "device-inventory", "--chart", out, "--csv", "--json")
    line = one_error(invoke("--db", sample, *args), code=2)
    assert "--csv" in line and "--json" in line
    assert not out.exists()


# -- fleet-summary ---------------------------------------------------------------------


def test_fleet_summary_on_the_sample(sample_store: Store) -> None:
    per: dict[str, list[int]] = {}
    for robot in sample_store.robots():
        model = sample_store.get_param("model", robot)
        devices = sample_store.all_logical_devices(robot)
        counts = per.setdefault(model, [0, 0, 0, 0])
        counts[0] += 1
        counts[1] += len(sample_modules(robot))
        counts[2] += len(devices)
        counts[3] += any(d.inferred for d in devices)
    fleet = [sum(c[i] for c in per.values()) for i in range(4)]
    expected = [[m, *c] for m, c in sorted(per.items())] + [["(fleet)", *fleet]]
    ran = sample_store.report("fleet-summary")
    assert list(ran.table.columns) == ["model", "robots", "settings", "devices", "inferred_robots"]
    assert [list(r) for r in ran.table.rows] == expected
    assert expected[-1][:2] == ["(fleet)", 4]
    # Under a parameter no robot has, the whole fleet is "(none)".
    none = sample_store.report("fleet-summary", {"model_param": "no_such_param"})
    assert [list(r) for r in none.table.rows] == [["(none)", *fleet], ["(fleet)", *fleet]]


def test_fleet_summary_on_fleet_200(store_url: str) -> None:
    source = json.loads(FLEET_200.with_suffix(".input.json").read_text("utf-8"))
    settings = [n for n in source if n.count(":") == 2]
    with open_store(imported(store_url, FLEET_200)) as store:
        devices = sum(len(store.all_logical_devices(r)) for r in store.robots())
        ran = store.report("fleet-summary", {"model_param": "MODEL"})
    # No robot of fleet_200 has a model; every one is inferred (no device tables).
    row = [200, len(settings), devices, 200]
    assert devices == len(settings)  # every table is a HAD_* module
    assert [list(r) for r in ran.table.rows] == [["(none)", *row], ["(fleet)", *row]]


# -- settings-key ----------------------------------------------------------------------


def key_from_services(store: Store, module: str, key: str) -> list[tuple[Any, ...]]:
    """What settings-key should list, from each robot's config as the services return it."""
    out: list[tuple[Any, ...]] = []
    for robot in store.robots():
        try:
            aliases = store.aliases(module, robot)
        except NotFoundError:  # the robot has no such module
            continue
        for alias in aliases:
            out += [
                (robot, alias, e.section, e.key, e.value, e.number)
                for e in ini.entries(store.settings_for_module(module, alias, robot))
                if ini.fold(e.key) == ini.fold(key)
            ]
    return out


def test_settings_key_on_the_sample(sample_store: Store) -> None:
    expected = key_from_services(sample_store, "HAD_GPS", "baud_rate")
    assert [(r[0], r[4]) for r in expected] == [
        ("Guide", "4800"),  # "4800 // NMEA": MRPT cuts the comment
        ("Porter", "9600"),
        ("Scout", "4800"),
        ("Scout2", "9600"),
    ]
    for key in ("baud_rate", "BAUD_RATE", "Baud_Rate"):
        ran = sample_store.report("settings-key", {"module": "HAD_GPS", "key": key})
        assert list(ran.table.columns) == ["robot", "alias", "section", "key", "value", "value_num"]
        assert [tuple(r) for r in ran.table.rows] == expected
    by_section = sample_store.report(
        "settings-key", {"module": "HAD_GPS", "key": "baud_rate", "section": "GPS"}
    )
    assert [tuple(r) for r in by_section.table.rows] == expected
    other = sample_store.report(
        "settings-key", {"module": "HAD_GPS", "key": "baud_rate", "section": "laser"}
    )
    assert other.table.rows == []


def test_settings_key_on_fleet_200(store_url: str) -> None:
    with open_store(imported(store_url, FLEET_200)) as store:
        expected = key_from_services(store, "HAD_GPS", "baud_rate")
        ran = store.report("settings-key", {"module": "HAD_GPS", "key": "Baud_Rate"})
    assert len(expected) >= 200
    assert [tuple(r) for r in ran.table.rows] == expected


def test_settings_key_through_the_cli(sample: str) -> None:
    rows = run_json(
        sample, "report", "run", "settings-key", "-p", "module=HAD_GPS", "-p", "key=BAUD_RATE"
    )
    assert [(r["robot"], r["value"], r["value_num"]) for r in rows] == [
        ("Guide", "4800", 4800),
        ("Porter", "9600", 9600),
        ("Scout", "4800", 4800),
        ("Scout2", "9600", 9600),
    ]


def test_settings_key_param_errors(sample: str) -> None:
    line = one_error(
        invoke("--db", sample, "report", "run", "settings-key", "-p", "module=HAD_GPS"), code=2
    )
    assert "--param key=VALUE" in line and "module=" not in line
    line = one_error(
        invoke(
            "--db",
            sample,
            "report",
            "run",
            "settings-key",
            "-p",
            "module=HAD_GPS",
            "-p",
            "key=baud_rate",
            "-p",
            "colour=red",
        ),
        code=2,
    )
    assert "no parameter 'colour'" in line and "module, key, section" in line
    line = one_error(
        invoke("--db", sample, "report", "run", "settings-key", "-p", "module"), code=2
    )
    assert "NAME=VALUE" in line
    line = one_error(invoke("--db", sample, "report", "run", "no-such-report"))
    assert "no report 'no-such-report'" in line and "settings-key" in line


# -- drift -----------------------------------------------------------------------------


def gps(*lines: str) -> str:
    return "\n".join(["[gps]", "COM_port = COM2", *lines])


#: robot -> (model, platform, {(module, alias): config}), in RPD_list order.
DRIFT_FLEET: dict[str, tuple[str, str, dict[tuple[str, str], str]]] = {
    # Split: 2 against 2, so no value has a majority.
    "S1": ("Split", "P1", {("HAD_GPS", "0"): gps("baud_rate = 4800")}),
    "S2": ("Split", "P1", {("HAD_GPS", "0"): gps("baud_rate = 4800")}),
    "S3": ("Split", "P2", {("HAD_GPS", "0"): gps("baud_rate = 9600")}),
    "S4": ("Split", "P2", {("HAD_GPS", "0"): gps("baud_rate = 9600")}),
    # Main, alias by alias: 0: 4800 x3 and a missing key (M4); 1: 9600 x2 and 4800
    # (M1); 2: missing x2 and "1" (M3).  Pooled over the aliases nothing has a majority.
    "M1": (
        "Main",
        "P1",
        {
            ("HAD_GPS", "0"): gps("baud_rate = 4800"),
            ("HAD_GPS", "1"): gps("baud_rate = 4800"),
            ("HAD_GPS", "2"): gps(),
        },
    ),
    "M2": (
        "Main",
        "P1",
        {
            ("HAD_GPS", "0"): gps("BAUD_RATE = 4800"),
            ("HAD_GPS", "1"): gps("baud_rate = 9600"),
            ("HAD_GPS", "2"): gps(),
        },
    ),
    "M3": (
        "Main",
        "P2",
        {
            ("HAD_GPS", "0"): gps("baud_rate = 4800 // fast enough"),
            ("HAD_GPS", "1"): gps("baud_rate = 9600"),
            ("HAD_GPS", "2"): gps("baud_rate = 1"),
        },
    ),
    "M4": ("Main", "P1", {("HAD_GPS", "0"): gps("COM_port = COM9")}),
    # No HAD_GPS at all: not compared.  Its laser has baud_rate in two sections.
    "M5": (
        "Main",
        "P2",
        {("HAD_LASER", "0"): "[laser]\nbaud_rate = 38400\n[Laser_Aux]\nbaud_rate = 9600"},
    ),
}
DRIFT_COLUMNS = ["robot", "model", "alias", "value", "majority", "agree", "robots", "status"]


@pytest.fixture
def drift_fleet(store_url: str, tmp_path: Path) -> str:
    path = rpd_file(
        tmp_path / "drift.db",
        list(DRIFT_FLEET),
        params={r: [("model", m), ("Platform", p)] for r, (m, p, _) in DRIFT_FLEET.items()},
        settings={r: s for r, (_, _, s) in DRIFT_FLEET.items()},
    )
    return imported(store_url, path)


def test_drift_on_the_sample(sample_store: Store) -> None:
    ran = sample_store.report("drift", {"module": "HAD_GPS", "key": "baud_rate"})
    assert list(ran.table.columns) == DRIFT_COLUMNS
    assert [list(r) for r in ran.table.rows] == [
        ["Scout2", "PatrolBot", "0", "9600", "4800", 2, 3, "differs"]
    ]
    # Porter (Rhino) is alone in its model, so it agrees with itself.
    assert sample_param("Porter", "model") == "Rhino"


def test_drift_alias_by_alias(drift_fleet: str) -> None:
    with open_store(drift_fleet) as store:
        ran = store.report("drift", {"module": "HAD_GPS", "key": "Baud_Rate"})
    assert [list(r) for r in ran.table.rows] == [
        ["M4", "Main", "0", None, "4800", 3, 4, "differs"],
        ["M1", "Main", "1", "4800", "9600", 2, 3, "differs"],
        ["M3", "Main", "2", "1", None, 2, 3, "differs"],
        ["S1", "Split", "0", "4800", None, None, 4, "no majority"],
        ["S2", "Split", "0", "4800", None, None, 4, "no majority"],
        ["S3", "Split", "0", "9600", None, None, 4, "no majority"],
        ["S4", "Split", "0", "9600", None, None, 4, "no majority"],
    ]


def test_drift_by_another_parameter(drift_fleet: str) -> None:
    with open_store(drift_fleet) as store:
        ran = store.report(
            "drift", {"module": "HAD_GPS", "key": "baud_rate", "model_param": "platform"}
        )
    # P1: alias 0 S1 S2 M1 M2 4800, M4 missing; alias 1 M1 4800 against M2 9600.
    # P2: alias 0 S3 S4 9600, M3 4800.  M5 (no HAD_GPS) is in no group.
    assert [list(r) for r in ran.table.rows] == [
        ["M4", "P1", "0", None, "4800", 4, 5, "differs"],
        ["M1", "P1", "1", "4800", None, None, 2, "no majority"],
        ["M2", "P1", "1", "9600", None, None, 2, "no majority"],
        ["M3", "P2", "0", "4800", "9600", 2, 3, "differs"],
    ]


def test_drift_through_the_cli(drift_fleet: str) -> None:
    rows = run_json(
        drift_fleet, "report", "run", "drift", "-p", "module=HAD_GPS", "-p", "key=baud_rate"
    )
    assert rows[0] == dict(
        zip(DRIFT_COLUMNS, ["M4", "Main", "0", None, "4800", 3, 4, "differs"], strict=True)
    )
    assert [r["robot"] for r in rows] == ["M4", "M1", "M3", "S1", "S2", "S3", "S4"]


def test_settings_key_section_filter(drift_fleet: str) -> None:
    with open_store(drift_fleet) as store:
        every = store.report("settings-key", {"module": "HAD_LASER", "key": "baud_rate"})
        aux = store.report(
            "settings-key", {"module": "HAD_LASER", "key": "baud_rate", "section": "LASER_AUX"}
        )
    assert [(r[0], r[2], r[4]) for r in every.table.rows] == [
        ("M5", "laser", "38400"),
        ("M5", "Laser_Aux", "9600"),
    ]
    assert [(r[0], r[2], r[4]) for r in aux.table.rows] == [("M5", "Laser_Aux", "9600")]


# -- sql -------------------------------------------------------------------------------


@pytest.mark.parametrize("view", sorted(VIEW_COLUMNS))
def test_sql_over_each_view(sample_store: Store, view: str) -> None:
    result = sample_store.sql(f"SELECT * FROM {view}")
    assert list(result.columns) == VIEW_COLUMNS[view]
    assert result.rows
    assert {r[0] for r in result.rows} <= set(sample_robots())


def test_sql_through_the_cli(sample: str) -> None:
    rows = run_json(
        sample,
        "sql",
        "SELECT robot, value FROM v_settings WHERE module = :m AND key = :k ORDER BY robot",
        "--param",
        "m=HAD_GPS",
        "-p",
        "k=baud_rate",
    )
    assert rows == [
        {"robot": "Guide", "value": "4800"},
        {"robot": "Porter", "value": "9600"},
        {"robot": "Scout", "value": "4800"},
        {"robot": "Scout2", "value": "9600"},
    ]
    out = ok(invoke("--db", sample, "sql", "SELECT robot, type FROM v_devices", "--csv"))
    header, *records = list(csv.reader(io.StringIO(out)))
    assert header == ["robot", "type"]
    assert len(records) == sum(sum(c.values()) for _, c in sample_inventory().values())


def test_sql_write_is_refused_and_changes_nothing(sample: str) -> None:
    before = row_counts(sample)
    line = one_error(invoke("--db", sample, "sql", "DELETE FROM robot"))
    assert "read-only" in line
    assert row_counts(sample) == before
    assert before["robot"] == 4


def test_sql_errors_are_one_line(sample: str) -> None:
    one_error(invoke("--db", sample, "sql", "SELEC robot FROM robot"))
    one_error(invoke("--db", sample, "sql", "SELECT nope FROM\nrobot"))
    line = one_error(invoke("--db", sample, "sql", "SELECT 1 AS x", "--csv", "--json"), code=2)
    assert "--csv" in line and "--json" in line


def test_sql_table_shows_brackets(sample: str) -> None:
    out = ok(invoke("--db", sample, "sql", "SELECT '[gps]' AS section"))
    assert "[gps]" in out


# -- plot ------------------------------------------------------------------------------


def guide_labels() -> list[str]:
    table = sample_device_table("Guide")
    assert table is not None
    return [f"{d['id']} {d['type']} ({d['module']}:{d['alias']})" for d in table]


def test_plot_svg_labels_every_device(sample: str, tmp_path: Path) -> None:
    out = tmp_path / "g.svg"
    assert ok(invoke("--db", sample, "plot", "Guide", "-o", out)) == f"{out}: Guide, 7 devices\n"
    texts = svg_texts(out)
    assert "Guide" in texts
    for label in guide_labels():
        assert label in texts


def test_plot_png_is_800_by_600(sample: str, tmp_path: Path) -> None:
    out = tmp_path / "g.png"
    ok(invoke("--db", sample, "plot", "Guide", "-o", out))
    assert png_size(out) == (800, 600)


def test_plot_joint_moves_the_camera(sample: str, tmp_path: Path) -> None:
    still, turned = tmp_path / "still.svg", tmp_path / "turned.svg"
    ok(invoke("--db", sample, "plot", "Guide", "-o", still))
    ok(invoke("--db", sample, "plot", "Guide", "-o", turned, "--joint", "3=90"))
    base, camera = "1", "5"
    # Pan 3 at (0.10, 0) carries the camera 0.05 ahead: (0.15, 0) still, (0.10, 0.05)
    # turned by 90 degrees, i.e. level with the base, then above it (SVG y grows down).
    # (The marks, not the labels: labels go where there is room.)
    at_rest, moved = svg_marks(still), svg_marks(turned)
    assert at_rest[camera][1] == pytest.approx(at_rest[base][1])
    assert moved[camera][1] < moved[base][1] - 1
    assert moved[camera][0] - moved[base][0] < at_rest[camera][0] - at_rest[base][0]


def test_plot_without_shape_warns(drift_fleet: str, tmp_path: Path) -> None:
    out = tmp_path / "m1.svg"
    result = invoke("--db", drift_fleet, "plot", "M1", "-o", out)
    assert ok(result) == f"{out}: M1, 3 devices\n"
    assert result.stderr.startswith("warning: ") and "without a footprint" in result.stderr
    assert len(result.stderr.splitlines()) == 1
    texts = svg_texts(out)
    assert "no shape_2D" in texts
    assert {"1 gps (HAD_GPS:0)", "2 gps (HAD_GPS:1)", "3 gps (HAD_GPS:2)"} <= set(texts)


def test_plot_errors(sample: str, tmp_path: Path) -> None:
    out = tmp_path / "g.gif"
    text = usage_error(invoke("--db", sample, "plot", "Guide", "-o", out))
    assert "'.gif'" in text and ".png or .svg" in text
    assert not out.exists()
    line = one_error(
        invoke("--db", sample, "plot", "Guide", "-o", "g.svg", "--joint", "2=5"), code=2
    )
    assert "--joint 2" in line


# -- an old store ----------------------------------------------------------------------


def test_old_store_asks_for_an_upgrade(store_url: str) -> None:
    engine = make_engine(resolve_url(store_url), create=True)
    try:
        migrate.upgrade(engine, "0002")
    finally:
        engine.dispose()
    for args in (("report", "run", "fleet-summary"), ("sql", "SELECT 1 AS x")):
        line = one_error(invoke("--db", store_url, *args))
        assert "0002" in line and "run 'rpdstore db upgrade'" in line


def test_device_inventory_lists_a_robot_without_devices(sample: str, tmp_path: Path) -> None:
    # No device table and no HAD_* module: a row of zeros, not a missing robot.
    bare = rpd_file(
        tmp_path / "bare.db",
        ["Bare"],
        params={"Bare": [("model", "Rhino")]},
        settings={"Bare": {("NAV_REACTIVE", "0"): "[nav]\nmax_v = 1"}},
    )
    ok(invoke("--db", sample, "import", bare))
    rows = run_json(sample, "report", "run", "device-inventory")
    bare_row = next(r for r in rows if r["robot"] == "Bare")
    assert bare_row["inferred"] == 1
    assert all(v == 0 for k, v in bare_row.items() if k not in ("robot", "inferred"))
    assert set(bare_row) == set(rows[0])


def test_the_api_draws_what_the_cli_draws(sample_store: Store, tmp_path: Path) -> None:
    out = tmp_path / "guide.svg"
    drawn = sample_store.plot(out, "Guide", {3: 90.0})
    assert (drawn.robot, drawn.devices, drawn.problem) == ("Guide", 7, None)
    text = out.read_text(encoding="utf-8")
    for d in sample_store.all_logical_devices("Guide"):
        assert f"{d.id} {d.type}" in text
    with pytest.raises(UsageError, match="--joint 2"):
        sample_store.plot(tmp_path / "x.svg", "Guide", {2: 5.0})
