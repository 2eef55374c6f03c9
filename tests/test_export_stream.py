"""The streaming export (``rpdstore.export_stream``): the bytes of the whole-document
encoding, in every format, on both backends, with the errors it gave, before any file.

The reference is what the export wrote before it streamed: the fleet loaded
whole (``load_fleet``, or ``fleet_at`` for ``at``), ``fleet_to_document``, ``encode``.
"""

from __future__ import annotations

import dataclasses
import tracemalloc
from pathlib import Path

import pytest
from sqlalchemy import insert

from rpdstore import export_stream
from rpdstore.db.engine import read_connection, write_transaction
from rpdstore.db.load import load_fleet, opaque_t, robot_id
from rpdstore.db.timeline import fleet_at
from rpdstore.errors import ExportError, NotFoundError
from rpdstore.importers.csimpledb.binary import write_binary
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.files import encode
from rpdstore.importers.csimpledb.mapping import fleet_to_document
from rpdstore.pipeline import Format, export_bytes
from rpdstore.store import Store, open_store

FORMATS: tuple[Format, ...] = ("xml", "binary", "gzip")
CP1252 = "B\udce9"  # the byte 0xE9: not UTF-8, so the robot is read as cp1252 ...
CP1252_NAME = "B\xe9"  # ... and named so in the store


def _t(name: str, fields: tuple[str, ...], *records: tuple[str, ...]) -> LegacyTable:
    return LegacyTable(name, fields, tuple(records))


def _params(robot: str, *kv: tuple[str, str]) -> LegacyTable:
    return _t(f"{robot}:global_params", ("param", "value"), *kv)


def _config(robot: str, module: str, alias: str, text: str) -> LegacyTable:
    return _t(f"{robot}:{module}:{alias}", ("config",), (text,))


def interleaved(names: tuple[str, ...] = ("A", "A-b", "AB", CP1252, "Y", "Z", "E")) -> bytes:
    """A binary legacy file whose verbatim tables fall before, between and inside the
    robots' own tables in map order ("A-b:" < "A0" < "A:" < "AB:"), with a cp1252
    robot, a robot with parameters only, one with settings only, one with neither."""
    tables = [
        _t("RPD_list", ("robot_name",), *[(n,) for n in names]),
        _t("selected_RPD", ("selected_robot",), (names[2],)),
        _params("A", ("shape_2D", "[1 2; 3 4]"), ("note", " <&> 'quoted' \"too\" ")),
        _config("A", "HAD_SONAR", "1", "[sonar]\nx = 1\n"),
        _config("A", "HAD_SONAR", "0", "[sonar]\nx = 0\n"),
        _config("A", "HAD_GPS", "0", "\tleading tab"),
        _t("A:notes", ("who", "what"), ("me", "x"), ("you", "")),  # between A's tables
        _params("A-b", ("k", "v")),
        _config("A-b", "HAD_IR", "0", "[ir]"),
        _t("A0", ("x",), ("unbound",)),  # between A-b's and A's tables
        _params("AB", ("k", "v")),
        _config("AB", "NAV", "0", "[nav]"),
        _params(CP1252, ("caf\udce9", "cr\udce8me")),
        _config(CP1252, "HAD_LASER", "0", "l\udce0ser"),
        _params("Y", ("only", "params")),
        _config("Z", "HAD_BASE", "0", "[base]"),
        _t("Z:odd:table:name", ("f",), ("bound, not a settings table",)),
        _t("a_lower", ("a", "b"), ("1", "2")),  # after every robot
        _t("AA", (), (), ()),  # records of no field
    ]
    return write_binary(LegacyDocument.from_tables(tables))


def reference(
    store: Store,
    fmt: Format,
    *,
    robots: list[str] | None = None,
    select: str | None = None,
    at: int | None = None,
) -> bytes:
    with read_connection(store.engine()) as conn:
        if at is None:
            fleet = load_fleet(conn, robots)
        else:
            fleet = fleet_at(conn, at)
            if robots is not None:
                keep = set(robots)
                fleet = dataclasses.replace(
                    fleet,
                    robots=tuple(r for r in fleet.robots if r.name in keep),
                    opaque=tuple(o for o in fleet.opaque if o.robot in keep),
                )
    fleet = dataclasses.replace(fleet, selected=select or fleet.selected)
    return encode(fleet_to_document(fleet), fmt)


@pytest.fixture
def mixed(store_url: str, tmp_path: Path) -> Store:
    src = tmp_path / "mixed.bin"
    src.write_bytes(interleaved())
    with open_store(store_url) as s:
        s.import_file(src)
        return s


@pytest.mark.parametrize("fmt", FORMATS)
def test_stream_is_the_whole_document_byte_for_byte(
    mixed: Store, fmt: Format, tmp_path: Path
) -> None:
    whole = reference(mixed, fmt)
    assert export_bytes(mixed.engine(), fmt) == whole
    out = tmp_path / f"out.{fmt}"
    mixed.export_file(out, fmt=fmt)
    assert out.read_bytes() == whole


