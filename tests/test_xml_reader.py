"""The XML reader against MRPT's vectors, hostile input, and our own writer.

Every test that reads XML runs both paths: the lxml fast path (``fast=True``)
and our port of MRPT's XMLParser rules (``fast=False``); they must agree with
each other and with what real MRPT read.  Where a test has a file, it also goes
through ``files.read_legacy`` and ``files.read_fleet``, which stream plain files
through lxml: the same verdict again.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import random
import re
import resource
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rpdstore.errors import InputError
from rpdstore.importers.csimpledb import files, xmlparser
from rpdstore.importers.csimpledb.document import (
    LegacyDocument,
    LegacyTable,
    from_bytes,
    to_bytes,
)
from rpdstore.importers.csimpledb.files import read_fleet, read_legacy
from rpdstore.importers.csimpledb.mapping import document_to_fleet
from rpdstore.importers.csimpledb.reader import read_xml
from rpdstore.importers.csimpledb.writer import write_xml

FIXTURES = pathlib.Path(__file__).parent / "fixtures"
LEGACY = FIXTURES / "legacy"
INVALID = FIXTURES / "invalid"
HEAD = b'\xef\xbb\xbf<?xml version="1.0" encoding="utf-8"?>\n'
SEED = (LEGACY / "seed_example.db").read_bytes()
PATHS = (True, False)
PATH_IDS = ("fast", "port")
_SURROGATE = re.compile("[\udc80-\udcff]")

# -- helpers -------------------------------------------------------------------------


def manifest() -> list[dict[str, Any]]:
    vectors: list[dict[str, Any]] = json.loads((LEGACY / "MANIFEST.json").read_text("utf-8"))[
        "vectors"
    ]
    return vectors


def xml_vectors() -> list[dict[str, Any]]:
    return [v for v in manifest() if v["file"].endswith(".db")]


def loading_xml_vectors() -> list[dict[str, Any]]:
    return [v for v in xml_vectors() if v["loads"]]


def failing_xml_vectors() -> list[dict[str, Any]]:
    return [v for v in xml_vectors() if not v["loads"]]


Outcome = tuple[str, "LegacyDocument | str"]


def _strings(doc: LegacyDocument) -> Iterator[str]:
    for t in doc.tables:
        yield t.name
        yield from t.fields
        for r in t.records:
            yield from r


def check_document(doc: LegacyDocument) -> None:
    """Invariants of every document a reader returns."""
    if getattr(doc, "utf8", False):
        # The promise that lets the mapping skip its encoding checks.
        assert not any(_SURROGATE.search(s) for s in _strings(doc))
    for t in doc.tables:
        assert all(len(r) == len(t.fields) for r in t.records)
        assert not any("\x00" in s for s in (t.name, *t.fields, *(v for r in t.records for v in r)))


def outcome(data: bytes, path: str, *, fast: bool) -> Outcome:
    """("doc", document) or ("error", message); any other exception propagates (a bug)."""
    try:
        doc = read_xml(data, path, fast=fast)
    except InputError as e:
        message = str(e)
        assert_one_line_error(message, path)
        return "error", message
    check_document(doc)
    return "doc", doc


def file_outcome(path: pathlib.Path) -> Outcome:
    """The same through ``read_legacy`` (which streams plain files through lxml)."""
    try:
        got = read_legacy(path)
    except InputError as e:
        message = str(e)
        assert_one_line_error(message, str(path))
        return "error", message
    assert got.format == "xml"
    check_document(got.document)
    return "doc", got.document


def check_read_fleet(path: pathlib.Path, port: Outcome) -> None:
    """``read_fleet`` (lxml streamed into the mapping) gives the port's verdict too."""
    try:
        _source, fleet = read_fleet(path)
    except InputError as e:
        assert port == ("error", str(e))
        return
    assert port[0] == "doc" and isinstance(port[1], LegacyDocument)
    expected = document_to_fleet(port[1])
    assert fleet == expected, f"read_fleet != document_to_fleet(port document) for {path}"
    assert fleet.warnings == expected.warnings


def both(data: bytes, path: str | pathlib.Path = "hostile.db") -> Outcome:
    """The outcome of every path, which must agree; returns it.

    With a ``pathlib.Path`` the bytes are also written there and read back with
    ``read_legacy`` and ``read_fleet``.
    """
    fast = outcome(data, str(path), fast=True)
    port = outcome(data, str(path), fast=False)
    assert fast == port, f"fast path {fast!r} != port {port!r} for {data[:300]!r}"
    if isinstance(path, pathlib.Path):
        path.write_bytes(data)
        via_file = file_outcome(path)
        assert via_file == port, f"read_legacy {via_file!r} != port {port!r} for {data[:300]!r}"
        check_read_fleet(path, port)
    return port


