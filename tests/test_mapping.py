"""Legacy tables <-> the RPD domain: nothing is lost, odd tables stay opaque, bytes survive."""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Iterable, Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from rpdstore.importers.csimpledb.document import (
    LegacyDocument,
    LegacyTable,
    from_bytes,
    to_bytes,
)
from rpdstore.importers.csimpledb.files import read_fleet, read_legacy
from rpdstore.importers.csimpledb.mapping import document_to_fleet, fleet_to_document
from rpdstore.importers.csimpledb.writer import write_xml
from rpdstore.model import ENCODINGS, Fleet, GlobalParam, ModuleSettings, OpaqueTable, Robot

LEGACY = pathlib.Path(__file__).parent / "fixtures" / "legacy"
ROBOT = ("robot_name",)
SELECTED = ("selected_robot",)
PARAMS = ("param", "value")
CONFIG = ("config",)

# -- helpers -------------------------------------------------------------------------


def loading_vectors() -> list[dict[str, Any]]:
    vectors: list[dict[str, Any]] = json.loads((LEGACY / "MANIFEST.json").read_text("utf-8"))[
        "vectors"
    ]
    return [v for v in vectors if v["loads"]]


def doc(*tables: LegacyTable) -> LegacyDocument:
    return LegacyDocument.from_tables(tables)


def rpd_list(*names: str) -> LegacyTable:
    return LegacyTable("RPD_list", ROBOT, tuple((n,) for n in names))


def selected(name: str) -> LegacyTable:
    return LegacyTable("selected_RPD", SELECTED, ((name,),))


def params(robot: str, *pairs: tuple[str, str]) -> LegacyTable:
    return LegacyTable(f"{robot}:global_params", PARAMS, tuple(pairs))


def module(robot: str, mod: str, alias: str, *configs: str) -> LegacyTable:
    return LegacyTable(f"{robot}:{mod}:{alias}", CONFIG, tuple((c,) for c in configs))


def _has_utf8_flag() -> bool:
    return "utf8" in {f.name for f in dataclasses.fields(LegacyDocument)}


def _strings(d: LegacyDocument) -> Iterator[str]:
    for t in d.tables:
        yield t.name
        yield from t.fields
        for r in t.records:
            yield from r


def _surrogates(strings: Iterable[str]) -> bool:
    return any(0xDC80 <= ord(c) <= 0xDCFF for s in strings for c in s)


def round_trip(d: LegacyDocument) -> Fleet:
    """document -> fleet -> document must be exact; returns the fleet after sanity checks."""
    fleet = document_to_fleet(d)
    assert fleet_to_document(fleet) == d
    check_fleet(fleet)
    if _has_utf8_flag() and not _surrogates(_strings(d)):
        # A reader that knows the file is UTF-8 says so; the mapping may then skip
        # its encoding checks, but must give the same fleet.
        promised = LegacyDocument.from_tables(d.tables, utf8=True)
        again = document_to_fleet(promised)
        assert again == fleet
        assert again.warnings == fleet.warnings
    return fleet


def check_fleet(fleet: Fleet) -> None:
    """Invariants of every fleet: text is real text, opaque tables are explained."""
    assert len(fleet.warnings) == len(fleet.opaque)
    assert all("\n" not in w and "\r" not in w for w in fleet.warnings)
    names = {r.name for r in fleet.robots}
    for o in fleet.opaque:
        assert o.robot is None or o.robot in names
        assert any(w.startswith(f"table {repr_name(o)} ") for w in fleet.warnings), o.name
        assert o.encoding in ENCODINGS
        assert not _surrogates([o.name, *o.fields, *(v for r in o.records for v in r)])
    if fleet.selected is not None:
        assert fleet.selected in names
    for r in fleet.robots:
        assert r.encoding in ENCODINGS
        strings = [r.name, *(s for p in r.params for s in p), *(s for m in r.settings for s in m)]
        assert not _surrogates(strings)


def repr_name(o: OpaqueTable) -> str:
    # Warnings name the table as it was read (its document string).
    if o.encoding == "utf-8":
        return repr(o.name)
    return repr(from_bytes(o.name.encode(o.encoding)))


def opaque_named(fleet: Fleet, name: str) -> OpaqueTable:
    found = [o for o in fleet.opaque if o.name == name]
    assert len(found) == 1, [o.name for o in fleet.opaque]
    return found[0]


