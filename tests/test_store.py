"""The Python API (``rpdstore.open_store``): RPD_Server services, errors, imports that fail.

Every test works on real stores from ``tests/conftest.py``: SQLite files under
``tmp_path``, and PostgreSQL schemas when ``$RPDSTORE_TEST_PG_URL`` is set.
"Unchanged" is judged by content (a full export plus row counts), not by the
store file's bytes, which WAL may rewrite.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa
from helpers import RPDSTORE, row_counts, rpd_file
from sqlalchemy import create_engine

import rpdstore
from rpdstore import (
    ConflictError,
    InputError,
    NotFoundError,
    Shape2D,
    ShapeError,
    StoreError,
    StoreVersionError,
)
from rpdstore.db.engine import resolve_url
from rpdstore.errors import ExportError, OutputError
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.files import read_legacy
from rpdstore.importers.csimpledb.writer import write_xml

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"
LATIN1 = LEGACY / "quirks" / "written_latin1_trailing.db"

PICASSO_SHAPE = "[ -0.30 -0.30 0.30 0.30; -0.20 0.20 0.20 -0.20 ]"
GPS = "// This is a configuration block for HAD_GPS\n[gps]\nCOM_port = COM1\nbaud_rate = 9600"
SONAR = {
    "0": "// Front sonar ring\n[sonar]\nCOM_port = COM5\nsensor_count = 8\nfirst_sensor = 0",
    "1": "// Rear sonar ring\n[sonar]\nCOM_port = COM6\nsensor_count = 8\nfirst_sensor = 8",
    "2": "// Bumper-height sonars\n[sonar]\nCOM_port = COM7\nsensor_count = 4\nfirst_sensor = 16",
}


# -- helpers ---------------------------------------------------------------------------


def snapshot(store_path: str, scratch: Path) -> tuple[str, dict[str, int]]:
    """The store's content: what a full export reads back as, and every table's row count."""
    out = scratch / "snapshot.bin"
    with rpdstore.open_store(store_path) as store:
        store.export_file(out, fmt="binary")
    exported = read_legacy(out).document.to_json()
    out.unlink()
    return exported, row_counts(store_path)


def set_revision(store_path: str, revision: str) -> None:
    engine = create_engine(resolve_url(store_path))
    try:
        with engine.begin() as conn:
            conn.execute(sa.text("UPDATE alembic_version SET version_num = :v"), {"v": revision})
    finally:
        engine.dispose()


def revisions(store_path: str) -> list[tuple[str]]:
    engine = create_engine(resolve_url(store_path))
    try:
        with engine.connect() as conn:
            rows = conn.execute(sa.text("SELECT version_num FROM alembic_version")).all()
            return [(r[0],) for r in rows]
    finally:
        engine.dispose()


def leftovers(folder: Path) -> list[str]:
    """Temporary files an export might have left behind."""
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture
def db(store_url: str) -> str:
    """A store holding seed_example.db (Picasso selected), on each backend."""
    with rpdstore.open_store(store_url) as store:
        store.import_file(SEED)
    return store_url


@pytest.fixture
def seed(db: str) -> Iterator[rpdstore.Store]:
    with rpdstore.open_store(db) as store:
        yield store


# -- services on seed_example ----------------------------------------------------------


def test_robot_name_and_robots(seed: rpdstore.Store) -> None:
    assert seed.robot_name() == "Picasso"
    assert seed.robots() == ["SENA", "Sancho", "Picasso", "SimRobot"]  # RPD_list order


def test_get_param(seed: rpdstore.Store) -> None:
    assert seed.get_param("shape_2D") == PICASSO_SHAPE
    assert seed.get_param("max_linear_speed") == "0.45"
    assert seed.get_param("max_linear_speed", "Sancho") == "0.60"
    assert seed.get_param("robot_description", robot="Sancho") == "Sancho, a fair-host robot"


def test_get_param_computed(seed: rpdstore.Store) -> None:
    assert seed.get_param("robot_name") == "Picasso"
    assert seed.get_param("robot_name", "SENA") == "SENA"  # SENA has no global_params
    assert seed.get_param("HAD_SONAR:num_alias", "Sancho") == "3"
    assert seed.get_param("HAD_GPS:num_alias") == "1"
    assert seed.get_param("HAD_LASER:num_alias") == "1"


def test_get_param_is_case_insensitive_like_mrpt_query(seed: rpdstore.Store) -> None:
    # MRPT's CSimpleDatabaseTable::query compares ASCII case-insensitively.
    assert seed.get_param("SHAPE_2d") == PICASSO_SHAPE
    assert seed.get_param("Max_Linear_Speed", "Sancho") == "0.60"


def test_settings_for_module(seed: rpdstore.Store) -> None:
    assert seed.settings_for_module("HAD_GPS") == GPS
    assert seed.settings_for_module("HAD_GPS", "0") == GPS
    for alias, config in SONAR.items():
        assert seed.settings_for_module("HAD_SONAR", alias, "Sancho") == config
    # A blank alias means "0", as in RPD_Server.
    assert seed.settings_for_module("HAD_SONAR", "", "Sancho") == SONAR["0"]
    assert seed.settings_for_module("HAD_SONAR", "  ", "Sancho") == SONAR["0"]


def test_alias_count_and_aliases(seed: rpdstore.Store) -> None:
    assert seed.alias_count("HAD_SONAR", "Sancho") == 3
    assert seed.alias_count("HAD_GPS") == 1
    assert seed.aliases("HAD_SONAR", "Sancho") == ["0", "1", "2"]
    assert seed.aliases("HAD_LASER") == ["0"]


def test_shape_2d(seed: rpdstore.Store) -> None:
    assert seed.shape_2d() == Shape2D((-0.3, -0.3, 0.3, 0.3), (-0.2, 0.2, 0.2, -0.2))
    assert seed.shape_2d("Sancho") == Shape2D(
        (-0.25, -0.25, 0.25, 0.25), (-0.25, 0.25, 0.25, -0.25)
    )


def test_select(db: str) -> None:
    with rpdstore.open_store(db) as store:
        store.select("Sancho")
        assert store.robot_name() == "Sancho"
        assert store.get_param("robot_name") == "Sancho"
        assert store.alias_count("HAD_SONAR") == 3
    with rpdstore.open_store(db) as store:  # it is stored, not remembered
        assert store.robot_name() == "Sancho"


def test_computed_robot_name_wins_over_a_stored_one(tmp_path: Path, store_url: str) -> None:
    f = rpd_file(tmp_path / "f.db", ["R"], selected="R", params={"R": [("robot_name", "Other")]})
    with rpdstore.open_store(store_url) as store:
        store.import_file(f)
        assert store.get_param("robot_name") == "R"


def test_duplicate_params_answer_the_first_record_like_mrpt_query(
    tmp_path: Path, store_url: str
) -> None:
    # MRPT's query() walks the records in order and compares names ASCII
    # case-insensitively: the first record that matches answers, whatever the case
    # the caller used.
    f = rpd_file(
        tmp_path / "f.db",
        ["R"],
        selected="R",
        params={"R": [("Speed", "1"), ("speed", "2"), ("SPEED", "3"), ("speed", "4")]},
    )
    with rpdstore.open_store(store_url) as store:
        store.import_file(f)
        assert store.get_param("SpEeD") == "1"
        assert store.get_param("Speed") == "1"
        assert store.get_param("speed") == "1"
        assert store.get_param("SPEED") == "1"


# -- errors naming what was asked and what exists --------------------------------------


def test_unknown_robot(seed: rpdstore.Store) -> None:
    for call in (
        lambda: seed.get_param("shape_2D", "Nobody"),
        lambda: seed.get_param("robot_name", "Nobody"),
        lambda: seed.settings_for_module("HAD_GPS", "0", "Nobody"),
        lambda: seed.alias_count("HAD_GPS", "Nobody"),
        lambda: seed.aliases("HAD_GPS", "Nobody"),
        lambda: seed.shape_2d("Nobody"),
    ):
        with pytest.raises(NotFoundError) as err:
            call()
        assert "'Nobody'" in str(err.value)
        assert "'Picasso'" in str(err.value) and "'SENA'" in str(err.value)
    with pytest.raises(NotFoundError, match=r"'Nobody'.*'Picasso'"):
        seed.select("Nobody")
    assert seed.robot_name() == "Picasso"


def test_unknown_module(seed: rpdstore.Store) -> None:
    with pytest.raises(NotFoundError) as err:
        seed.settings_for_module("HAD_CAMERA")
    msg = str(err.value)
    assert "'Picasso'" in msg and "'HAD_CAMERA'" in msg
    assert "HAD_GPS" in msg and "HAD_LASER" in msg
    for call in (
        lambda: seed.alias_count("HAD_CAMERA"),
        lambda: seed.aliases("HAD_CAMERA"),
        lambda: seed.get_param("HAD_CAMERA:num_alias"),
    ):
        with pytest.raises(NotFoundError, match=r"'HAD_CAMERA'.*HAD_GPS"):
            call()
    with pytest.raises(NotFoundError, match="'SENA' has no module 'HAD_GPS'; it has no modules"):
        seed.settings_for_module("HAD_GPS", robot="SENA")


def test_unknown_alias(seed: rpdstore.Store) -> None:
    with pytest.raises(NotFoundError) as err:
        seed.settings_for_module("HAD_SONAR", "7", "Sancho")
    msg = str(err.value)
    assert "'Sancho'" in msg and "'HAD_SONAR'" in msg and "'7'" in msg
    assert "0, 1, 2" in msg


def test_unknown_parameter(seed: rpdstore.Store) -> None:
    with pytest.raises(NotFoundError) as err:
        seed.get_param("wheel_radius")
    msg = str(err.value)
    assert "'Picasso'" in msg and "'wheel_radius'" in msg
    assert "shape_2D" in msg and "max_angular_speed_deg" in msg
    with pytest.raises(NotFoundError, match="'SENA' has no parameter 'shape_2D'"):
        seed.get_param("shape_2D", "SENA")
    with pytest.raises(NotFoundError, match="'SENA' has no parameter 'shape_2D'"):
        seed.shape_2d("SENA")


def test_no_selection(tmp_path: Path, store_url: str) -> None:
    f = rpd_file(
        tmp_path / "f.db",
        ["A", "B"],
        params={"A": [("shape_2D", "[0 1; 0 1]")]},
        settings={"A": {("HAD_GPS", "0"): "[gps]"}},
    )
    with rpdstore.open_store(store_url) as store:
        store.import_file(f)
        for call in (
            store.robot_name,
            lambda: store.get_param("shape_2D"),
            lambda: store.get_param("robot_name"),
            lambda: store.settings_for_module("HAD_GPS"),
            lambda: store.alias_count("HAD_GPS"),
            store.shape_2d,
        ):
            with pytest.raises(NotFoundError) as err:
                call()
            msg = str(err.value)
            assert "no robot is selected" in msg
            assert "rpdstore select" in msg and "'A'" in msg and "'B'" in msg
        # Naming the robot still works without a selection.
        assert store.get_param("shape_2D", "A") == "[0 1; 0 1]"
        assert store.settings_for_module("HAD_GPS", robot="A") == "[gps]"


BAD_SHAPES = {
    "NoBrackets": ("-0.3 0.3; -0.2 0.2", "is not a matrix"),
    "OneRow": ("[1 2 3]", "has 1 rows, expected 2"),
    "ThreeRows": ("[1 2; 3 4; 5 6]", "has 3 rows, expected 2"),
    "Ragged": ("[1 2 3; 4 5]", "x has 3 values but y has 2"),
    "NotANumber": ("[1 a; 2 3]", "non-number 'a'"),
    "NoVertices": ("[ ; ]", "has no vertices"),
    "Blank": ("", "is not a matrix"),
}
GOOD_SHAPES = {
    "Commas": ("[1,2,3;4,5,6]", Shape2D((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))),
    "TrailingSemicolon": ("[1 2; 3 4;]", Shape2D((1.0, 2.0), (3.0, 4.0))),
    "Exponents": ("[ -1e-1 +2.5 .5 ; 3. -4E1 0 ]", Shape2D((-0.1, 2.5, 0.5), (3.0, -40.0, 0.0))),
}


def _shapes_xml(shapes: dict[str, str]) -> bytes:
    """A hand-made RPD file in saveAsXML's layout, one robot per shape."""
    robots = list(shapes)
    out = ['\ufeff<?xml version="1.0" encoding="utf-8"?>', "<CSimpleDatabase-MRPT-Object>"]
    for name in sorted(robots):
        out += [
            f'\t<table name="{name}:global_params">',
            "\t\t<fields>\n\t\t\t<param/>\n\t\t\t<value/>\n\t\t</fields>",
            "\t\t<record>",
            f"\t\t\t<param>shape_2D</param>\n\t\t\t<value>{shapes[name]}</value>",
            "\t\t</record>",
            "\t</table>",
        ]
    out += ['\t<table name="RPD_list">', "\t\t<fields>\n\t\t\t<robot_name/>\n\t\t</fields>"]
    for name in robots:
        out.append(f"\t\t<record>\n\t\t\t<robot_name>{name}</robot_name>\n\t\t</record>")
    out += ["\t</table>", "</CSimpleDatabase-MRPT-Object>", ""]
    return "\n".join(out).encode("utf-8")