def assert_one_line_error(message: str, path: str) -> None:
    assert "\n" not in message and "\r" not in message, message
    assert message.startswith(f"{path}:"), message


def assert_input_error(data: bytes, path: str | pathlib.Path = "hostile.db") -> str:
    """Both paths raise an InputError with the same one-line message; returns it."""
    kind, message = both(data, path)
    assert kind == "error", f"expected an InputError, got {message!r}"
    assert isinstance(message, str)
    return message


# MRPT's stderr: "... Error loading XML file: Error: <what> at line L:C".
_MRPT_PARSE_ERROR = re.compile(
    r"Error loading XML file: (?:Error|Warning): (.*) at line (\d+):(\d+)"
)
# Words our message must carry for the errors MRPT reports outside the parser.
_OTHER_ERRORS = {
    "quirks/no_declaration.db": ("CSimpleDatabase-MRPT-Object", "declaration"),
    "quirks/no_declaration_bom.db": ("CSimpleDatabase-MRPT-Object", "declaration"),
    "quirks/missing_fields_element.db": ("<fields>",),
    "quirks/missing_name_attribute.db": ("name attribute",),
}


def _sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# -- the vectors ---------------------------------------------------------------------

# (vector, the byte sequence in it that lxml cannot be trusted with)
FALLBACK_FILES = [
    ("quirks/cdata.db", b"<![CDATA["),
    ("quirks/written_latin1_trailing.db", b"\x00"),
    ("quirks/iso_8859_1_midword.db", b"\xe9"),
    ("quirks/entities.db", b"&#"),
    ("quirks/doctype.db", b"<!DOCTYPE"),
    ("quirks/crlf_file.db", b"\r\n"),
    ("quirks/pre_and_child_in_text.db", b"<PRE>"),
    ("quirks/whitespace_via_char_refs.db", b"&#"),
    ("special_chars.db", b"\r"),
]


def test_manifest_lists_every_xml_file() -> None:
    on_disk = {p.relative_to(LEGACY).as_posix() for p in LEGACY.rglob("*.db")}
    assert on_disk == {v["file"] for v in xml_vectors()}
    assert len(loading_xml_vectors()) >= 25 and len(failing_xml_vectors()) >= 10
    for v in xml_vectors():
        assert _sha256(LEGACY / v["file"]) == v["sha256"], v["file"]


@pytest.mark.parametrize("fast", PATHS, ids=PATH_IDS)
@pytest.mark.parametrize("vector", loading_xml_vectors(), ids=lambda v: str(v["file"]))
def test_loading_vector(vector: dict[str, Any], fast: bool) -> None:
    path = LEGACY / vector["file"]
    doc = read_xml(path.read_bytes(), str(path), fast=fast)
    assert doc.to_json().encode("utf-8") == (LEGACY / vector["read_back"]).read_bytes()


@pytest.mark.parametrize("fast", PATHS, ids=PATH_IDS)
@pytest.mark.parametrize("vector", failing_xml_vectors(), ids=lambda v: str(v["file"]))
def test_failing_vector(vector: dict[str, Any], fast: bool) -> None:
    path = LEGACY / vector["file"]
    with pytest.raises(InputError) as info:
        read_xml(path.read_bytes(), str(path), fast=fast)
    message = str(info.value)
    assert_one_line_error(message, str(path))
    assert info.value.path == str(path)
    mrpt = (LEGACY / vector["error"]).read_text("utf-8")
    m = _MRPT_PARSE_ERROR.search(mrpt)
    if m is None:
        for word in _OTHER_ERRORS[vector["file"]]:
            assert word in message
        return
    what, line, column = m.group(1), int(m.group(2)), int(m.group(3))
    assert what in message
    if line:
        # Our tokenizer counts lines and columns exactly as XMLParser does.
        assert message.startswith(f"{path}:{line}: "), message
        assert re.search(rf"\bcolumn {column}\b", message), message
        assert info.value.line == line
    else:
        assert info.value.line is None