def warning_for(fleet: Fleet, name: str) -> str:
    found = [w for w in fleet.warnings if w.startswith(f"table {name!r} ")]
    assert len(found) == 1, fleet.warnings
    return found[0]


# -- the vectors ---------------------------------------------------------------------


@pytest.mark.parametrize("vector", loading_vectors(), ids=lambda v: str(v["file"]))
def test_vectors_round_trip(vector: dict[str, Any]) -> None:
    read = read_legacy(LEGACY / vector["file"]).document
    from_json = LegacyDocument.from_json_obj(
        json.loads((LEGACY / vector["read_back"]).read_text("utf-8"))
    )
    assert read == from_json
    fleet = round_trip(read)
    # However the document was obtained (reader flags included), the same fleet.
    again = round_trip(from_json)
    assert again == fleet and again.warnings == fleet.warnings


@pytest.mark.parametrize("vector", loading_vectors(), ids=lambda v: str(v["file"]))
def test_read_fleet_matches_document_to_fleet(vector: dict[str, Any]) -> None:
    # read_fleet streams plain XML straight into the mapping; same fleet, same warnings.
    path = LEGACY / vector["file"]
    _source, fleet = read_fleet(path)
    expected = document_to_fleet(read_legacy(path).document)
    assert fleet == expected
    assert fleet.warnings == expected.warnings


def test_read_fleet_of_a_file_not_in_map_order(tmp_path: pathlib.Path) -> None:
    # MRPT enumerates tables in map order whatever the file order (FORMAT.md 1);
    # a hand-edited file may list them in any order.
    d = doc(
        rpd_list("B", "A"),
        selected("A"),
        params("A", ("k", "v")),
        module("A", "HAD_GPS", "0", "gps"),
        module("A", "HAD_SONAR", "0", "s0"),
        module("A", "HAD_SONAR", "1", "s1"),
        module("B", "HAD_LASER", "0", "l"),
        LegacyTable("A:notes", ("n",), (("x",),)),
        LegacyTable("zz", ("n",), ()),
    )
    data = write_xml(d)
    blocks = data.split(b"\t<table ")
    head, tables = blocks[0], blocks[1:]
    tables[-1] = tables[-1].replace(b"</CSimpleDatabase-MRPT-Object>\n", b"")
    shuffled = head + b"".join(b"\t<table " + t for t in reversed(tables))
    path = tmp_path / "reversed.db"
    path.write_bytes(shuffled + b"</CSimpleDatabase-MRPT-Object>\n")
    assert read_legacy(path).document == d
    expected = document_to_fleet(d)
    _source, fleet = read_fleet(path)
    assert fleet == expected
    assert fleet.warnings == expected.warnings


def test_seed_example_fleet() -> None:
    fleet = round_trip(read_legacy(LEGACY / "seed_example.db").document)
    assert fleet.selected == "Picasso"
    assert len(fleet.robots) == 4 and not fleet.opaque and not fleet.warnings
    picasso = next(r for r in fleet.robots if r.name == "Picasso")
    assert picasso.encoding == "utf-8"
    gps = [s for s in picasso.settings if s.module == "HAD_GPS"]
    assert len(gps) == 1 and "\n" in gps[0].config


def test_fleet_200_is_all_domain() -> None:
    fleet = round_trip(read_legacy(LEGACY / "fleet_200.db").document)
    assert len(fleet.robots) == 200 and not fleet.opaque
    assert all(len(r.settings) == 10 and r.params for r in fleet.robots)


def test_extra_tables_stay_opaque() -> None:
    fleet = round_trip(read_legacy(LEGACY / "extra_tables.db").document)
    notes = opaque_named(fleet, "Picasso:notes")
    assert notes.robot == "Picasso"
    for name in ("calibration_offsets", "maintenance_log", "zz_empty_custom"):
        assert opaque_named(fleet, name).robot is None
        assert "kept verbatim" in warning_for(fleet, name)


# -- specific shapes -----------------------------------------------------------------


def test_duplicate_robot_in_rpd_list_is_opaque() -> None:
    d = doc(rpd_list("A", "B", "A"), params("A", ("k", "v")), module("B", "HAD_GPS", "0", "c"))
    fleet = round_trip(d)
    assert fleet.robots == ()
    rpd = opaque_named(fleet, "RPD_list")
    assert rpd.robot is None and rpd.records == (("A",), ("B",), ("A",))
    assert "more than once" in warning_for(fleet, "RPD_list")
    # Without a robot list nothing is a robot table.
    assert opaque_named(fleet, "A:global_params").robot is None
    assert opaque_named(fleet, "B:HAD_GPS:0").robot is None