def test_shape_2d_parsing(tmp_path: Path, store_url: str) -> None:
    shapes = {n: s for n, (s, _) in (BAD_SHAPES | GOOD_SHAPES).items()}
    f = tmp_path / "shapes.db"
    f.write_bytes(_shapes_xml(shapes))
    with rpdstore.open_store(store_url) as store:
        store.import_file(f)
        assert store.robots() == list(shapes)
        for robot, (text, problem) in BAD_SHAPES.items():
            assert store.get_param("shape_2D", robot) == text  # stored as written
            with pytest.raises(ShapeError) as err:
                store.shape_2d(robot)
            msg = str(err.value)
            assert f"robot {robot!r}" in msg and f"shape_2D {text!r}" in msg
            assert problem in msg
        for robot, (_, shape) in GOOD_SHAPES.items():
            assert store.shape_2d(robot) == shape


# -- imports that conflict or fail change nothing --------------------------------------


def test_conflict_without_replace_changes_nothing(db: str, tmp_path: Path) -> None:
    copy = tmp_path / "seed_copy.db"
    shutil.copy(SEED, copy)
    before = snapshot(db, tmp_path)
    with rpdstore.open_store(db) as store, pytest.raises(ConflictError) as err:
        store.import_file(copy)
    msg = str(err.value)
    # Names the robot, both files, and the way out.
    assert "'SENA'" in msg and "--on-conflict replace" in msg
    assert str(copy) in msg and str(SEED) in msg
    assert snapshot(db, tmp_path) == before