@pytest.mark.parametrize("vector", xml_vectors(), ids=lambda v: str(v["file"]))
def test_read_legacy_agrees(vector: dict[str, Any]) -> None:
    path = LEGACY / vector["file"]
    port = outcome(path.read_bytes(), str(path), fast=False)
    assert file_outcome(path) == port
    check_read_fleet(path, port)
    assert (port[0] == "doc") == vector["loads"]
    if vector["loads"]:
        got = read_legacy(path)
        assert got.sha256 == vector["sha256"]


@pytest.mark.parametrize("chunk", [1, 2, 5, 8, 9, 13])
@pytest.mark.parametrize("rel", [f[0] for f in FALLBACK_FILES] + ["seed_example.db"])
def test_read_legacy_scans_across_chunks(
    rel: str, chunk: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # read_legacy decides on the fast path while streaming the file; a marker
    # that straddles two chunks must still send the file to the port.
    monkeypatch.setattr(files, "_CHUNK", chunk, raising=False)
    path = LEGACY / rel
    assert file_outcome(path) == outcome(path.read_bytes(), str(path), fast=False)


def test_path_may_be_a_pathlike_or_none() -> None:
    data = (LEGACY / "quirks/raw_ampersand.db").read_bytes()
    for fast in PATHS:
        with pytest.raises(InputError) as info:
            read_xml(data, pathlib.Path("some/dir/x.db"), fast=fast)
        assert str(info.value).startswith("some/dir/x.db:8: ")
        with pytest.raises(InputError) as info:
            read_xml(data, fast=fast)
        assert str(info.value).startswith("<input>:8: ")


# -- fast path and fallback ------------------------------------------------------------


@pytest.fixture
def port_calls(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts calls of the MRPT port's parse_file (one entry per call)."""
    calls: list[int] = []
    real = xmlparser.parse_file

    def spy(data: bytes) -> xmlparser.Node:
        calls.append(len(data))
        return real(data)

    monkeypatch.setattr(xmlparser, "parse_file", spy)
    return calls


def _forbid_port(monkeypatch: pytest.MonkeyPatch) -> None:
    def forbidden(data: bytes) -> xmlparser.Node:
        raise AssertionError("the fast path fell back to the MRPT port")

    monkeypatch.setattr(xmlparser, "parse_file", forbidden)


PLAIN = ["fleet_200.db", "seed_example.db", "extra_tables.db", "quirks/no_bom.db"]


@pytest.mark.parametrize("rel", PLAIN)
def test_fast_path_is_taken_for_plain_files(rel: str, monkeypatch: pytest.MonkeyPatch) -> None:
    data = (LEGACY / rel).read_bytes()
    expected = read_xml(data, rel, fast=False)
    _forbid_port(monkeypatch)
    assert read_xml(data, rel) == expected
    assert read_legacy(LEGACY / rel).document == expected
    assert read_xml(data, rel, fast=True).to_json() == expected.to_json()
    with pytest.raises(AssertionError, match="fell back"):
        read_xml(data, rel, fast=False)


@pytest.mark.parametrize(("rel", "marker"), FALLBACK_FILES, ids=[f[0] for f in FALLBACK_FILES])
def test_fallback_files_read_like_the_port(rel: str, marker: bytes, port_calls: list[int]) -> None:
    data = (LEGACY / rel).read_bytes()
    assert marker in data
    fast = read_xml(data, rel, fast=True)
    assert port_calls, "the fast path kept a file it cannot read like MRPT"
    port = read_xml(data, rel, fast=False)
    assert fast == port
    expected = (LEGACY / rel).with_suffix(".json").read_bytes()
    assert fast.to_json().encode("utf-8") == expected


def test_iso_8859_1_midword_keeps_the_raw_byte() -> None:
    data = (LEGACY / "quirks/iso_8859_1_midword.db").read_bytes()
    for fast in PATHS:
        doc = read_xml(data, fast=fast)
        name = doc.tables[0].records[0][0]
        assert name == "Caf\udce9 au lait"
        assert to_bytes(name) == b"Caf\xe9 au lait"


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (b"plain", "plain"),
        (b"caf\xc3\xa9", "café"),
        (b"caf&#233;", "caf\udce9"),
        (b"caf&#xE9;", "caf\udce9"),
        (b"a&#0;b", "a"),  # a C string ends at the NUL
        (b"x\x00y", None),  # a raw NUL ends XMLParser's buffer: the end tags are missing
        (b"caf\xe9\x00g", "caf\udce9"),  # ...unless a lead byte steps over it
        (b"<![CDATA[hidden]]>", ""),
        (b"a <!-- c --> b", "ab"),
        (b"  lead and trail  ", "lead and trail"),
        (b"&#32;kept&#10;", " kept\n"),
        (b"in\r\nner", "in\r\nner"),
        (b"&AMP;&Lt;&gt;&quot;&apos;", "&<>\"'"),
        (b"\x01\x1f\x7f", "\x01\x1f\x7f"),
    ],
)
def test_value_rules_on_both_paths(
    value: bytes, expected: str | None, tmp_path: pathlib.Path
) -> None:
    data = HEAD + (
        b'<CSimpleDatabase-MRPT-Object>\n\t<table name="t">\n\t\t<fields>\n\t\t\t<v/>\n'
        b"\t\t</fields>\n\t\t<record>\n\t\t\t<v>" + value + b"</v>\n\t\t</record>\n\t</table>\n"
        b"</CSimpleDatabase-MRPT-Object>\n"
    )
    kind, doc = both(data, tmp_path / "value.db")
    if expected is None:
        assert kind == "error"
        return
    assert kind == "doc" and isinstance(doc, LegacyDocument)
    assert doc.tables == (LegacyTable("t", ("v",), ((expected,),)),)