@pytest.mark.parametrize(
    ("table", "words"),
    [
        (LegacyTable("RPD_list", ("Robot_Name",), (("A",),)), "fields are"),
        (LegacyTable("RPD_list", ROBOT, ()), "lists no robot"),
    ],
    ids=["field-case", "empty"],
)
def test_unusable_rpd_list_is_opaque(table: LegacyTable, words: str) -> None:
    fleet = round_trip(doc(table, params("A", ("k", "v"))))
    assert fleet.robots == ()
    assert words in warning_for(fleet, "RPD_list")


def test_selection_of_unlisted_robot_is_opaque() -> None:
    fleet = round_trip(doc(rpd_list("A", "B"), selected("C")))
    assert fleet.selected is None
    assert [r.name for r in fleet.robots] == ["A", "B"]
    sel = opaque_named(fleet, "selected_RPD")
    assert sel.robot is None and sel.records == (("C",),)
    assert "'C'" in warning_for(fleet, "selected_RPD")


@pytest.mark.parametrize(
    "table",
    [
        LegacyTable("selected_RPD", SELECTED, (("A",), ("B",))),
        LegacyTable("selected_RPD", SELECTED, ()),
        LegacyTable("selected_RPD", ("robot_name",), (("A",),)),
    ],
    ids=["two-records", "no-record", "wrong-field"],
)
def test_malformed_selection_is_opaque(table: LegacyTable) -> None:
    fleet = round_trip(doc(rpd_list("A", "B"), table))
    assert fleet.selected is None
    assert opaque_named(fleet, "selected_RPD").robot is None


def test_selection_without_rpd_list_is_opaque() -> None:
    fleet = round_trip(doc(selected("A"), params("A", ("k", "v"))))
    assert fleet.robots == () and fleet.selected is None
    assert len(fleet.opaque) == 2


@pytest.mark.parametrize("order", [("A", "A:B"), ("A:B", "A")])
def test_robot_names_with_colons(order: tuple[str, str]) -> None:
    d = doc(
        rpd_list(*order),
        selected("A:B"),
        module("A:B", "HAD_GPS", "0", "gps of A:B"),
        module("A", "HAD_GPS", "0", "gps of A"),
        params("A:B", ("owner", "A:B")),
        params("A", ("owner", "A")),
    )
    fleet = round_trip(d)
    assert not fleet.opaque and not fleet.warnings
    assert fleet.selected == "A:B"
    robots = {r.name: r for r in fleet.robots}
    assert [r.name for r in fleet.robots] == list(order)
    assert robots["A:B"].settings == (ModuleSettings("HAD_GPS", "0", "gps of A:B"),)
    assert robots["A"].settings == (ModuleSettings("HAD_GPS", "0", "gps of A"),)
    assert robots["A:B"].params == (GlobalParam("owner", "A:B"),)
    assert robots["A"].params == (GlobalParam("owner", "A"),)


def test_longest_prefix_whose_remainder_fits_wins() -> None:
    # mapping.split_robot_table: "the longest listed prefix whose remainder is
    # global_params or <module>:<alias> wins".  For "A:B:c" the prefix "A:B"
    # leaves "c", which fits neither; "A" leaves "B:c", a module and an alias.
    d = doc(rpd_list("A", "A:B"), module("A:B", "c", "0", "of A:B"), module("A", "B", "c", "of A"))
    fleet = round_trip(d)
    robots = {r.name: r for r in fleet.robots}
    assert robots["A:B"].settings == (ModuleSettings("c", "0", "of A:B"),)
    assert robots["A"].settings == (ModuleSettings("B", "c", "of A"),)
    assert not fleet.opaque


def test_colon_robot_tables_that_fit_no_shape() -> None:
    d = doc(
        rpd_list("A", "A:B"),
        module("A:B", "m", "x", "c"),
        LegacyTable("A:B:notes", ("n",), (("1",),)),  # not a config table
        LegacyTable("A:B:C:D", ("n",), ()),
        LegacyTable("A:", ("n",), ()),
        LegacyTable("A::x", CONFIG, (("c",),)),  # empty module name
    )
    fleet = round_trip(d)
    robots = {r.name: r for r in fleet.robots}
    assert robots["A:B"].settings == (ModuleSettings("m", "x", "c"),)
    assert opaque_named(fleet, "A:B:notes").robot in ("A", "A:B")
    assert opaque_named(fleet, "A:B:C:D").robot in ("A", "A:B")
    assert opaque_named(fleet, "A:").robot == "A"
    assert opaque_named(fleet, "A::x").robot == "A"