def test_reimporting_an_unchanged_file_writes_nothing(db: str, tmp_path: Path) -> None:
    before = snapshot(db, tmp_path)
    with rpdstore.open_store(db) as store:
        summary = store.import_file(SEED)
        assert summary.status == "unchanged" and summary.robots == 0
        assert "unchanged" in str(summary)
    assert snapshot(db, tmp_path) == before
    with rpdstore.open_store(db) as store, pytest.raises(ConflictError):
        store.import_file(SEED, force=True)  # forced: read again, and it conflicts


def test_partial_conflict_adds_no_robot(db: str, tmp_path: Path) -> None:
    f = rpd_file(
        tmp_path / "f.db", ["Newbie", "Picasso"], params={"Newbie": [("shape_2D", "[0 1; 0 1]")]}
    )
    before = snapshot(db, tmp_path)
    with rpdstore.open_store(db) as store:
        with pytest.raises(ConflictError, match="'Picasso'"):
            store.import_file(f)
        assert "Newbie" not in store.robots()
    assert snapshot(db, tmp_path) == before


@pytest.mark.parametrize(
    "bad",
    [
        "quirks/raw_ampersand.db",
        "quirks/binary_truncated.bin",
        "quirks/empty_file.db",
        "missing.db",
    ],
)
def test_failing_import_changes_nothing(db: str, tmp_path: Path, bad: str) -> None:
    before = snapshot(db, tmp_path)
    path = LEGACY / bad
    with rpdstore.open_store(db) as store, pytest.raises(InputError) as err:
        store.import_file(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    assert snapshot(db, tmp_path) == before


def test_replace_replaces_that_robot_whole(db: str, tmp_path: Path) -> None:
    others = tmp_path / "others.bin"
    with rpdstore.open_store(db) as store:
        store.export_file(others, robots=["SENA", "Sancho", "SimRobot"], select="Sancho")
    others_before = read_legacy(others).document
    new = rpd_file(
        tmp_path / "picasso.db",
        ["Picasso"],
        params={"Picasso": [("shape_2D", "[0 1 1; 0 0 1]"), ("wheels", "4")]},
        settings={"Picasso": {("HAD_CAMERA", "0"): "[camera]\nid = 1"}},
    )
    with rpdstore.open_store(db) as store:
        summary = store.import_file(new, replace=True)
        assert summary.replaced == ("Picasso",)
        assert store.robots() == ["SENA", "Sancho", "Picasso", "SimRobot"]  # keeps its place
        # The file has no selected_RPD: the replaced robot stays selected.
        assert store.robot_name() == "Picasso"
        assert store.get_param("wheels") == "4"
        assert store.shape_2d() == Shape2D((0.0, 1.0, 1.0), (0.0, 0.0, 1.0))
        assert store.settings_for_module("HAD_CAMERA") == "[camera]\nid = 1"
        # Whole: nothing of the old Picasso survives.
        with pytest.raises(NotFoundError):
            store.get_param("robot_description")
        with pytest.raises(NotFoundError, match="HAD_CAMERA"):
            store.settings_for_module("HAD_GPS")
        store.export_file(others, robots=["SENA", "Sancho", "SimRobot"], select="Sancho")
    assert read_legacy(others).document == others_before


def test_replace_keeps_a_file_selection_note(db: str, tmp_path: Path) -> None:
    new = rpd_file(tmp_path / "sancho.db", ["Sancho"], selected="Sancho")
    with rpdstore.open_store(db) as store:
        summary = store.import_file(new, replace=True)
        assert store.robot_name() == "Picasso"  # the store's selection is kept
        assert any("'Picasso'" in w and "'Sancho'" in w for w in summary.warnings)


def test_imports_cannot_leave_a_store_that_does_not_export(tmp_path: Path, store_url: str) -> None:
    # a.db keeps 'B:global_params' verbatim (no robot B in its RPD_list); b.db then
    # brings robot B, whose parameters are that same table name.  Either the second
    # import is a conflict that changes nothing, or the store exports whole: a store
    # that ordinary imports made but no export can write would leave the user stuck
    # (no command removes an opaque table).
    a = tmp_path / "a.db"
    a.write_bytes(
        write_xml(
            LegacyDocument.from_tables(
                [
                    LegacyTable("RPD_list", ("robot_name",), (("A",),)),
                    LegacyTable("B:global_params", ("param", "value"), (("x", "1"),)),
                ]
            )
        )
    )
    b = rpd_file(tmp_path / "b.db", ["B"], params={"B": [("x", "2")]})
    db = store_url
    with rpdstore.open_store(db) as store:
        store.import_file(a)
    before = snapshot(db, tmp_path)
    with rpdstore.open_store(db) as store:
        try:
            store.import_file(b)
        except ConflictError as e:
            assert "'B:global_params'" in str(e)
            assert snapshot(db, tmp_path) == before
            return
        store.export_file(tmp_path / "all.bin", fmt="binary")


# -- opening stores ------------------------------------------------------------------------


def test_missing_store_is_not_created_by_reads(tmp_path: Path) -> None:
    # SQLite only: a SQLite store is a file, which a read must not create.  A
    # PostgreSQL store is a database (or schema) that is always "there".
    path = tmp_path / "missing.sqlite"
    calls: list[Callable[[rpdstore.Store], object]] = [
        lambda s: s.robots(),
        lambda s: s.robot_name(),
        lambda s: s.get_param("shape_2D"),
        lambda s: s.export_file(tmp_path / "out.db"),
    ]
    for call in calls:
        with rpdstore.open_store(path) as store, pytest.raises(StoreError) as err:
            call(store)
        assert str(path) in str(err.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_store_behind_head_refuses(db: str, tmp_path: Path) -> None:
    set_revision(db, "0000")
    rows_before = row_counts(db)["robot"]
    calls: list[Callable[[rpdstore.Store], object]] = [
        lambda s: s.robots(),
        lambda s: s.get_param("shape_2D"),
        lambda s: s.import_file(LEGACY / "quirks" / "no_bom.db"),
        lambda s: s.select("Sancho"),
        lambda s: s.export_file(tmp_path / "out.db"),
    ]
    for call in calls:
        with rpdstore.open_store(db) as store, pytest.raises(StoreVersionError) as err:
            call(store)
        msg = str(err.value)
        assert "0000" in msg and "run 'rpdstore db upgrade'" in msg
    assert row_counts(db)["robot"] == rows_before
    assert revisions(db) == [("0000",)]
    assert not (tmp_path / "out.db").exists()


# -- export ------------------------------------------------------------------------------------


def test_export_chosen_robots_needs_a_selection_among_them(
    seed: rpdstore.Store, tmp_path: Path
) -> None:
    out = tmp_path / "sancho.db"
    with pytest.raises(ExportError) as err:
        seed.export_file(out, robots=["Sancho"])
    msg = str(err.value)
    assert "'Picasso'" in msg and "--select" in msg
    assert not out.exists()
    with pytest.raises(NotFoundError, match=r"'Picasso'.*'Sancho'"):
        seed.export_file(out, robots=["Sancho"], select="Picasso")
    with pytest.raises(NotFoundError, match="'Nobody'"):
        seed.export_file(out, robots=["Nobody"])
    assert not out.exists()
    assert seed.export_file(out, robots=["Sancho"], select="Sancho") == "xml"
    doc = json.loads(read_legacy(out).document.to_json())
    assert doc["RPD_list"]["records"] == [["Sancho"]]
    assert doc["selected_RPD"]["records"] == [["Sancho"]]
    assert sorted(doc) == sorted(
        ["RPD_list", "selected_RPD", "Sancho:global_params"]
        + [f"Sancho:HAD_SONAR:{a}" for a in SONAR]
    )
    assert seed.robot_name() == "Picasso"  # --select does not change the store


def test_export_to_a_missing_folder_leaves_nothing(seed: rpdstore.Store, tmp_path: Path) -> None:
    out = tmp_path / "no" / "such" / "out.db"
    with pytest.raises(OutputError, match="does not exist"):
        seed.export_file(out)
    # Only the store (and its WAL files) is there.
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith("store.sqlite")] == []
    with pytest.raises(OutputError, match="is a directory"):
        seed.export_file(tmp_path)
    assert leftovers(tmp_path) == []


def test_refused_export_keeps_the_old_file(tmp_path: Path, store_url: str) -> None:
    out = tmp_path / "out.db"
    out.write_bytes(b"old content")
    with rpdstore.open_store(store_url) as store:
        store.import_file(LEGACY / "special_chars.bin")
        with pytest.raises(InputError, match="--format binary"):
            store.export_file(out, fmt="xml")
    assert out.read_bytes() == b"old content"
    assert leftovers(tmp_path) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_export_into_a_read_only_folder_leaves_nothing(
    seed: rpdstore.Store, tmp_path: Path
) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    (folder / "out.db").write_bytes(b"old content")
    folder.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="cannot write"):
            seed.export_file(folder / "out.db")
        assert (folder / "out.db").read_bytes() == b"old content"
        assert leftovers(folder) == []
    finally:
        folder.chmod(0o755)