# -- documents beyond the vectors: every path gives the port's (MRPT's) verdict ---------

_ROOT_OPEN = b'<?xml version="1.0" encoding="utf-8"?>\n<CSimpleDatabase-MRPT-Object>\n'
_ROOT_CLOSE = b"</CSimpleDatabase-MRPT-Object>\n"
_GOOD_TABLES = b"".join(
    b'<table name="t%05d"><fields><v/></fields><record><v>x</v></record></table>\n' % i
    for i in range(3000)
)
# (id, file, the port's verdict: a {table: fields} mapping or words of the error)
AGREEMENT: list[tuple[str, bytes, dict[str, list[str]] | str]] = [
    (
        # getAttribute("name") takes the first attribute whose name matches
        # case-insensitively; lxml's get("name") takes the exact-case one.
        "name-attribute-case-twins",
        _ROOT_OPEN + b'<table NAME="b" name="a"><fields><v/></fields></table>' + _ROOT_CLOSE,
        {"b": ["v"]},
    ),
    (
        "name-attribute-case-twins-reversed",
        _ROOT_OPEN + b'<table name="a" NAME="b"><fields><v/></fields></table>' + _ROOT_CLOSE,
        {"a": ["v"]},
    ),
    (
        # lxml resolves the predefined xml: prefix to its namespace URI.
        "xml-prefixed-field",
        _ROOT_OPEN
        + b'<table name="t"><fields><xml:lang/></fields>'
        + b"<record><xml:lang>en</xml:lang></record></table>"
        + _ROOT_CLOSE,
        {"t": ["xml:lang"]},
    ),
    (
        "other-prefixed-field",
        _ROOT_OPEN
        + b'<table name="t"><fields><a:b/></fields><record><a:b>v</a:b></record></table>'
        + _ROOT_CLOSE,
        {"t": ["a:b"]},
    ),
    (
        # MRPT parses the whole file before it looks at any table: a parse error
        # anywhere wins over a bad table before it.
        "no-fields-then-unclosed-root",
        _ROOT_OPEN + b'<table name="a"></table>\n',
        "Unmatched end tag",
    ),
    (
        "no-fields-then-broken-tag",
        _ROOT_OPEN + b'<table name="a"></table>\n<broken\n',
        "Unmatched end tag",
    ),
    (
        "no-fields-then-late-mismatch",
        _ROOT_OPEN + b'<table name="a"></table>\n' + _GOOD_TABLES + b"</oops>\n",
        "Unmatched end tag",
    ),
    (
        "no-name-then-late-mismatch",
        _ROOT_OPEN + b"<table><fields/></table>\n" + _GOOD_TABLES + b"</oops>\n",
        "Unmatched end tag",
    ),
    (
        "no-fields-then-late-bare-ampersand",
        _ROOT_OPEN
        + b'<table name="a"></table>\n'
        + _GOOD_TABLES
        + b'<table name="z"><fields><v/></fields><record><v>AT&T</v></record></table>'
        + _ROOT_CLOSE,
        "Unknown character entity",
    ),
    (
        # ...and a root of another name is reported before any table.
        "other-root-with-bad-table",
        b'<?xml version="1.0"?>\n<Other>\n<table name="a"></table>\n</Other>\n',
        "no <CSimpleDatabase-MRPT-Object>",
    ),
    (
        "tab-and-newline-in-table-name",
        _ROOT_OPEN + b'<table name="a\tb\nc"><fields/></table>' + _ROOT_CLOSE,
        {"a\tb\nc": []},
    ),
    (
        "tables-below-other-elements-are-ignored",
        _ROOT_OPEN
        + b'<x><table name="a"></table></x><table name="b"><fields/><table name="c"/></table>'
        + _ROOT_CLOSE,
        {"b": []},
    ),
    (
        "table-tag-case-and-duplicates",
        _ROOT_OPEN
        + b'<TABLE name="a"><fields/></TABLE><table name="a"><fields><v/></fields></table>'
        + b'<Table name="a"><Fields><w/></Fields></Table>'
        + _ROOT_CLOSE,
        {"a": ["w"]},
    ),
]


