"""The acceptance criterion: legacy file -> store -> legacy file loses nothing MRPT reads.

Every loading vector in MANIFEST.json is imported into a fresh SQLite store and
exported again; what MRPT would read from the export must be what real MRPT read
from the vector (its ``read_back`` JSON, compared as text), and a file MRPT wrote
from exactly that content must come back byte for byte.
"""

from __future__ import annotations

import itertools
import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import rpdstore
from rpdstore.cli import app
from rpdstore.errors import InputError
from rpdstore.importers.csimpledb.binary import write_binary
from rpdstore.importers.csimpledb.document import (
    LegacyDocument,
    LegacyTable,
    from_bytes,
    to_bytes,
)
from rpdstore.importers.csimpledb.files import read_legacy
from rpdstore.importers.csimpledb.writer import write_xml

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
VECTORS: list[dict[str, Any]] = json.loads((LEGACY / "MANIFEST.json").read_text("utf-8"))["vectors"]
LOADING = [v for v in VECTORS if v["loads"]]
LATIN1 = "quirks/written_latin1_trailing.db"
RUNNER = CliRunner()
#: Numbers the stores of property-test examples (each example needs a fresh one).
_EXAMPLE = itertools.count()


def _ids(vs: list[dict[str, Any]]) -> list[str]:
    return [v["file"] for v in vs]


def container(name: str) -> str:
    """The container a vector is in, as ``rpdstore export --format`` spells it."""
    if name.endswith(".gz"):
        return "gzip"
    if name.endswith(".bin"):
        return "binary"
    return "xml"


def read_back(v: dict[str, Any]) -> str:
    path: Path = LEGACY / v["read_back"]
    return path.read_text("utf-8")


def written_by_mrpt_as_read(v: dict[str, Any]) -> bool:
    """MRPT wrote the file from content that MRPT reads back unchanged: its bytes are golden."""
    if not v["kind"].startswith(("saveAsXML", "CArchive")) or not v.get("written_from"):
        return False
    written = json.loads((LEGACY / v["written_from"]).read_text("utf-8"))
    return bool(written == json.loads(read_back(v)))


GOLDEN = [v for v in LOADING if written_by_mrpt_as_read(v)]


def imported(location: str, source: Path) -> rpdstore.Store:
    store = rpdstore.open_store(location)
    store.import_file(source)
    return store


def dump(path: Path) -> str:
    return read_legacy(path).document.to_json()


def test_vector_selection() -> None:
    # Guards the parametrisation below against a manifest or a filter that drifts.
    assert len(LOADING) == 33
    assert {container(v["file"]) for v in LOADING} == {"xml", "binary", "gzip"}
    assert set(_ids(GOLDEN)) == {
        "seed_example.db",
        "seed_example.bin",
        "seed_example.bin.gz",
        "special_chars.bin",
        "extra_tables.db",
        "fleet_200.db",
        LATIN1,
    }


@pytest.mark.parametrize("v", LOADING, ids=_ids(LOADING))
def test_export_in_same_container_dumps_as_mrpt_read_it(
    v: dict[str, Any], tmp_path: Path, store_url: str
) -> None:
    source = LEGACY / v["file"]
    fmt = container(v["file"])
    out = tmp_path / ("out" + {"xml": ".db", "binary": ".bin", "gzip": ".bin.gz"}[fmt])
    with imported(store_url, source) as store:
        assert store.export_file(out, fmt=fmt) == fmt
    assert read_legacy(out).format == fmt
    assert dump(out) == read_back(v)
    # The same through the command users run.
    result = RUNNER.invoke(app, ["legacy", "dump", str(out)])
    assert result.exit_code == 0, result.stderr
    assert result.stdout == read_back(v)