def test_export_that_fails_mid_write_leaves_the_old_file(tmp_path: Path, store_url: str) -> None:
    # A file-size limit makes the write itself fail (EFBIG) half-way, as a full
    # disk would; this works even as root, unlike a read-only folder.  CPython
    # ignores SIGXFSZ, so the write returns an error instead of killing it.
    db = store_url
    big = rpd_file(
        tmp_path / "big.bin",
        ["R"],
        selected="R",
        settings={"R": {("HAD_X", "0"): "x = 1\n" * 50_000}},
        binary=True,
    )
    with rpdstore.open_store(db) as store:
        store.import_file(big)
    out = tmp_path / "out.db"
    out.write_bytes(b"old content")
    limit = 150_000  # above SQLite's 32 KiB shared-memory file, below the export

    def limit_file_size() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run(
        [str(RPDSTORE), "--db", str(db), "export", str(out)],
        capture_output=True,
        text=True,
        preexec_fn=limit_file_size,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "cannot write" in lines[0]
    assert out.read_bytes() == b"old content"
    assert leftovers(tmp_path) == []


# -- bytes that are not UTF-8 ----------------------------------------------------------------


def test_cp1252_robot_names_and_values(tmp_path: Path, store_url: str) -> None:
    out = tmp_path / "out.db"
    with rpdstore.open_store(store_url) as store:
        store.import_file(LATIN1)
        # The file holds Latin-1/cp1252 bytes (0xE9 = é, 0xF1 = ñ), decoded as such.
        assert store.robots() == ["José", "Señor Bot"]
        assert store.get_param("robot_description", "José") == "robot café"
        assert store.get_param("note", "José") == "Latin-1 byte in the middle: café ok"
        store.export_file(out)
        store.select("José")
        assert store.robot_name() == "José"
    # Exported, the values are the same bytes MRPT read from the file.
    read_back = (LEGACY / "quirks" / "written_latin1_trailing.json").read_text("utf-8")
    assert read_legacy(out).document.to_json() == read_back