@pytest.mark.parametrize(
    ("data", "verdict"), [a[1:] for a in AGREEMENT], ids=[a[0] for a in AGREEMENT]
)
def test_every_path_gives_mrpts_verdict(
    data: bytes, verdict: dict[str, list[str]] | str, tmp_path: pathlib.Path
) -> None:
    path = tmp_path / "case.db"
    port = outcome(data, str(path), fast=False)
    if isinstance(verdict, str):
        assert port[0] == "error" and verdict in str(port[1])
    else:
        assert port[0] == "doc" and isinstance(port[1], LegacyDocument)
        assert {t.name: list(t.fields) for t in port[1].tables} == verdict
    both(data, path)


# -- hostile input -------------------------------------------------------------------

CUTS = sorted({*range(0, len(SEED), 37), len(SEED) - 1})


@pytest.mark.parametrize("cut", CUTS)
def test_truncated_seed(cut: int, tmp_path: pathlib.Path) -> None:
    # Some prefixes still parse as MRPT would (e.g. a cut right after the root's
    # end tag); whatever the verdict, both paths give it, and nothing else escapes.
    kind, result = both(SEED[:cut], tmp_path / "cut.db")
    if kind == "doc":
        assert isinstance(result, LegacyDocument)
    else:
        assert isinstance(result, str)


def test_truncations_mostly_fail() -> None:
    verdicts = [both(SEED[:cut], "cut.db")[0] for cut in CUTS]
    assert verdicts.count("error") >= len(CUTS) - 2
    assert both(SEED, "cut.db")[0] == "doc"


def _random_inputs() -> Iterator[bytes]:
    rng = random.Random(20240611)
    tokens = [
        b"<",
        b">",
        b"</",
        b"/>",
        b"<?",
        b"?>",
        b"=",
        b'"',
        b"'",
        b"&",
        b"&amp;",
        b"&#",
        b"&#x",
        b";",
        b"255",
        b"256",
        b"<!--",
        b"-->",
        b"<![CDATA[",
        b"]]>",
        b"<!DOCTYPE",
        b"]>",
        b"<PRE>",
        b"</PRE>",
        b"table",
        b"name",
        b"fields",
        b"record",
        b"v",
        b"CSimpleDatabase-MRPT-Object",
        b" ",
        b"\t",
        b"\n",
        b"\r",
        b"\x00",
        b"\xc3",
        b"\xe9",
        b"\xf0",
        b"\xff",
        b"\xef\xbb\xbf",
        b"xmlns",
    ]
    for _ in range(150):
        yield rng.randbytes(rng.randrange(0, 300))
    for _ in range(150):
        yield HEAD + b"<CSimpleDatabase-MRPT-Object>" + rng.randbytes(rng.randrange(0, 200))
    for _ in range(300):
        soup = b"".join(rng.choice(tokens) for _ in range(rng.randrange(0, 60)))
        yield HEAD + b"<CSimpleDatabase-MRPT-Object>" + soup
    for _ in range(300):
        mutated = bytearray(SEED)
        for _ in range(rng.randrange(1, 4)):
            at = rng.randrange(len(mutated))
            if rng.random() < 0.5:
                mutated[at] = rng.randrange(256)
            else:
                mutated[at:at] = rng.choice(tokens)
        yield bytes(mutated)


def test_random_bytes(tmp_path: pathlib.Path) -> None:
    verdicts = [both(data, tmp_path / "random.db")[0] for data in _random_inputs()]
    assert verdicts.count("doc") and verdicts.count("error")