@pytest.mark.parametrize("configs", [(), ("one", "two")], ids=["0-records", "2-records"])
def test_module_table_with_wrong_record_count_is_opaque(configs: tuple[str, ...]) -> None:
    d = doc(rpd_list("A"), module("A", "HAD_GPS", "0", *configs), module("A", "HAD_GPS", "1", "k"))
    fleet = round_trip(d)
    (robot,) = fleet.robots
    assert robot.settings == (ModuleSettings("HAD_GPS", "1", "k"),)
    bad = opaque_named(fleet, "A:HAD_GPS:0")
    assert bad.robot == "A" and bad.records == tuple((c,) for c in configs)
    assert "config" in warning_for(fleet, "A:HAD_GPS:0")


def test_module_table_with_wrong_fields_is_opaque() -> None:
    d = doc(
        rpd_list("A"),
        LegacyTable("A:HAD_GPS:0", ("Config",), (("x",),)),
        LegacyTable("A:HAD_GPS:1", ("config", "extra"), (("x", "y"),)),
    )
    fleet = round_trip(d)
    assert fleet.robots[0].settings == ()
    assert opaque_named(fleet, "A:HAD_GPS:0").robot == "A"
    assert opaque_named(fleet, "A:HAD_GPS:1").robot == "A"


def test_empty_global_params_is_opaque() -> None:
    d = doc(rpd_list("A", "B"), LegacyTable("A:global_params", PARAMS, ()), params("B", ("k", "")))
    fleet = round_trip(d)
    robots = {r.name: r for r in fleet.robots}
    assert robots["A"].params == ()
    assert robots["B"].params == (GlobalParam("k", ""),)
    gp = opaque_named(fleet, "A:global_params")
    assert gp.robot == "A" and gp.fields == PARAMS and gp.records == ()
    assert "at least one record" in warning_for(fleet, "A:global_params")


def test_global_params_with_wrong_fields_is_opaque() -> None:
    d = doc(rpd_list("A"), LegacyTable("A:global_params", ("Param", "value"), (("k", "v"),)))
    fleet = round_trip(d)
    assert fleet.robots[0].params == ()
    assert opaque_named(fleet, "A:global_params").robot == "A"


def test_duplicate_params_keep_their_order() -> None:
    d = doc(rpd_list("A"), params("A", ("k", "2"), ("k", "1"), ("a", "")))
    fleet = round_trip(d)
    assert fleet.robots[0].params == (
        GlobalParam("k", "2"),
        GlobalParam("k", "1"),
        GlobalParam("a", ""),
    )


def test_tables_of_unlisted_robots_are_opaque_and_unbound() -> None:
    d = doc(rpd_list("A"), params("Z", ("k", "v")), module("Z", "HAD_GPS", "0", "c"))
    fleet = round_trip(d)
    assert opaque_named(fleet, "Z:global_params").robot is None
    assert opaque_named(fleet, "Z:HAD_GPS:0").robot is None


def test_values_keep_whitespace_and_nul() -> None:
    # Binary files carry everything; the mapping must not touch any of it.
    config = "\n [gps]\r\n\tCOM_port = COM1 \x00tail\n"
    d = doc(rpd_list(" A "), params(" A ", (" k ", " v\t")), module(" A ", "m", "", config))
    fleet = round_trip(d)
    assert fleet.robots[0].settings == (ModuleSettings("m", "", config),)


# -- encodings -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("rel", "expected"),
    [
        ("quirks/written_latin1_trailing.db", {"José": b"Jos\xe9", "Señor Bot": b"Se\xf1or Bot"}),
        ("quirks/iso_8859_1_midword.db", {"Café au lait": b"Caf\xe9 au lait"}),
    ],
)
def test_non_utf8_robots_decode_to_text(rel: str, expected: dict[str, bytes]) -> None:
    d = read_legacy(LEGACY / rel).document
    fleet = round_trip(d)
    assert {r.name: r.encoding for r in fleet.robots} == dict.fromkeys(expected, "cp1252")
    for r in fleet.robots:
        assert r.name.encode(r.encoding) == expected[r.name]
    rpd = fleet_to_document(fleet).table("RPD_list")
    assert rpd is not None
    assert [to_bytes(rec[0]) for rec in rpd.records] == list(expected.values())


