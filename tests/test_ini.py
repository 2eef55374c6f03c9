"""``rpdstore.ini``: a settings text read as MRPT's CConfigFileMemory (SimpleIni) reads it.

One hand-written text per rule of the module docstring, the numbers ``value_num``
takes and refuses, a hypothesis property over texts made of the characters the
rules care about, and every settings block of the real vector ``fleet_200``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from rpdstore import ini

LEGACY = Path(__file__).parent / "fixtures" / "legacy"

Row = tuple[int, str, str, str, float | None]

RULES: dict[str, tuple[str, list[Row]]] = {
    # IsComment after the leading blanks are skipped: ';' and '#' only.
    "comments": ("; a = 1\n  # b = 2\n\t;c = 3\nd = 4", [(4, "", "d", "4", 4.0)]),
    # A '//' line has no '=' (ignored as any such line), or it is a key named '// ...'.
    "slash lines": (
        "// SICK LMS-200\n// note = x\nk = 1",
        [(2, "", "// note", "x", None), (3, "", "k", "1", 1.0)],
    ),
    # readString cuts at the first '//' only when whitespace precedes it.
    "inline //": (
        "a = 9600 // bps\nb = 9600// bps\nc = http://x\nd = http://x // y\n"
        "e = // x\nf = 1\t// tab\ng = 2 \v// vt",
        [
            (1, "", "a", "9600", 9600.0),
            (2, "", "b", "9600// bps", None),
            (3, "", "c", "http://x", None),
            (4, "", "d", "http://x // y", None),  # the first '//' is not after a blank
            (5, "", "e", "// x", None),  # at the start: pos > 0 fails
            (6, "", "f", "1", 1.0),
            (7, "", "g", "2", 2.0),  # C isspace(): \v counts, and is dropped before the cut
        ],
    ),
    "keys before any section": (
        "k = 1\n[s]\nk = 2",
        [(1, "", "k", "1", 1.0), (3, "s", "k", "2", 2.0)],
    ),
    # '[]' (blanks allowed) is the section "" of the keys before any header.
    "empty header": (
        "k = 1\n[s]\nj = 2\n[ \t]\nk = 3",
        [(5, "", "k", "3", 3.0), (3, "s", "j", "2", 2.0)],
    ),
    "header spacing and trailing text": (
        "[ A b ] trailing = x\nk = 1\n[c]d]\nm = 2",
        [(2, "A b", "k", "1", 1.0), (4, "c", "m", "2", 2.0)],
    ),
    # SI_GenericNoCase: ASCII letters only; the first spelling of each name stays.
    "case-insensitive names": (
        "[GPS]\nBaud_Rate = 1\n[gps]\nbaud_RATE = 2\n[Ä]\nÄ = 3\n[ä]\nä = 4",
        [
            (4, "GPS", "Baud_Rate", "2", 2.0),
            (6, "Ä", "Ä", "3", 3.0),
            (8, "ä", "ä", "4", 4.0),
        ],
    ),
    # No MultiKey: the last value wins, reported at its own line, in first-seen order.
    "repeated keys": (
        "a = 1\nb = 2\na = 3\n",
        [(3, "", "a", "3", 3.0), (2, "", "b", "2", 2.0)],
    ),
    "empty key": ("= 1\n \t= 2\nk=3", [(3, "", "k", "3", 3.0)]),
    "no =": ("just text\nk\n[s]\nnothing here", []),
    "trimming": ("  key \t=\t value  \t\n", [(1, "", "key", "value", None)]),
    "key characters": (
        "a;b = 1\nc#d = 2\ne[f] = 3\ng = h = i",
        [
            (1, "", "a;b", "1", 1.0),
            (2, "", "c#d", "2", 2.0),
            (3, "", "e[f]", "3", 3.0),
            (4, "", "g", "h = i", None),
        ],
    ),
    # IsNewLineChar: LF, CR, CR LF; LF CR is two line ends.
    "line ends": (
        "a = 1\rb = 2\r\nc = 3\nd = 4\n\re = 5",
        [
            (1, "", "a", "1", 1.0),
            (2, "", "b", "2", 2.0),
            (3, "", "c", "3", 3.0),
            (4, "", "d", "4", 4.0),
            (6, "", "e", "5", 5.0),
        ],
    ),
    # MRPT_IniFileParser drops a backslash and the one line end after it.
    "continuation": (
        "k = a\\\n  b\nj = 2\\\r\n0\\\r\\\n\nm = x\\\\\ny\nend = z\\",
        [
            (1, "", "k", "a  b", None),
            (3, "", "j", "20", 20.0),
            (7, "", "m", "x\\y", None),  # only the backslash right before the line end goes
            (9, "", "end", "z\\", None),  # at the end of the text it is no continuation
        ],
    ),
    # Only a backslash ending its own line joins: the first of two stays, even when the
    # line joined is empty.
    "double backslash": ("a = x\\\\\n\nk = 1", [(1, "", "a", "x\\", None), (3, "", "k", "1", 1.0)]),
    "continuation into a comment": ("; note \\\nk = 1\nj = 2", [(3, "", "j", "2", 2.0)]),
    "NUL ends the text": ("a = 12\x003\nb = 2", [(1, "", "a", "12", 12.0)]),
    # MRPT's SimpleIni has no BOM handling: the BOM is the first line's first character.
    "BOM": (
        "\ufeff[gps]\nk = 1\n\ufeffj = 2",
        [(2, "", "k", "1", 1.0), (3, "", "\ufeffj", "2", 2.0)],
    ),
    "BOM key": ("\ufeffk = 1", [(1, "", "\ufeffk", "1", 1.0)]),
    # A '[' without ']' on its line: the keys up to the next valid header are lost.
    "unterminated header": (
        "a = 0\n[gps\nk = 1\n; c\nj = 2\n[ok]\nm = 3",
        [(1, "", "a", "0", 0.0), (7, "ok", "m", "3", 3.0)],
    ),
    # After '[' SimpleIni skips line ends too: the name is on the next non-blank line.
    "header name on the next line": (
        "[ \n\n  ; gps ] x\nk = 1",
        [(4, "; gps", "k", "1", 1.0)],
    ),
    "header name line without ]": ("[\nk = 1\nj = 2\n[s]\nm = 3", [(5, "s", "m", "3", 3.0)]),
}


@pytest.mark.parametrize("rule", RULES)
def test_rule(rule: str) -> None:
    text, expected = RULES[rule]
    assert ini.rows(text) == expected
    assert ini.entries(text) == [ini.Entry(*r) for r in expected]


NUMBERS = {
    "42": 42.0,
    "-7": -7.0,
    "+3": 3.0,
    "0.25": 0.25,
    ".5": 0.5,
    "1.": 1.0,
    "-0": 0.0,
    "1e3": 1000.0,
    "-2.5E-2": -0.025,
    "+1e+2": 100.0,
}
NOT_NUMBERS = [
    "",
    "inf",
    "-inf",
    "+Infinity",
    "nan",
    "-nan",
    "1e999",  # overflows to inf
    "1_000",
    "0x10",
    "9600 baud",
    "1e",
    "١٢",  # Arabic-Indic digits: float() takes them, C's atof does not
    "１２",  # fullwidth
    "1\v",  # float() would strip the \v the value keeps
    "1\f",
    "true",
]


@pytest.mark.parametrize("value", NUMBERS)
def test_numbers(value: str) -> None:
    assert ini.number(value) == NUMBERS[value]
    assert ini.rows(f"k = {value}") == [(1, "", "k", value, NUMBERS[value])]


@pytest.mark.parametrize("value", NOT_NUMBERS)
def test_not_numbers(value: str) -> None:
    assert ini.number(value) is None
    assert [r[4] for r in ini.rows(f"k = {value}")] == [None]


def test_fold_and_lookup() -> None:
    assert ini.fold("Baud_RATE") == "baud_rate"
    assert ini.fold("ÄB") == "Äb"  # only ASCII letters fold
    text = "[GPS]\nBaud_Rate = 4800 // NMEA\n[extra]\nbaud_rate = 1\n[Ä]\nx = 2"
    both = ini.lookup(text, " BAUD_rate ")
    assert [(e.section, e.value) for e in both] == [("GPS", "4800"), ("extra", "1")]
    assert ini.lookup(text, "baud_rate", section=" gps ") == [
        ini.Entry(2, "GPS", "Baud_Rate", "4800", 4800.0)
    ]
    assert ini.lookup(text, "x", section="ä") == []
    assert ini.lookup(text, "missing") == []


# -- property ---------------------------------------------------------------------------

TEXTS = st.text(alphabet="[]=;#/ \t\n\r\\abAB01.", max_size=200)
NEWLINE = re.compile(r"\r\n|\r|\n")


@given(TEXTS)
def test_any_text_parses(text: str) -> None:
    found = ini.entries(text)
    lines = len(NEWLINE.split(text))
    assert all(1 <= e.line <= lines for e in found)
    assert len({e.line for e in found}) == len(found)  # a line assigns one key
    assert len({(ini.fold(e.section), ini.fold(e.key)) for e in found}) == len(found)
    # A trailing backslash would join the appended line (a continuation): not unrelated.
    assume(not text.endswith("\\"))
    # After a final CR, an LF would make one CR LF line end of the two (and a "\\ CR"
    # continuation a "\\ CR LF" one, which joins the appended line): end it with CR.
    end = "\r" if text.endswith("\r") else "\n"
    assert ini.entries(text + end + "; unrelated = comment") == found


# -- real vector ------------------------------------------------------------------------

FLEET: dict[str, Any] = json.loads((LEGACY / "fleet_200.json").read_text("utf-8"))
CONFIGS = [t["records"][0][0] for t in FLEET.values() if t["fields"] == ["config"]]
SECTION = re.compile(r"^\[(\w+)\]$")
ASSIGN = re.compile(r"^(\w+) = (.*)$")


def test_every_key_of_fleet_200() -> None:
    assert len(CONFIGS) == 2000
    for config in CONFIGS:
        found = {(e.section, e.key): e.value for e in ini.entries(config)}
        expected: dict[tuple[str, str], str] = {}
        section = ""
        for line in config.split("\n"):
            if m := SECTION.match(line):
                section = m.group(1)
            elif m := ASSIGN.match(line):
                expected[(section, m.group(1))] = m.group(2)
        assert expected
        assert found == expected, config