_SOUP = st.lists(
    st.sampled_from(
        [
            b"<",
            b">",
            b"</",
            b"/>",
            b"=",
            b'"',
            b"'",
            b"&amp;",
            b"&#65;",
            b"&#x3c;",
            b"&bad;",
            b"<!--x-->",
            b"<![CDATA[c]]>",
            b"<PRE>p</PRE>",
            b"<?pi?>",
            b"<table name='t'>",
            b'<table name="u">',
            b"<TABLE NAME=t>",
            b"</table>",
            b"<fields>",
            b"</fields>",
            b"<fields/>",
            b"<v/>",
            b"<V/>",
            b"<w/>",
            b"<record>",
            b"</record>",
            b"<record/>",
            b"<v>",
            b"</v>",
            b"<w>",
            b"</w>",
            b"text",
            b" ",
            b"\t",
            b"\n",
            b"\r\n",
            b"\x00",
            b"\xe9",
            b"\xc3\xa9",
            b"\x01",
        ]
    ),
    max_size=40,
).map(b"".join)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_SOUP, st.booleans())
def test_markup_soup_paths_agree(soup: bytes, close: bool) -> None:
    data = HEAD + b"<CSimpleDatabase-MRPT-Object>" + soup
    if close:
        data += b"</CSimpleDatabase-MRPT-Object>\n"
    with tempfile.TemporaryDirectory() as tmp:
        both(data, pathlib.Path(tmp) / "soup.db")


def _max_rss_kib() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


BOMB = INVALID / "billion_laughs.db"


def test_billion_laughs_fails_fast_without_expanding() -> None:
    data = BOMB.read_bytes()
    assert b"<!ENTITY lol9" in data and b"&lol9;" in data
    rss = _max_rss_kib()
    message = ""

    def run() -> None:
        nonlocal message
        message = assert_input_error(data, str(BOMB))
        with pytest.raises(InputError):
            read_legacy(BOMB)

    assert _timed(run) < 1.0
    assert "Unknown character entity" in message
    assert "lol" not in message
    # 10**9 "lol"s would need gigabytes; nothing close to that was allocated.
    assert _max_rss_kib() - rss < 50_000


def test_declared_but_unused_bomb_expands_nothing(tmp_path: pathlib.Path) -> None:
    # MRPT skips a DOCTYPE as a "clear tag"; without a reference nothing is wrong.
    data = BOMB.read_bytes().replace(b"<v>&lol9;</v>", b"<v>x</v>")
    assert data != BOMB.read_bytes()
    result: list[Outcome] = []
    assert _timed(lambda: result.append(both(data, tmp_path / "unused.db"))) < 1.0
    kind, doc = result[0]
    assert kind == "doc" and isinstance(doc, LegacyDocument)
    assert doc.tables == (LegacyTable("t", ("v",), (("x",),)),)


def _passwd_lines() -> list[str]:
    try:
        text = pathlib.Path("/etc/passwd").read_text("utf-8", "replace")
    except OSError:
        return []
    return [line for line in text.splitlines() if len(line) >= 8]


def _assert_secret_absent(out: str, secrets: list[str]) -> None:
    for s in secrets:
        assert s not in out


XXE = INVALID / "external_entity.db"


def test_external_entity_is_not_resolved(capfd: pytest.CaptureFixture[str]) -> None:
    data = XXE.read_bytes()
    assert b'SYSTEM "file:///etc/passwd"' in data and b"&e;" in data
    message = assert_input_error(data, str(XXE))
    assert "Unknown character entity" in message
    with pytest.raises(InputError) as info:
        read_legacy(XXE)
    captured = capfd.readouterr()
    secrets = [*_passwd_lines(), "root:x:0:0", "/bin/"]
    for out in (message, str(info.value), captured.out, captured.err):
        _assert_secret_absent(out, secrets)