def test_latin1_params_decode_with_the_robot() -> None:
    fleet = round_trip(read_legacy(LEGACY / "quirks/written_latin1_trailing.db").document)
    jose = next(r for r in fleet.robots if r.name == "José")
    assert jose.params[0] == GlobalParam("robot_description", "robot café")
    assert all(not _surrogates([p.name, p.value]) for p in jose.params)


def test_one_latin1_value_makes_the_whole_robot_cp1252() -> None:
    utf8_name = "Ñandú"
    d = doc(
        rpd_list(utf8_name, "B"),
        params(utf8_name, ("note", "caf\udce9")),
        module("B", "m", "0", "plain"),
    )
    fleet = round_trip(d)
    robots = {r.encoding: r for r in fleet.robots}
    # The UTF-8 bytes of the name are read as cp1252 too: the bytes, not the
    # text, are what must survive.
    cp = robots["cp1252"]
    assert cp.name.encode("cp1252") == utf8_name.encode("utf-8")
    assert cp.params == (GlobalParam("note", "café"),)
    assert robots["utf-8"].name == "B"


def test_bytes_cp1252_lacks_fall_back_to_latin1() -> None:
    d = doc(rpd_list("r\udc81"), params("r\udc81", ("k", "\udc8d\udce9")))
    fleet = round_trip(d)
    (robot,) = fleet.robots
    assert robot.encoding == "latin-1"
    assert robot.name == "r\x81"


def test_opaque_tables_get_their_own_encoding() -> None:
    d = doc(
        rpd_list("A"),
        LegacyTable("notes", ("t\udce9xt",), (("caf\udce9",), ("ok",))),
        LegacyTable("A:notes", ("n",), (("\udc81",),)),
        LegacyTable("plain", ("n",), (("日本",),)),
    )
    fleet = round_trip(d)
    assert opaque_named(fleet, "notes").encoding == "cp1252"
    assert opaque_named(fleet, "notes").records == (("café",), ("ok",))
    bound = [o for o in fleet.opaque if o.robot == "A"]
    assert len(bound) == 1 and bound[0].encoding == "latin-1"
    assert opaque_named(fleet, "plain").encoding == "utf-8"
    assert opaque_named(fleet, "plain").records == (("日本",),)


def test_robots_whose_bytes_decode_to_the_same_text() -> None:
    # b"Jos\xe9" (cp1252) and b"Jos\xc3\xa9" (UTF-8) are different robots in the
    # file; both decode to "José".  Whatever the fleet holds, the export must
    # give back the same bytes, including which one is selected.
    for chosen in ("Jos\udce9", "José"):
        d = doc(
            rpd_list("Jos\udce9", "José"),
            selected(chosen),
            params("Jos\udce9", ("k", "latin")),
            params("José", ("k", "utf")),
        )
        fleet = round_trip(d)
        # Decoded per robot they would both be "José": the file falls back to one codec.
        assert len({r.name for r in fleet.robots}) == 2


def test_hand_built_fleet_exports_with_its_encodings() -> None:
    fleet = Fleet(
        robots=(
            Robot(
                "José", (GlobalParam("desc", "café"),), (ModuleSettings("m", "0", "é"),), "cp1252"
            ),
            Robot("Ana", (), (ModuleSettings("m", "0", "€"),), "utf-8"),
        ),
        selected="José",
        opaque=(OpaqueTable("log", ("msg",), (("día",),), "cp1252", None),),
    )
    d = fleet_to_document(fleet)
    assert [to_bytes(r[0]) for r in (d.table("RPD_list") or rpd_list()).records] == [
        b"Jos\xe9",
        b"Ana",
    ]
    sel = d.table("selected_RPD")
    assert sel is not None and to_bytes(sel.records[0][0]) == b"Jos\xe9"
    gp = d.table("Jos\udce9:global_params")
    assert gp is not None and to_bytes(gp.records[0][1]) == b"caf\xe9"
    ana = d.table("Ana:m:0")
    assert ana is not None and to_bytes(ana.records[0][0]) == "€".encode()
    log = d.table("log")
    assert log is not None and to_bytes(log.records[0][0]) == b"d\xeda"
    # Read back, every robot and table gets its codec again: a store merged
    # from files of different encodings re-imports its own export unchanged.
    assert document_to_fleet(d) == fleet


# -- property ------------------------------------------------------------------------

