"""The binary and gzip CSimpleDatabase codec against the MRPT vectors and hostile input."""

from __future__ import annotations

import contextlib
import json
import random
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rpdstore.errors import InputError
from rpdstore.importers.csimpledb.binary import (
    MAX_EMPTY_RECORDS,
    detect_format,
    gunzip,
    read_binary,
    write_binary,
    write_gzip,
)
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable, from_bytes

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
VECTORS: list[dict[str, Any]] = json.loads((LEGACY / "MANIFEST.json").read_text("utf-8"))["vectors"]
BINARY = [v for v in VECTORS if v["file"].endswith((".bin", ".bin.gz"))]
LOADS = [v for v in BINARY if v["loads"]]
REJECTED = [v for v in BINARY if not v["loads"]]
SEED = (LEGACY / "seed_example.bin").read_bytes()

DB_HEADER = b"\x8fCSimpleDatabase\x00"
TABLE_HEADER = b"\x94CSimpleDatabaseTable\x00"


def _ids(vs: list[dict[str, Any]]) -> list[str]:
    return [v["file"] for v in vs]


def _load(path: Path) -> LegacyDocument:
    data = path.read_bytes()
    if path.name.endswith(".gz"):
        data = gunzip(data, str(path))
    return read_binary(data, str(path))


def _u32(n: int) -> bytes:
    return struct.pack("<I", n)


def _s(b: bytes) -> bytes:
    return _u32(len(b)) + b


def _one_table(body: bytes, name: bytes = b"t") -> bytes:
    """A current-header stream holding one table whose payload is ``body``."""
    return DB_HEADER + _u32(1) + _s(name) + TABLE_HEADER + body + b"\x88\x88"


# -- the MRPT vectors ----------------------------------------------------------------


def test_manifest_has_binary_vectors() -> None:
    assert len(LOADS) >= 6 and len(REJECTED) >= 3


@pytest.mark.parametrize("vector", LOADS, ids=_ids(LOADS))
def test_reads_what_mrpt_read(vector: dict[str, Any]) -> None:
    doc = _load(LEGACY / vector["file"])
    expected_text = (LEGACY / vector["read_back"]).read_text("utf-8")
    assert doc.to_json_obj() == json.loads(expected_text)
    assert doc.to_json() == expected_text


WRITTEN = [
    v
    for v in LOADS
    if v.get("written_from")
    and json.loads((LEGACY / v["written_from"]).read_text("utf-8"))
    == json.loads((LEGACY / v["read_back"]).read_text("utf-8"))
]


@pytest.mark.parametrize("vector", WRITTEN, ids=_ids(WRITTEN))
def test_writes_what_mrpt_wrote(vector: dict[str, Any]) -> None:
    source = json.loads((LEGACY / vector["written_from"]).read_text("utf-8"))
    payload = write_binary(LegacyDocument.from_json_obj(source))
    expected = (LEGACY / vector["file"]).read_bytes()
    if vector["file"].endswith(".gz"):
        assert write_gzip(payload) == expected
        assert gunzip(expected) == payload
    else:
        assert payload == expected


def test_all_mrpt_written_vectors_are_write_tested() -> None:
    assert {v["file"] for v in WRITTEN} >= {
        "seed_example.bin",
        "seed_example.bin.gz",
        "special_chars.bin",
    }


EXPECTED_PROBLEM = {
    "binary_version1.bin": "unknown serialization version 1 of class 'CSimpleDatabase'",
    "binary_truncated.bin": "truncated: ",
    "binary_missing_end_flag.bin": "end flag of class 'CSimpleDatabase' missing",
}


@pytest.mark.parametrize("vector", REJECTED, ids=_ids(REJECTED))
def test_rejects_what_mrpt_rejected(vector: dict[str, Any]) -> None:
    path = LEGACY / vector["file"]
    assert (LEGACY / (vector["file"] + ".error.txt")).is_file()
    with pytest.raises(InputError) as info:
        _load(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path) + ": ")
    assert info.value.path == str(path)
    assert EXPECTED_PROBLEM[path.name] in info.value.problem


def _fixture_files() -> list[Path]:
    return sorted(
        p for p in LEGACY.rglob("*") if p.is_file() and p.name.endswith((".db", ".bin", ".bin.gz"))
    )


@pytest.mark.parametrize("path", _fixture_files(), ids=lambda p: str(p.relative_to(LEGACY)))
def test_detect_format(path: Path) -> None:
    expected = {".db": "xml", ".bin": "binary", ".gz": "gzip"}[path.suffix]
    assert detect_format(path.read_bytes()) == expected


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"", "xml"),
        (b"\xef\xbb\xbf<?xml version='1.0'?>", "xml"),
        (b"\xff\xfe<\x00?\x00", "xml"),
        (b"\x8fCSimpleDatabase", "binary"),
        (b"\x99mrpt::db::CSimpleDatabase\x00", "binary"),
        (b"\x0f\x00\x00\x00CSimpleDatabase\x00\x00\x00\x00", "binary"),
        (b"\x94CSimpleDatabaseTable\x00", "xml"),
        (b"\x1f\x8b\x08", "gzip"),
    ],
)
def test_detect_format_edge_cases(data: bytes, expected: str) -> None:
    assert detect_format(data) == expected