@pytest.mark.parametrize("v", GOLDEN, ids=_ids(GOLDEN))
def test_mrpt_written_file_comes_back_byte_for_byte(
    v: dict[str, Any], tmp_path: Path, store_url: str
) -> None:
    source = LEGACY / v["file"]
    fmt = container(v["file"])
    out = tmp_path / "out"
    with imported(store_url, source) as store:
        store.export_file(out, fmt=fmt)
    if v["file"] == LATIN1:
        # MRPT's writer copied a NUL and leaked heap bytes after each value ending in
        # a Latin-1 lead byte (FORMAT.md §2, "Writer bug"); those bytes are noise
        # that differs run to run and that MRPT's reader skips. We write the value
        # cleanly instead, so the file differs but MRPT reads the same content.
        assert b"\x00" in source.read_bytes()
        assert out.read_bytes() != source.read_bytes()
        assert b"\x00" not in out.read_bytes()
        assert dump(out) == read_back(v)
    else:
        assert out.read_bytes() == source.read_bytes()


#: Vectors whose content no XML file carries through MRPT, and the table the
#: writer names when it refuses.
XML_REFUSES = {"special_chars.bin": " spaced table name "}


@pytest.mark.parametrize("fmt", ["binary", "xml"])
@pytest.mark.parametrize("v", LOADING, ids=_ids(LOADING))
def test_cross_format_export_reads_back_the_same(
    v: dict[str, Any], fmt: str, tmp_path: Path, store_url: str
) -> None:
    out = tmp_path / "out.any"
    with imported(store_url, LEGACY / v["file"]) as store:
        if fmt == "xml" and v["file"] in XML_REFUSES:
            with pytest.raises(InputError) as err:
                store.export_file(out, fmt=fmt)
            message = str(err.value)
            assert "\n" not in message
            assert f"table {XML_REFUSES[v['file']]!r}" in message
            assert "--format binary" in message
            assert str(out) in message
            assert not out.exists()
            return
        store.export_file(out, fmt=fmt)
    assert read_legacy(out).format == fmt
    assert dump(out) == read_back(v)


def test_cli_xml_refusal_is_one_line(tmp_path: Path, store_url: str) -> None:
    db = store_url
    with rpdstore.open_store(db) as store:
        store.import_file(LEGACY / "special_chars.bin")
    result = RUNNER.invoke(app, ["--db", str(db), "export", str(tmp_path / "x.db")])
    assert result.exit_code == 1
    assert result.exception is None or isinstance(result.exception, SystemExit)
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:")
    assert "table ' spaced table name '" in lines[0] and "--format binary" in lines[0]
    assert not (tmp_path / "x.db").exists()


# -- property: any Fleet-shaped document survives file -> store -> file -------------------


def _canon(s: str) -> str:
    """The document string for the bytes of ``s`` (one string per byte string)."""
    return from_bytes(to_bytes(s))


def _strings(*, nul: bool, drop: bytes = b"") -> st.SearchStrategy[str]:
    """Text mixed with random bytes (often not UTF-8), optionally with NUL bytes."""
    text = st.text(alphabet=st.characters(codec="utf-8"), max_size=6).map(
        lambda s: s.encode("utf-8")
    )
    raw = st.binary(min_size=1, max_size=3)
    remove = drop if nul else drop + b"\x00"

    def join(chunks: list[bytes]) -> str:
        data = b"".join(chunks)
        for b in remove:
            data = data.replace(bytes([b]), b"")
        return from_bytes(data)

    return st.lists(st.one_of(text, raw), max_size=4).map(join)


def _xml_names() -> st.SearchStrategy[str]:
    return st.from_regex(r"[A-Za-z_][A-Za-z0-9_.\-]{0,7}", fullmatch=True).filter(
        lambda n: n != "PRE"
    )