_RAW_NAMES = [
    b"Picasso",
    b"A",
    b"A:B",
    b"A:B:C",
    b"Jos\xe9",
    "José".encode(),
    b"Se\xf1or",
    b"r\x81",
    b"",
    b" pad ",
    "日本".encode(),
    b"x\x00y",
]
_CONFUSABLE = [
    [b"Jos\xe9", "José".encode()],
    [b"\x80", "€".encode()],
    [b"\xc3\xa9", "Ã©".encode()],
]
_raw_value = st.one_of(
    st.binary(max_size=8),
    st.text(max_size=6).map(lambda s: s.encode("utf-8")),
    st.text(st.characters(max_codepoint=0xFF), max_size=6).map(lambda s: s.encode("latin-1")),
    st.sampled_from([b"", b" \t\r\n", b"caf\xe9", b"\x80\x9f", b"a:b", b"\xc3"]),
)
_raw_robot = st.one_of(st.sampled_from(_RAW_NAMES), st.binary(max_size=5))
_raw_module = st.one_of(
    st.sampled_from([b"HAD_GPS", b"HAD_SONAR", b"m", b"", b"global_params", b"a:b", b"caf\xe9"]),
    st.binary(max_size=4),
)
_raw_alias = st.one_of(
    st.sampled_from([b"0", b"1", b"10", b"", b"x:y", b"\xe9"]), st.binary(max_size=3)
)


def _s(b: bytes) -> str:
    return from_bytes(b)


@st.composite
def _table(draw: st.DrawFn, name: bytes, fields: tuple[bytes, ...], n: int | None) -> LegacyTable:
    count = draw(st.integers(0, 3)) if n is None else n
    records = tuple(tuple(_s(draw(_raw_value)) for _ in fields) for _ in range(count))
    return LegacyTable(_s(name), tuple(_s(f) for f in fields), records)


@st.composite
def fleet_documents(draw: st.DrawFn) -> LegacyDocument:
    robots = draw(st.lists(_raw_robot, max_size=4, unique=draw(st.booleans())))
    if draw(st.integers(0, 2)) == 0:
        # Different bytes that decode to the same text with different codecs.
        robots += draw(st.permutations(draw(st.sampled_from(_CONFUSABLE))))
    tables: list[LegacyTable] = []
    if draw(st.integers(0, 9)):
        field = draw(st.sampled_from([b"robot_name"] * 5 + [b"Robot_Name"]))
        tables.append(LegacyTable("RPD_list", (_s(field),), tuple((_s(r),) for r in robots)))
    choice = draw(st.integers(0, 4))
    if choice and robots:
        pick = draw(st.sampled_from(robots)) if choice < 3 else draw(_raw_robot)
        recs = ((_s(pick),),) * (2 if choice == 4 else 1)
        tables.append(LegacyTable("selected_RPD", SELECTED, recs))
    for r in robots:
        if draw(st.booleans()):
            fields = draw(st.sampled_from([(b"param", b"value")] * 4 + [(b"param",), ()]))
            n = draw(st.sampled_from([None, None, 0]))
            tables.append(draw(_table(r + b":global_params", fields, n)))
        for _ in range(draw(st.integers(0, 3))):
            name = r + b":" + draw(_raw_module) + b":" + draw(_raw_alias)
            fields = draw(st.sampled_from([(b"config",)] * 5 + [(b"Config",), (b"config", b"x")]))
            n = draw(st.sampled_from([1, 1, 1, 1, 0, 2]))
            tables.append(draw(_table(name, fields, n)))
        if draw(st.integers(0, 3)) == 0:
            tables.append(draw(_table(r + b":" + draw(_raw_value), (b"n",), None)))
    for _ in range(draw(st.integers(0, 3))):
        fields = tuple(draw(st.lists(_raw_value, max_size=3)))
        tables.append(draw(_table(draw(_raw_value), fields, None)))
    return LegacyDocument.from_tables(tables)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleet_documents())
# Found by this property (it needs a confusable pair and the right selection,
# so it does not come up in every run).
@example(doc(rpd_list("Jos\udce9", "José"), selected("Jos\udce9")))
def test_fleet_shaped_documents_round_trip(d: LegacyDocument) -> None:
    round_trip(d)


def test_strategy_helpers() -> None:
    assert _s(b"Jos\xe9") == "Jos\udce9"
    assert _surrogates(["a\udce9"]) and not _surrogates(["José"])