@pytest.mark.parametrize(
    "template",
    [
        # a general entity in a value
        b'<!DOCTYPE x [<!ENTITY e SYSTEM "URL">]>\n'
        b'<CSimpleDatabase-MRPT-Object><table name="t"><fields><v/></fields>'
        b"<record><v>&e;</v></record></table></CSimpleDatabase-MRPT-Object>\n",
        # in the table name attribute
        b'<!DOCTYPE x [<!ENTITY e SYSTEM "URL">]>\n'
        b'<CSimpleDatabase-MRPT-Object><table name="&e;"><fields/></table>'
        b"</CSimpleDatabase-MRPT-Object>\n",
        # a parameter entity inside the DTD (MRPT skips the DOCTYPE: the file loads)
        b'<!DOCTYPE x [<!ENTITY % p SYSTEM "URL"> %p;]>\n'
        b'<CSimpleDatabase-MRPT-Object><table name="t"><fields><v/></fields>'
        b"<record><v>y</v></record></table></CSimpleDatabase-MRPT-Object>\n",
        # an external DTD
        b'<!DOCTYPE CSimpleDatabase-MRPT-Object SYSTEM "URL">\n'
        b'<CSimpleDatabase-MRPT-Object><table name="t"><fields><v/></fields>'
        b"<record><v>y</v></record></table></CSimpleDatabase-MRPT-Object>\n",
    ],
    ids=["value", "attribute", "parameter-entity", "external-dtd"],
)
def test_external_entities_never_read_a_file(template: bytes, tmp_path: pathlib.Path) -> None:
    secret = "SECRET-6f1c2d-never-read"
    target = tmp_path / "secret.txt"
    target.write_text(secret)
    url = target.as_uri().encode()
    data = b'<?xml version="1.0"?>\n' + template.replace(b"URL", url)
    kind, result = both(data, tmp_path / "xxe.db")
    if kind == "doc":
        assert isinstance(result, LegacyDocument)
        assert secret not in result.to_json()
        assert result.tables[0].name == "t"
    else:
        assert isinstance(result, str)
        assert secret not in result
        assert "Unknown character entity" in result


@pytest.mark.parametrize("closed", [True, False], ids=["closed", "unclosed"])
@pytest.mark.parametrize("where", ["root", "value"])
def test_deep_nesting(closed: bool, where: str, tmp_path: pathlib.Path) -> None:
    depth = 10_000
    nest = b"<a>" * depth + (b"</a>" * depth if closed else b"")
    if where == "root":
        body = b"<CSimpleDatabase-MRPT-Object>" + nest
    else:
        body = (
            b'<CSimpleDatabase-MRPT-Object><table name="t"><fields><v/></fields><record><v>' + nest
        )
    if closed:
        body += b"</v></record></table>" * (where == "value") + b"</CSimpleDatabase-MRPT-Object>\n"
    message = assert_input_error(HEAD + body, tmp_path / "deep.db")
    assert "nested" in message


def test_moderate_nesting_loads_on_every_path(tmp_path: pathlib.Path) -> None:
    # Deeper than libxml2's default limit (256) for lxml, within the port's.
    for depth in (10, 255, 300):
        data = HEAD + b"<CSimpleDatabase-MRPT-Object>" + b"<a>" * depth + b"</a>" * depth
        data += b"</CSimpleDatabase-MRPT-Object>\n"
        kind, doc = both(data, tmp_path / "nest.db")
        assert kind == "doc" and doc == LegacyDocument()


UTF16 = [
    INVALID / "utf16_le_bom.db",
    INVALID / "utf16_be_bom.db",
    INVALID / "utf16_le_no_bom.db",
]


@pytest.mark.parametrize("path", UTF16, ids=lambda p: p.name)
def test_utf16(path: pathlib.Path) -> None:
    data = path.read_bytes()
    assert data[1:2] == b"\x00" or data[:2] in (b"\xff\xfe", b"\xfe\xff")
    assert_input_error(data, str(path))
    assert file_outcome(path) == outcome(data, str(path), fast=False)


def test_utf16_bom_names_the_problem() -> None:
    message = assert_input_error((INVALID / "utf16_le_bom.db").read_bytes())
    assert "UTF-16" in message


def test_read_legacy_directory(tmp_path: pathlib.Path) -> None:
    with pytest.raises(InputError) as info:
        read_legacy(tmp_path)
    assert_one_line_error(str(info.value), str(tmp_path))
    assert "directory" in str(info.value)


def test_read_legacy_missing(tmp_path: pathlib.Path) -> None:
    missing = tmp_path / "nope" / "x.db"
    with pytest.raises(InputError) as info:
        read_legacy(missing)
    assert_one_line_error(str(info.value), str(missing))
    assert "no such file" in str(info.value)