# -- MRPT reader rules ---------------------------------------------------------------


def test_trailing_bytes_after_end_flag_are_ignored() -> None:
    assert read_binary(SEED + b"garbage\x00\xff") == read_binary(SEED)


def test_duplicate_tables_last_wins_in_map_order() -> None:
    a1 = LegacyTable("b", ("f",), (("first",),))
    a2 = LegacyTable("b", ("f",), (("second",),))
    c = LegacyTable("A", (), ((), ()))
    stream = write_binary(LegacyDocument((a1, c, a2)))  # unsorted, duplicated on purpose
    doc = read_binary(stream)
    assert doc == LegacyDocument((c, a2))


def test_zero_field_records_are_kept() -> None:
    doc = read_binary(_one_table(_u32(3) + _u32(0)))
    assert doc.tables == (LegacyTable("t", (), ((), (), ())),)


def test_old_header_with_nonzero_high_bytes_is_rejected() -> None:
    with pytest.raises(InputError, match="class name length too large"):
        read_binary(b"\x0f\x01\x00\x00CSimpleDatabase")


@pytest.mark.parametrize(
    ("stream", "problem"),
    [
        (b"\xf9" + b"C" * 121, "class name length 121 > 120"),
        (b"\x90CSimpleDatabaseX\x00", "unknown class name"),
        (b"\x94CSimpleDatabaseTable\x00" + _u32(0) + b"\x88", "unknown class name"),
        (DB_HEADER + _u32(1) + _s(b"t") + DB_HEADER, "unknown class name"),
        (b"\x8fCSimpleDatabase\x02" + _u32(0) + b"\x88", "unknown serialization version 2"),
        (DB_HEADER + _u32(0) + b"\x87", "end flag of class 'CSimpleDatabase' missing"),
        (_one_table(_u32(0) + _u32(0))[:-2] + b"\x00", "of class 'CSimpleDatabaseTable'"),
    ],
)
def test_rejects_corrupt_headers(stream: bytes, problem: str) -> None:
    with pytest.raises(InputError) as info:
        read_binary(stream, "x.bin")
    assert problem in info.value.problem


def test_namespaced_names_on_both_objects() -> None:
    ns_db = b"\x99mrpt::db::CSimpleDatabase\x00"
    ns_table = b"\x9emrpt::db::CSimpleDatabaseTable\x00"
    stream = ns_db + _u32(1) + _s(b"t") + ns_table + _u32(0) + _u32(1) + _s(b"f") + b"\x88\x88"
    assert read_binary(stream).tables == (LegacyTable("t", ("f",), ()),)


# -- hostile input -------------------------------------------------------------------


def test_every_prefix_of_seed_is_truncated() -> None:
    for n in range(len(SEED)):
        with pytest.raises(InputError) as info:
            read_binary(SEED[:n], "seed.bin")
        assert info.value.problem.startswith("truncated: "), (n, str(info.value))
        assert "\n" not in str(info.value)
    assert read_binary(SEED[: len(SEED)])


def test_random_bytes_and_mutations_only_raise_input_error() -> None:
    rng = random.Random(20240613)
    for _ in range(2000):
        blob = rng.randbytes(rng.randrange(0, 200))
        if rng.random() < 0.5:
            blob = DB_HEADER + blob
        with pytest.raises(InputError):
            read_binary(blob)
    for _ in range(3000):
        mutated = bytearray(SEED)
        for _ in range(rng.randrange(1, 4)):
            mutated[rng.randrange(len(mutated))] = rng.randrange(256)
        try:
            read_binary(bytes(mutated))
        except InputError as e:
            assert "\n" not in str(e)


def test_huge_string_length_claim() -> None:
    stream = DB_HEADER + _u32(1) + _u32(0xFFFFFFFF) + b"abc"
    with pytest.raises(InputError) as info:
        read_binary(stream, "big.bin")
    assert info.value.problem == (
        "truncated: table name needs 4294967295 bytes at offset 25, only 3 left"
    )


def test_huge_value_length_claim_names_table_record_and_field() -> None:
    body = _u32(1) + _u32(1) + _s(b"f") + _u32(0xFFFFFF00) + b"\x88"
    with pytest.raises(InputError) as info:
        read_binary(_one_table(body))
    assert info.value.table == "t"
    assert "value of record 0 field 'f' needs 4294967040 bytes" in info.value.problem