def test_subsets_selection_and_history(mixed: Store) -> None:
    engine = mixed.engine()
    for robots in (["A"], ["Z", CP1252_NAME, "A-b"], ["E"]):
        got = export_bytes(engine, "xml", robots=robots, select=robots[0])
        assert got == reference(mixed, "xml", robots=robots, select=robots[0]), robots
    first = mixed.revision()
    mixed.set_param("note", "changed", robots=["A", "Y"])
    mixed.remove_robots(["AB"])
    mixed.add_robot("C")
    mixed.set_settings("HAD_GPS", "0", "[gps]", robots=["C"])
    for at in (first, first + 1, first + 3):
        for fmt in FORMATS:
            assert export_bytes(engine, fmt, at=at) == reference(mixed, fmt, at=at), (at, fmt)
    got = export_bytes(engine, "binary", at=first, robots=["AB", "Y"], select="Y")
    assert got == reference(mixed, "binary", at=first, robots=["AB", "Y"], select="Y")
    with pytest.raises(NotFoundError, match="unknown robot 'C' at that changeset"):
        export_bytes(engine, "xml", at=first, robots=["C"])


def test_robot_names_with_colons_read_the_fleet_whole(store_url: str, tmp_path: Path) -> None:
    src = tmp_path / "colons.bin"
    src.write_bytes(interleaved(("A", "A:b", "A:b:c", "Y", "Z", "E")))
    with open_store(store_url) as s:
        s.import_file(src)
        plan_rows = export_stream.plan_export
        with read_connection(s.engine()) as conn:
            assert plan_rows(conn, None, None, None).overlap
        for fmt in FORMATS:
            assert export_bytes(s.engine(), fmt) == reference(s, fmt)


@pytest.mark.parametrize("name", ["Scout:global_params", "RPD_list"])
def test_a_name_written_twice_is_refused_before_any_file(
    store: Store, tmp_path: Path, name: str
) -> None:
    """A verbatim table named like a robot's table or RPD_list (imports refuse to make
    one; a store written otherwise may hold it): refused, and no file is made."""
    with write_transaction(store.engine(write=True)) as conn:
        owner = robot_id(conn, "Scout") if ":" in name else None  # travels with Scout
        row = {"name": name, "position": 99, "fields": ["x"], "records": [["1"]]}
        conn.execute(insert(opaque_t).values({**row, "robot_id": owner}))
    out = tmp_path / "out" / "fleet.xml"
    out.parent.mkdir()
    for fmt in FORMATS:
        with pytest.raises(ExportError, match=f"table '{name}' would be written twice"):
            store.export_file(out, fmt=fmt)
    with pytest.raises(ExportError, match="would be written twice"):
        store.export_file(out, robots=["Scout"] if ":" in name else None, select="Scout")
    assert list(out.parent.iterdir()) == []


def _file(path: Path, *tables: LegacyTable) -> Path:
    path.write_bytes(write_binary(LegacyDocument.from_tables(tables)))
    return path


def test_memory_follows_a_batch_not_the_fleet(
    store_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With batches of 20 robots, exporting 400 robots (3.4 MB of XML) traces a third of
    the file (the writer's chunks of markup); the whole document took several times it."""
    robots = [f"R{i:03d}" for i in range(400)]
    tables = [_t("RPD_list", ("robot_name",), *[(r,) for r in robots])]
    for r in robots:
        tables.append(_params(r, ("shape_2D", "[1 2; 3 4]"), ("blob", "x" * 500)))
        tables += [_config(r, "HAD_SONAR", str(a), "[sonar]\n" + "k = 1\n" * 300) for a in range(4)]
    with open_store(store_url) as s:
        s.import_file(_file(tmp_path / "big.bin", *tables))
        monkeypatch.setattr(export_stream, "BATCH", 20)
        out = tmp_path / "big.xml"
        s.export_file(out)  # once first: what stays (compiled statements) is not traced
        tracemalloc.start()
        try:
            s.export_file(out)
            _now, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert out.read_bytes() == reference(s, "xml")
    assert peak < out.stat().st_size / 2, (peak, out.stat().st_size)


def test_nul_and_its_escape_survive_the_driver_path(store_url: str, tmp_path: Path) -> None:
    """Rows read through the driver itself get PostgreSQL's NUL escape undone, as
    SQLAlchemy's FileText would (binary holds NUL; U+2400 is the escape's own char)."""
    tables = [
        _t("RPD_list", ("robot_name",), ("N",)),
        _params("N", ("nul", "a\x00b"), ("sign", "\u2400 and \u2400\u2400")),
        _config("N", "HAD_X", "0", "x\x00\u2400y"),
    ]
    with open_store(store_url) as s:
        s.import_file(_file(tmp_path / "nul.bin", *tables))
        for fmt in ("binary", "gzip"):
            got = export_bytes(s.engine(), fmt)
            assert got == reference(s, fmt) == encode(LegacyDocument.from_tables(tables), fmt)