@st.composite
def fleet_documents(draw: Callable[..., Any], *, nul: bool) -> LegacyDocument:
    """RPD_list, selected_RPD, global_params, module tables and opaque extras."""
    text = _strings(nul=nul)
    part = _strings(nul=nul, drop=b":")  # a module or alias: no ':'
    lines = st.lists(text, max_size=5)
    config = st.tuples(lines, st.sampled_from(["\n", "\r\n"])).map(lambda t: t[1].join(t[0]))

    if nul:
        fields = st.lists(text, max_size=4).map(tuple)
    else:
        # XML carries only field names that are XML names, distinct ignoring case.
        fields = st.lists(_xml_names(), max_size=4, unique_by=str.lower).map(tuple)

    @st.composite
    def opaque(draw2: Callable[..., Any], name: st.SearchStrategy[str]) -> LegacyTable:
        f: tuple[str, ...] = draw2(fields)
        recs = draw2(st.lists(st.tuples(*(text for _ in f)), max_size=3))
        return LegacyTable(draw2(name), f, tuple(recs))

    robots: list[str] = draw(st.lists(text, max_size=4))
    tables: list[LegacyTable] = []
    if robots or draw(st.booleans()):
        tables.append(LegacyTable("RPD_list", ("robot_name",), tuple((r,) for r in robots)))
    selected = draw(st.one_of(st.none(), st.sampled_from(robots) if robots else st.none(), text))
    if selected is not None:
        tables.append(LegacyTable("selected_RPD", ("selected_robot",), ((selected,),)))
    for r in robots:
        params = draw(st.lists(st.tuples(text, text), max_size=4))
        if params or draw(st.booleans()):
            tables.append(LegacyTable(f"{r}:global_params", ("param", "value"), tuple(params)))
        aliases = st.one_of(st.integers(0, 12).map(str), part)
        for module, alias, cfg in draw(
            st.lists(st.tuples(part.filter(bool), aliases, config), max_size=3)
        ):
            tables.append(LegacyTable(f"{r}:{module}:{alias}", ("config",), ((cfg,),)))
        if draw(st.booleans()):
            tables.append(draw(opaque(st.just(f"{r}:log"))))
    tables += draw(st.lists(opaque(text), max_size=3))
    canon = [
        LegacyTable(
            _canon(t.name),
            tuple(map(_canon, t.fields)),
            tuple(tuple(map(_canon, rec)) for rec in t.records),
        )
        for t in tables
    ]
    return LegacyDocument.from_tables(canon)


def _through_store(tmp: Path, location: str, data: bytes, suffix: str, fmt: str) -> LegacyDocument:
    """Import ``data`` into the fresh store ``location`` and export it as ``fmt``.

    Returns what MRPT reads back from the export.
    """
    source = tmp / f"in{suffix}"
    source.write_bytes(data)
    out = tmp / f"out{suffix}"
    with rpdstore.open_store(location) as store:
        store.import_file(source)
        store.export_file(out, fmt=fmt)
    return read_legacy(out).document


# Function-scoped fixtures are shared by all examples of a @given test, so each
# example gets its own folder and asks the ``new_store`` factory for its own
# fresh store (the health check against such fixtures does not apply).
PROPERTY = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@PROPERTY
@given(fleet_documents(nul=True))
def test_any_document_survives_binary_store_binary(
    new_store: Callable[[str], str], doc: LegacyDocument
) -> None:
    data = write_binary(doc)
    with tempfile.TemporaryDirectory(prefix="rpdstore-prop-") as tmp:
        store = new_store(f"p{next(_EXAMPLE)}")
        assert _through_store(Path(tmp), store, data, ".bin", "binary") == doc
        assert (Path(tmp) / "out.bin").read_bytes() == data


@PROPERTY
@given(fleet_documents(nul=False))
def test_any_document_survives_xml_store_xml(
    new_store: Callable[[str], str], doc: LegacyDocument
) -> None:
    data = write_xml(doc)
    with tempfile.TemporaryDirectory(prefix="rpdstore-prop-") as tmp:
        store = new_store(f"p{next(_EXAMPLE)}")
        assert _through_store(Path(tmp), store, data, ".db", "xml") == doc