def test_huge_record_count_with_zero_fields() -> None:
    with pytest.raises(InputError, match="with no fields exceeds"):
        read_binary(_one_table(_u32(0xFFFFFFFF) + _u32(0)))
    with pytest.raises(InputError, match="with no fields exceeds"):
        read_binary(_one_table(_u32(MAX_EMPTY_RECORDS + 1) + _u32(0)))


def test_huge_record_count_with_fields() -> None:
    with pytest.raises(InputError, match="records of 2 fields need at least"):
        read_binary(_one_table(_u32(0xFFFFFFFF) + _u32(2) + _s(b"a") + _s(b"b")))


def test_message_is_one_line_even_for_newline_names() -> None:
    stream = DB_HEADER + _u32(1) + _s(b"multi\nline\r") + TABLE_HEADER + _u32(5)
    with pytest.raises(InputError) as info:
        read_binary(stream, "nl.bin")
    assert "\n" not in str(info.value) and "\r" not in str(info.value)
    assert info.value.table == "multi\nline\r"


def test_write_rejects_ragged_records() -> None:
    doc = LegacyDocument((LegacyTable("t", ("a", "b"), (("1",),)),))
    with pytest.raises(InputError, match="record 0 has 1 values for 2 fields"):
        write_binary(doc)


# -- gzip ----------------------------------------------------------------------------

GZ = (LEGACY / "seed_example.bin.gz").read_bytes()


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\x1f\x8b",
        GZ[:10],
        GZ[: len(GZ) // 2],
        GZ[:-1],
        GZ[:-4] + bytes([GZ[-4] ^ 1]) + GZ[-3:],  # ISIZE
        GZ[:-8] + bytes([GZ[-8] ^ 1]) + GZ[-7:],  # CRC32
        GZ[:3] + b"\xff" + GZ[4:],  # reserved FLG bits
        b"PK\x03\x04not gzip",
        GZ[:10] + b"\xff" * 40,
    ],
    ids=lambda d: f"{len(d)}b",
)
def test_corrupt_gzip(data: bytes) -> None:
    with pytest.raises(InputError) as info:
        gunzip(data, "bad.gz")
    assert str(info.value).startswith("bad.gz: not a valid gzip stream: ")
    assert "\n" not in str(info.value)


def test_gunzip_random_corruptions_only_raise_input_error() -> None:
    rng = random.Random(7)
    for _ in range(500):
        mutated = bytearray(GZ)
        mutated[rng.randrange(len(mutated))] ^= 1 << rng.randrange(8)
        with contextlib.suppress(InputError):  # anything else escaping is a bug
            read_binary(gunzip(bytes(mutated)))


def test_gunzip_is_bounded() -> None:
    bomb = write_gzip(b"\x00" * 5_000_000)
    with pytest.raises(InputError, match="inflates to more than 1000000 bytes"):
        gunzip(bomb, "bomb.gz", limit=1_000_000)


def test_gunzip_members_and_trailing_garbage_like_gzread() -> None:
    assert gunzip(write_gzip(b"ab") + write_gzip(b"cd") + b"\x00junk") == b"abcd"


def test_write_gzip_header() -> None:
    z = write_gzip(SEED)
    assert z[:10] == b"\x1f\x8b\x08\x00\x00\x00\x00\x00\x04\x03"
    assert z == GZ


# -- properties ----------------------------------------------------------------------

_raw = st.one_of(
    st.binary(max_size=12),
    st.text(max_size=8).map(lambda s: s.encode("utf-8")),
    st.sampled_from([b"", b"\x00", b"a\x00b", b" \t\r\n", b"\x80\xff\xdc"]),
)
doc_strings = _raw.map(from_bytes)


@st.composite
def legacy_tables(draw: st.DrawFn) -> LegacyTable:
    name = draw(doc_strings)
    fields = tuple(draw(st.lists(doc_strings, max_size=4)))
    row = st.tuples(*[doc_strings] * len(fields))
    records = tuple(draw(st.lists(row, max_size=4)))
    return LegacyTable(name, fields, records)


documents = st.lists(legacy_tables(), max_size=6).map(LegacyDocument.from_tables)


@settings(max_examples=300, deadline=None)
@given(documents)
def test_write_then_read_round_trips(doc: LegacyDocument) -> None:
    stream = write_binary(doc)
    assert detect_format(stream) == "binary"
    assert read_binary(stream) == doc
    assert write_binary(read_binary(stream)) == stream


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=4096))
def test_gzip_round_trips(payload: bytes) -> None:
    z = write_gzip(payload)
    assert detect_format(z) == "gzip"
    assert gunzip(z) == payload


def test_doc_strings_cover_surrogates() -> None:
    assert from_bytes(b"\x80\xff") == "\udc80\udcff"
