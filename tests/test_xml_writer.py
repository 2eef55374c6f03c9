"""The XML writer: MRPT's ``saveAsXML`` byte for byte, and where we deliberately go beyond it."""

from __future__ import annotations

import json
import pathlib
import re
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from lxml import etree

from rpdstore.errors import InputError
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.writer import write_xml

LEGACY = pathlib.Path(__file__).parent / "fixtures" / "legacy"
HEAD = b'\xef\xbb\xbf<?xml version="1.0" encoding="utf-8"?>\n'
LATIN1 = "quirks/written_latin1_trailing.db"


def load(rel: str) -> Any:
    return json.loads((LEGACY / rel).read_text(encoding="utf-8"))


def doc_of(rel: str) -> LegacyDocument:
    return LegacyDocument.from_json_obj(load(rel))


def one_table(name: str, fields: tuple[str, ...], *records: tuple[str, ...]) -> LegacyDocument:
    return LegacyDocument((LegacyTable(name, fields, records),))


def golden_vectors() -> list[dict[str, Any]]:
    """saveAsXML captures that MRPT reads back as written: their bytes are the target."""
    vectors: list[dict[str, Any]] = load("MANIFEST.json")["vectors"]
    return [
        v
        for v in vectors
        if v["kind"].startswith("saveAsXML")
        and v["file"] != LATIN1
        and load(v["written_from"]) == load(v["read_back"])
    ]


def test_golden_selection_is_not_empty() -> None:
    # special_chars is left out on purpose (MRPT's load changes it; tested below).
    assert {v["file"] for v in golden_vectors()} == {
        "seed_example.db",
        "extra_tables.db",
        "fleet_200.db",
    }


@pytest.mark.parametrize("vector", golden_vectors(), ids=lambda v: str(v["file"]))
def test_golden_bytes(vector: dict[str, Any]) -> None:
    assert write_xml(doc_of(vector["written_from"])) == (LEGACY / vector["file"]).read_bytes()


def test_latin1_trailing_byte_is_a_char_ref_not_a_heap_leak() -> None:
    # MRPT's capture holds a NUL plus heap garbage after each trailing 0xE9 (FORMAT.md
    # section 2, "Writer bug"); no correct writer reproduces it.  Ours writes every
    # non-UTF-8 byte as &#N;, which MRPT's reader decodes to that one byte.
    out = write_xml(doc_of("quirks/written_latin1_trailing.input.json"))
    assert b"\x00" not in out
    assert b"<robot_name>Jos&#233;</robot_name>" in out
    assert b"<value>robot caf&#233;</value>" in out
    assert b'<table name="Jos&#233;:global_params">' in out
    # Otherwise it is MRPT's file: drop the leak, turn the raw Latin-1 bytes into refs.
    mrpt = re.sub(rb"\x00[^<]*", b"", (LEGACY / LATIN1).read_bytes())
    mrpt = mrpt.replace(b"\xe9", b"&#233;").replace(b"\xf1", b"&#241;")
    assert out == mrpt


# (what saveAsXML wrote for special_chars.input.json, what MRPT read back from it
# and we write for that read-back, what we write for the input itself).
SPECIAL_EDGES = [
    (
        b"<value>   padded value   </value>",
        b"<value>padded value</value>",
        b"<value>&#32;&#32;&#32;padded value&#32;&#32;&#32;</value>",
    ),
    (b"<value>    </value>", b"<value></value>", b"<value>&#32;&#32;&#32;&#32;</value>"),
    (b"<value>\t\n</value>", b"<value></value>", b"<value>&#9;&#10;</value>"),
    (
        b"<value>\nstarts and ends with a newline\n</value>",
        b"<value>starts and ends with a newline</value>",
        b"<value>&#10;starts and ends with a newline&#10;</value>",
    ),
    (b"<value> 0.5 </value>", b"<value>0.5</value>", b"<value>&#32;0.5&#32;</value>"),
    (b"9600\n</config>", b"9600</config>", b"9600&#10;</config>"),
    (b"spaces   \r\n</config>", b"spaces</config>", b"spaces&#32;&#32;&#32;&#13;&#10;</config>"),
    (
        b"&apos;single&apos;\n</config>",
        b"&apos;single&apos;</config>",
        b"&apos;single&apos;&#10;</config>",
    ),
    # <a b/> reads back as field "a" (attribute b); we refuse "a b" (see errors).
    (b"\t\t\t<a b/>\n", b"\t\t\t<a/>\n", b"\t\t\t<a/>\n"),
]


