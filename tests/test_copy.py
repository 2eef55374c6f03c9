"""``rpdstore db copy SRC DST``: a whole store into a new or empty one, on any backend.

The source is a SQLite file; the target is each backend's fresh store (SQLite
always, PostgreSQL with ``$RPDSTORE_TEST_PG_URL``), and a copy back out of it
into SQLite must give the same store again.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from typer.testing import CliRunner, Result

import rpdstore
from rpdstore import StoreError, StoreVersionError
from rpdstore.cli import app
from rpdstore.db import copy as db_copy
from rpdstore.db.copy import copy_store
from rpdstore.db.engine import display_name, resolve_url
from rpdstore.db.schema import metadata
from rpdstore.importers.csimpledb.binary import write_binary
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"
EXTRA = LEGACY / "extra_tables.db"


def invoke(*args: str | Path) -> Result:
    return CliRunner().invoke(app, [str(a) for a in args])


def nul_file(path: Path) -> Path:
    """A binary file whose values carry NUL bytes (which PostgreSQL text cannot)."""
    doc = LegacyDocument.from_tables(
        [
            LegacyTable("RPD_list", ("robot_name",), (("N\x00ul",),)),
            LegacyTable("N\x00ul:global_params", ("param", "value"), (("k\x00", "v\x00\u2400"),)),
            LegacyTable("N\x00ul:HAD_X:0", ("config",), (("[x]\x00",),)),
        ]
    )
    path.write_bytes(write_binary(doc))
    return path


def rows(store: str) -> dict[str, list[tuple[Any, ...]]]:
    """Every table of the schema, every row in id order, read through the schema's types."""
    engine = sa.create_engine(resolve_url(store))
    try:
        with engine.connect() as conn:
            return {
                t.name: [
                    tuple(r) for r in conn.execute(sa.select(t).order_by(*t.primary_key.columns))
                ]
                for t in metadata.sorted_tables
            }
    finally:
        engine.dispose()


def export(store: str, out: Path) -> bytes:
    with rpdstore.open_store(store) as s:
        s.export_file(out, fmt="binary")
    return out.read_bytes()


@pytest.fixture
def source(tmp_path: Path) -> str:
    """A SQLite store with three files imported (provenance, opaque tables, NULs)."""
    path = str(tmp_path / "source.sqlite")
    with rpdstore.open_store(path) as store:
        store.import_file(SEED)
        store.import_file(EXTRA, on_conflict="skip")
        store.import_file(nul_file(tmp_path / "nul.bin"))
        store.select("Sancho")
    return path


def test_copy_keeps_every_row_and_reads_back_the_same(
    source: str, store_url: str, tmp_path: Path
) -> None:
    result = copy_store(source, store_url)
    assert result.rows == {t: len(r) for t, r in rows(source).items()}
    assert str(result) == (
        f"copied {display_name(resolve_url(source))} to {display_name(resolve_url(store_url))}: "
        f"{result.rows['robot']} robots, {sum(result.rows.values())} rows in "
        f"{len(metadata.tables)} tables"
    )
    assert rows(store_url) == rows(source)  # ids, provenance and timestamps included
    assert export(store_url, tmp_path / "b.bin") == export(source, tmp_path / "a.bin")
    with rpdstore.open_store(store_url) as store:
        assert store.robot_name() == "Sancho"
        assert store.get_param("k\x00", "N\x00ul") == "v\x00\u2400"
        # Provenance came along: the same file is "unchanged" in the copy too.
        assert store.import_file(SEED).status == "unchanged"
        # New rows get fresh ids (PostgreSQL's sequences were moved past the copied ones).
        extra = tmp_path / "more.bin"
        extra.write_bytes(
            write_binary(
                LegacyDocument.from_tables(
                    [
                        LegacyTable("RPD_list", ("robot_name",), (("New",),)),
                        LegacyTable("New:HAD_Y:0", ("config",), (("[y]",),)),
                        LegacyTable("loose", ("a",), (("1",),)),
                    ]
                )
            )
        )
        store.import_file(extra)
        assert store.settings_for_module("HAD_Y", robot="New") == "[y]"


def test_copy_back_out_gives_the_same_store(source: str, store_url: str, tmp_path: Path) -> None:
    copy_store(source, store_url)
    back = str(tmp_path / "back.sqlite")
    copy_store(store_url, back)
    assert rows(back) == rows(source)


def test_copy_refuses_a_target_with_rows(source: str, store_url: str, tmp_path: Path) -> None:
    with rpdstore.open_store(store_url) as store:
        store.import_file(LEGACY / "quirks" / "no_bom.db")
    before = rows(store_url)
    with pytest.raises(StoreError, match=r"is not empty \(table '\w+' has rows\)"):
        copy_store(source, store_url)
    assert rows(store_url) == before


def test_copy_into_an_empty_store_at_head(source: str, store_url: str) -> None:
    assert invoke("--db", store_url, "db", "upgrade").exit_code == 0
    copy_store(source, store_url)
    assert rows(store_url) == rows(source)


def test_copy_refuses_a_source_behind_head_and_itself(source: str, store_url: str) -> None:
    with pytest.raises(StoreError, match="onto itself"):
        copy_store(source, source)
    engine = sa.create_engine(resolve_url(source))
    with engine.begin() as conn:
        conn.execute(sa.text("UPDATE alembic_version SET version_num = '0000'"))
    engine.dispose()
    with pytest.raises(StoreVersionError, match="run 'rpdstore db upgrade'"):
        copy_store(source, store_url)


def test_failed_copy_leaves_the_target_as_it_was(
    source: str, store_url: str, backend: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(*args: object) -> None:
        raise RuntimeError("copy failed at the end")

    monkeypatch.setattr(db_copy, "reset_id_sequences", boom)
    with pytest.raises(RuntimeError, match="copy failed at the end"):
        copy_store(source, store_url)
    if backend == "sqlite":
        assert not Path(store_url).exists()  # the file this copy created is gone
    else:
        engine = sa.create_engine(store_url)
        try:
            assert sa.inspect(engine).get_table_names() == []  # not even alembic_version
        finally:
            engine.dispose()


def test_cli_copy(source: str, store_url: str) -> None:
    result = invoke("db", "copy", source, store_url)
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith(f"copied {source} to {display_name(resolve_url(store_url))}: ")
    assert rows(store_url) == rows(source)
    again = invoke("db", "copy", source, store_url)
    assert again.exit_code == 1
    lines = again.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "is not empty" in lines[0]
    missing = invoke("db", "copy", Path(source).parent / "missing.sqlite", store_url)
    assert missing.exit_code == 1 and "no store at" in missing.stderr