def test_read_legacy_unreadable(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "locked.db"
    path.write_bytes(SEED)
    path.chmod(0)
    try:
        if os.access(path, os.R_OK):
            pytest.skip("running as a user (root?) who can read mode-000 files")
        with pytest.raises(InputError) as info:
            read_legacy(path)
        assert_one_line_error(str(info.value), str(path))
        assert "permission denied" in str(info.value)
    finally:
        path.chmod(0o644)


def test_read_legacy_empty_file(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "empty.db"
    path.write_bytes(b"")
    with pytest.raises(InputError) as info:
        read_legacy(path)
    assert_one_line_error(str(info.value), str(path))


# -- writer -> reader ------------------------------------------------------------------

_WS = st.text(st.sampled_from(" \t\r\n"), max_size=3)
_CHAR = st.one_of(
    st.sampled_from(list("&<>\"' \t\r\n")),
    st.sampled_from([chr(c) for c in [*range(1, 9), 0x0B, 0x0C, *range(0x0E, 0x20), 0x7F]]),
    st.sampled_from([chr(0xDC00 + b) for b in range(0x80, 0x100)]),  # raw bytes
    st.characters(codec="utf-8", exclude_characters="\x00"),  # no surrogates
)
# Sequences the MRPT tokenizer gives a meaning to; written as text they must stay text.
_TOKEN = st.sampled_from(
    ["<!--", "-->", "<![CDATA[", "]]>", "<PRE>", "</PRE>", "<?", "&#233;", "&amp;", "xmlns"]
)


def _canonical(s: str) -> str:
    # A document string is canonical when its surrogates are exactly the bytes
    # that are not valid UTF-8 ("\udcc3\udca9" is the same bytes as "é").
    return from_bytes(to_bytes(s))


_CORE = st.lists(st.one_of(_CHAR, _CHAR, _CHAR, _TOKEN), max_size=10).map("".join)
_TEXT = st.builds(lambda a, b, c: _canonical(a + b + c), _WS, _CORE, _WS)
_FIELD = st.one_of(
    st.from_regex(r"[A-Za-z_][A-Za-z0-9_.\-:é·]{0,6}", fullmatch=True).filter(lambda n: n != "PRE"),
    st.sampled_from(["xml:lang", "xml:x", "xmlns", "xmlns:a", "a:b", "pre", "Pre", "_"]),
)


# Text the fast path takes (no CR, control char, raw byte or character reference
# in the file): without it the property would hardly ever reach lxml.
_PLAIN_TEXT = st.text(
    st.one_of(
        st.sampled_from(list("&<>\"' \t\nab")),
        st.characters(
            exclude_categories=("Cs", "Cc"),
            exclude_characters="\ufffe\uffff",
            max_codepoint=0x2FFFF,
        ),
    ),
    max_size=10,
).map(lambda s: s.strip(" \t\n"))


@st.composite
def documents(draw: st.DrawFn) -> LegacyDocument:
    text = _PLAIN_TEXT if draw(st.booleans()) else _TEXT
    tables = []
    for name in draw(st.lists(text, max_size=5)):
        fields = draw(st.lists(_FIELD, max_size=4, unique_by=lambda f: f.encode("utf-8").lower()))
        row = st.tuples(*[text] * len(fields))
        records = draw(st.lists(row, max_size=3))
        tables.append(LegacyTable(name, tuple(fields), tuple(records)))
    return LegacyDocument.from_tables(tables)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(documents())
def test_written_documents_read_back_exactly(doc: LegacyDocument) -> None:
    data = write_xml(doc)
    for fast in PATHS:
        assert read_xml(data, "export.db", fast=fast) == doc
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "export.db"
        path.write_bytes(data)
        assert read_legacy(path).document == doc


def test_written_edge_cases_read_back_exactly() -> None:
    doc = LegacyDocument.from_tables(
        [
            LegacyTable(" \t\nname\r ", ("a", "_b", "c.d-e"), (("  x  ", "\n", "\r\n\t"),)),
            LegacyTable("caf\udce9", ("v",), (("caf\udce9",), ("\udcc3",), ("\udce9<",))),
            LegacyTable("ctl", ("v",), (("\x01\x08\x0b\x0c\x0e\x1f",), ("&<>\"'",))),
            LegacyTable("text", ("v",), (("<!-- c -->",), ("<![CDATA[x]]>",), ("<PRE>p</PRE>",))),
            LegacyTable("empty", (), ((), ())),
            LegacyTable("none", ("x",), ()),
        ]
    )
    data = write_xml(doc)
    for fast in PATHS:
        assert read_xml(data, fast=fast) == doc


@pytest.mark.parametrize("field", ["xml:lang", "a:b", "xmlns", "_", "é"])
def test_written_field_names_read_back(field: str, tmp_path: pathlib.Path) -> None:
    doc = LegacyDocument((LegacyTable("t", (field,), (("v",),)),))
    kind, got = both(write_xml(doc), tmp_path / "names.db")
    assert kind == "doc" and got == doc


def test_strategy_covers_what_it_claims() -> None:
    assert _canonical("\udcc3\udca9") == "é"
    assert _canonical("a\udce9") == "a\udce9"