def special_db_with(column: int) -> bytes:
    data = (LEGACY / "special_chars.db").read_bytes()
    for edge in SPECIAL_EDGES:
        assert data.count(edge[0]) == 1, edge[0]
        data = data.replace(edge[0], edge[column])
    return data


def test_special_chars_read_back() -> None:
    # Not special_chars.db's bytes: that file is the *input* written raw, and the
    # read-back has lost what MRPT's load trims (edge whitespace) or misreads
    # (<a b/>).  Everything else (escapes, CRLF, control bytes, UTF-8) is identical.
    assert write_xml(doc_of("special_chars.json")) == special_db_with(1)


def test_special_chars_input_edges_become_char_refs() -> None:
    obj = load("special_chars.input.json")
    obj[" spaced table name "]["fields"] = ["a", "c"]
    out = write_xml(LegacyDocument.from_json_obj(obj))
    # Exactly MRPT's bytes except at the edges of padded values: inner whitespace,
    # CRLF and control bytes stay raw, as saveAsXML writes them.
    assert out == special_db_with(2)
    assert b"<value>col1\tcol2\t\tcol4</value>" in out
    assert b"/dev/video0   \n  resolution" in out
    assert b"<value>a\x01b\x0bc\x0cd\x7fe</value>" in out


def test_special_chars_input_refuses_field_with_space() -> None:
    with pytest.raises(InputError, match="'a b' is not an XML name") as e:
        write_xml(doc_of("special_chars.input.json"))
    assert e.value.table == " spaced table name "


BAD = [
    ("nul in table name", one_table("bad\x00name", ("v",), ("x",)), "NUL"),
    ("nul in field name", one_table("t", ("a\x00b",), ("x",)), "NUL"),
    ("nul in value", one_table("t", ("v",), ("x\x00y",)), "NUL"),
    ("empty field name", one_table("t", ("",), ("x",)), "not an XML name"),
    ("space in field name", one_table("t", ("a b",)), "not an XML name"),
    ("digit first", one_table("t", ("1st",)), "not an XML name"),
    ("hyphen first", one_table("t", ("-x",)), "not an XML name"),
    ("markup in field name", one_table("t", ("a<b",)), "not an XML name"),
    ("non-UTF-8 field name", one_table("t", ("caf\udce9",)), "not an XML name"),
    ("case twins", one_table("t", ("Value", "value"), ("1", "1"), ("1", "2")), "record 1"),
    ("PRE clear tag", one_table("t", ("PRE",), ("",), ("x",)), "'PRE'"),
]


@pytest.mark.parametrize(("doc", "words"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_unwritable_documents(doc: LegacyDocument, words: str) -> None:
    with pytest.raises(InputError) as e:
        write_xml(doc)
    name = doc.tables[0].name
    message = str(e.value)
    assert e.value.table == name
    assert f"table {name!r}" in message
    assert words in message
    assert "export with --format binary" in message
    assert "\n" not in message


def test_surrogate_that_is_no_byte() -> None:
    with pytest.raises(InputError, match="lone surrogate that is not a byte") as e:
        write_xml(one_table("t", ("v",), ("a\ud800",)))
    assert e.value.table == "t"


def test_record_of_wrong_width() -> None:
    with pytest.raises(InputError, match="a record has 1 values for 2 fields"):
        write_xml(one_table("t", ("a", "b"), ("x",)))


@pytest.mark.parametrize("name", ["ns:x", "é", "_x", "a-b.c9", "x·y", "pre", "日本"])
def test_valid_field_names_are_written_raw(name: str) -> None:
    b = name.encode()
    out = write_xml(one_table("t", (name,), ("v",)))
    assert b"\t\t\t<" + b + b"/>\n" in out
    assert b"\t\t\t<" + b + b">v</" + b + b">\n" in out


def test_allowed_twins_and_empty_pre() -> None:
    # Both read back what the first element holds, so equal values round-trip.
    write_xml(one_table("t", ("Value", "value"), ("1", "1")))
    write_xml(one_table("t", ("PRE",), ("",)))


def test_empty_database() -> None:
    assert write_xml(LegacyDocument()) == HEAD + b"<CSimpleDatabase-MRPT-Object/>\n"


def test_zero_field_zero_record_and_empty_values() -> None:
    doc = LegacyDocument.from_tables(
        [
            LegacyTable("none", (), ((), ())),
            LegacyTable("empty", ("a",), ()),
            LegacyTable("values", ("a", "b"), (("", "x"),)),
        ]
    )
    assert write_xml(doc) == HEAD + (
        b"<CSimpleDatabase-MRPT-Object>\n"
        b'\t<table name="empty">\n\t\t<fields>\n\t\t\t<a/>\n\t\t</fields>\n\t</table>\n'
        b'\t<table name="none">\n\t\t<fields/>\n\t\t<record/>\n\t\t<record/>\n\t</table>\n'
        b'\t<table name="values">\n\t\t<fields>\n\t\t\t<a/>\n\t\t\t<b/>\n\t\t</fields>\n'
        b"\t\t<record>\n\t\t\t<a></a>\n\t\t\t<b>x</b>\n\t\t</record>\n\t</table>\n"
        b"</CSimpleDatabase-MRPT-Object>\n"
    )


@pytest.mark.parametrize(
    ("name", "attr"),
    [
        ("R&D <\"q\"> 'x'", b"R&amp;D &lt;&quot;q&quot;&gt; &apos;x&apos;"),
        # MRPT does not trim attribute values, so edge whitespace stays raw.
        (" a\tb\n", b" a\tb\n"),
        ("Se\udcf1or:x", b"Se&#241;or:x"),
        ("Ñandú:日本", "Ñandú:日本".encode()),
    ],
)
def test_table_name_escaping(name: str, attr: bytes) -> None:
    assert b'\t<table name="' + attr + b'">\n' in write_xml(one_table(name, ()))


# Text XML 1.0 can carry: no surrogates, NUL or control chars other than TAB/LF/CR.
_TEXT = st.text(
    st.one_of(
        st.sampled_from("&<>\"' \t\r\n"),
        st.characters(exclude_categories=("Cs", "Cc"), exclude_characters="\ufffe\uffff"),
    ),
    max_size=12,
)
_FIELD = st.from_regex(r"[A-Za-z_é][A-Za-z0-9_.\-é·]{0,6}", fullmatch=True).filter(
    lambda n: n != "PRE"
)


@st.composite
def documents(draw: st.DrawFn) -> LegacyDocument:
    tables = []
    for name in draw(st.lists(_TEXT, max_size=5)):
        fields = draw(st.lists(_FIELD, max_size=4, unique_by=lambda f: f.encode().lower()))
        row = st.tuples(*[_TEXT] * len(fields))
        records = draw(st.lists(row, max_size=3))
        tables.append(LegacyTable(name, tuple(fields), tuple(records)))
    return LegacyDocument.from_tables(tables)


@settings(max_examples=200, deadline=None)
@given(documents())
def test_output_is_well_formed_xml(doc: LegacyDocument) -> None:
    data = write_xml(doc)
    assert data.startswith(HEAD)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False)
    root = etree.fromstring(data[3:], parser=parser)
    # lxml normalises raw CR (and attribute whitespace), so compare structure only.
    assert root.tag == "CSimpleDatabase-MRPT-Object"
    assert len(root) == len(doc.tables)
    for element, table in zip(root, doc.tables, strict=True):
        assert len(element.findall("record")) == len(table.records)
