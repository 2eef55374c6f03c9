"""Editing: ``robot``, ``param`` and ``settings`` commands, their checks, one changeset each.

Each test runs on real stores from ``tests/conftest.py`` (a SQLite file, and a
PostgreSQL schema with ``$RPDSTORE_TEST_PG_URL``), through the CLI (Typer's
``CliRunner``) and the Python API.  A refused edit must leave the store as it
was: judged by a full export and every table's row count, history included.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import ok, one_error, row_counts, rpd_file
from typer.testing import CliRunner, Result

import rpdstore
from rpdstore import ConflictError, NotFoundError
from rpdstore.cli import app
from rpdstore.data import sample_path
from rpdstore.db.engine import read_connection
from rpdstore.db.load import load_fleet
from rpdstore.errors import EditError, SectionNeededError
from rpdstore.importers.csimpledb.document import LegacyTable
from rpdstore.importers.csimpledb.files import read_fleet
from rpdstore.ini_edit import set_ini_value
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, Robot

SAMPLE = sample_path()
LEGACY = Path(__file__).parent / "fixtures" / "legacy"
EXTRA = LEGACY / "extra_tables.db"
LATIN1 = LEGACY / "quirks" / "written_latin1_trailing.db"  # robots José, Señor Bot (cp1252)
RUNNER = CliRunner()

GPS = "// This is a configuration block for HAD_GPS\n[gps]\nCOM_port = COM1\nbaud_rate = 9600"


@pytest.fixture(autouse=True)
def _no_ambient_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # A store named by the developer's environment or cwd must not leak in.
    monkeypatch.delenv("RPDSTORE_DB", raising=False)
    monkeypatch.chdir(tmp_path)


def invoke(*args: str | Path, input: bytes | str | None = None) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args], input=input)


def cli(store: str, *args: str | Path, input: bytes | str | None = None) -> str:
    """Run one command on ``store``; it must succeed. Returns stdout."""
    return ok(invoke("--db", store, *args, input=input))


def history_ids(store: str) -> list[int]:
    return [c["id"] for c in json.loads(cli(store, "history", "--json"))]


def changed_robots(store: str, cs: int) -> list[str]:
    """The robots ``show CS`` lists, in store order."""
    data = json.loads(cli(store, "show", str(cs), "--json"))
    return [r["robot"] for r in data["changes"]["robots"]]


def fleet(store: str) -> Fleet:
    with rpdstore.open_store(store) as s, read_connection(s.engine()) as conn:
        return load_fleet(conn)


def robot(store: str, name: str) -> Robot:
    (found,) = [r for r in fleet(store).robots if r.name == name]
    return found


def exported(store: str, out: Path) -> Fleet:
    """The store exported to a legacy file, read back as MRPT would."""
    with rpdstore.open_store(store) as s:
        s.export_file(out)
    return read_fleet(out)[1]


def content(store: str, scratch: Path) -> tuple[bytes, dict[str, int]]:
    """What the store holds (a binary export) and every table's row count."""
    out = scratch / "content.bin"
    with rpdstore.open_store(store) as s:
        s.export_file(out, fmt="binary")
    data = out.read_bytes()
    out.unlink()
    return data, row_counts(store)


@pytest.fixture
def sample(store_url: str) -> str:
    """A store with the bundled sample imported (changeset 1), on each backend."""
    with rpdstore.open_store(store_url) as store:
        store.import_file(SAMPLE)
    return store_url


# -- parameters ------------------------------------------------------------------------


def test_param_set_changes_the_first_match_or_appends(store_url: str, tmp_path: Path) -> None:
    params = [("Speed", "1"), ("x", "2"), ("SPEED", "3"), ("été", "a")]
    cli(store_url, "import", rpd_file(tmp_path / "r.db", ["R"], params={"R": params}))
    # getParam matches ASCII-case-insensitively and reads the first record: that one changes.
    assert cli(store_url, "param", "set", "speed", "9", "-r", "R") == (
        "changeset 2: 1 robot changed\n"
    )
    assert robot(store_url, "R").params == (
        GlobalParam("Speed", "9"),  # the stored spelling is kept
        GlobalParam("x", "2"),
        GlobalParam("SPEED", "3"),
        GlobalParam("été", "a"),
    )
    assert cli(store_url, "param", "SPEED", "-r", "R") == "9\n"
    # Only ASCII letters fold: ÉTÉ is not été, so it is appended, as a missing name is.
    cli(store_url, "param", "set", "ÉTÉ", "b", "-r", "R")
    cli(store_url, "param", "set", "wheels", "4", "-r", "R")
    assert [tuple(p) for p in robot(store_url, "R").params] == [
        ("Speed", "9"),
        ("x", "2"),
        ("SPEED", "3"),
        ("été", "a"),
        ("ÉTÉ", "b"),
        ("wheels", "4"),
    ]
    # Values are text, kept as given (spaces, quotes, markup, non-ASCII).
    value = ' <a href="x">&amp;</a>  Ñ\t'
    cli(store_url, "param", "set", "x", value, "-r", "R")
    assert cli(store_url, "param", "x", "-r", "R", "--json") == (
        json.dumps({"robot": "R", "name": "x", "value": value}, ensure_ascii=False, indent=2) + "\n"
    )
    assert exported(store_url, tmp_path / "out.db").robots[0].params[1] == GlobalParam("x", value)
    assert history_ids(store_url) == [5, 4, 3, 2, 1]


def test_param_unset_removes_every_match(store_url: str, tmp_path: Path) -> None:
    params = [("Speed", "1"), ("x", "2"), ("SPEED", "3"), ("spéed", "4")]
    cli(store_url, "import", rpd_file(tmp_path / "r.db", ["R"], params={"R": params}))
    assert cli(store_url, "param", "unset", "sPeEd", "-r", "R") == (
        "changeset 2: 1 robot changed\n"
    )
    assert [tuple(p) for p in robot(store_url, "R").params] == [("x", "2"), ("spéed", "4")]
    one_error(invoke("--db", store_url, "param", "speed", "-r", "R"))
    assert cli(store_url, "param", "unset", "speed", "-r", "R") == "nothing to change\n"
    assert history_ids(store_url) == [2, 1]
    # Unsetting every parameter leaves no global_params table in an export.
    cli(store_url, "param", "unset", "x", "--all")
    cli(store_url, "param", "unset", "spéed", "--all")
    out = tmp_path / "out.db"
    cli(store_url, "export", out)
    assert b"global_params" not in out.read_bytes()


def test_shape_2d_must_be_a_2xn_matrix(sample: str, tmp_path: Path) -> None:
    before = content(sample, tmp_path)
    for value, problem in (
        ("[1 2 3]", "has 1 rows, expected 2 (x and y)"),
        ("[1 2; 3]", "x has 2 values but y has 1"),
        ("1 2; 3 4", "is not a matrix: expected [x1 x2 ...; y1 y2 ...]"),
        ("[1 a; 3 4]", "row 1 has a non-number 'a'"),
    ):
        line = one_error(invoke("--db", sample, "param", "set", "Shape_2D", value, "--all"))
        # The first robot chosen (store order) is named, with the value and the problem.
        assert line.startswith(f"error: robot 'SENA': shape_2D {value!r}"), line
        assert line.endswith(problem), line
    assert content(sample, tmp_path) == before
    cli(sample, "param", "set", "shape_2D", "[0 1 1; 0 0 1]", "-r", "Picasso")
    with rpdstore.open_store(sample) as store:
        assert store.shape_2d("Picasso") == rpdstore.Shape2D((0.0, 1.0, 1.0), (0.0, 0.0, 1.0))
    # An empty shape_2D (no footprint yet, as some legacy files have) is allowed.
    cli(sample, "param", "set", "shape_2D", "", "-r", "Sancho")
    with rpdstore.open_store(sample) as store:
        assert store.get_param("shape_2D", "Sancho") == ""


# -- settings --------------------------------------------------------------------------


def test_settings_set_from_a_file_and_from_stdin(sample: str, tmp_path: Path) -> None:
    text = "// Ñandú GPS\r\n[gps]\r\nCOM_port = COM3\r\n\tbaud_rate = 4800"  # no final newline
    f = tmp_path / "gps.ini"
    f.write_bytes(text.encode("utf-8"))
    assert cli(sample, "settings", "set", "HAD_GPS", "0", "--file", f, "-r", "Picasso") == (
        "changeset 2: 1 robot changed\n"
    )
    with rpdstore.open_store(sample) as store:
        assert store.settings_for_module("HAD_GPS", robot="Picasso") == text
    # (Click's Result.stdout turns CRLF into LF: compare the bytes.)
    shown = invoke("--db", sample, "settings", "HAD_GPS", "-r", "Picasso").stdout_bytes
    assert shown == (text + "\n").encode("utf-8")
    # A new alias, from standard input, is a new table of the robot.
    laser = "[laser]\nCOM_port = COM9\n"
    cli(sample, "settings", "set", "HAD_LASER", "1", "-", "-r", "Sancho", input=laser)
    with rpdstore.open_store(sample) as store:
        assert store.aliases("HAD_LASER", "Sancho") == ["1"]
        assert store.settings_for_module("HAD_LASER", "1", "Sancho") == laser
    sancho = robot(sample, "Sancho")
    assert sancho.settings[-1] == ModuleSettings("HAD_LASER", "1", laser)
    assert [s.alias for s in sancho.settings if s.module == "HAD_SONAR"] == ["0", "1", "2"]
    # Exported and read back: byte for byte.
    back = exported(sample, tmp_path / "out.db")
    (picasso,) = [r for r in back.robots if r.name == "Picasso"]
    assert picasso.settings[0] == ModuleSettings("HAD_GPS", "0", text)

    # How the text is given: exactly one of --file and '-'.
    for args in ((), ("-", "--file", f), ("gps.ini",)):
        one_error(invoke("--db", sample, "settings", "set", "HAD_GPS", "0", *args, "--all"), 2)
    bad = tmp_path / "latin1.ini"
    bad.write_bytes(b"[gps]\nname = caf\xe9\n")
    assert one_error(
        invoke("--db", sample, "settings", "set", "HAD_GPS", "0", "--file", bad, "--all")
    ) == (f"error: {bad}: is not UTF-8 text (byte 16)")
    missing = tmp_path / "missing.ini"
    line = one_error(
        invoke("--db", sample, "settings", "set", "HAD_GPS", "0", "--file", missing, "--all")
    )
    assert line.startswith(f"error: {missing}: cannot read: ")
    assert history_ids(sample) == [3, 2, 1]


def test_settings_remove(sample: str) -> None:
    assert cli(sample, "settings", "remove", "HAD_SONAR", "1", "-r", "Sancho") == (
        "changeset 2: 1 robot changed\n"
    )
    with rpdstore.open_store(sample) as store:
        assert store.aliases("HAD_SONAR", "Sancho") == ["0", "2"]
        assert store.get_param("HAD_SONAR:num_alias", "Sancho") == "2"
    assert cli(sample, "settings", "remove", "HAD_SONAR", "1", "-r", "Sancho") == (
        "nothing to change\n"
    )
    cli(sample, "settings", "remove", "HAD_GPS", "0", "--all")
    assert changed_robots(sample, 3) == ["Picasso"]
    assert [s.module for s in robot(sample, "Picasso").settings] == ["HAD_LASER"]
    assert history_ids(sample) == [3, 2, 1]


def test_named_alias_needs_the_flag(sample: str, tmp_path: Path) -> None:
    before = content(sample, tmp_path)
    for alias in ("front", "1.5", "٣", " 1"):
        assert one_error(
            invoke("--db", sample, "settings", "set", "HAD_GPS", alias, "-", "--all", input="x")
        ) == (
            f"error: alias {alias!r} of module 'HAD_GPS' is not a non-negative integer "
            "(pass --allow-named-alias to use a name)"
        )
    assert content(sample, tmp_path) == before
    cli(
        sample,
        *("settings", "set", "HAD_GPS", "front", "-", "-r", "Picasso", "--allow-named-alias"),
        input="[gps]\n",
    )
    with rpdstore.open_store(sample) as store:
        assert store.settings_for_module("HAD_GPS", "front", "Picasso") == "[gps]\n"
        assert store.aliases("HAD_GPS", "Picasso") == ["0", "front"]
    out = tmp_path / "out.db"
    cli(sample, "export", out)
    assert b'<table name="Picasso:HAD_GPS:front">' in out.read_bytes()


# -- settings set-key ------------------------------------------------------------------

INI = (
    "// GPS block: keep me\n"
    "top = 1\n"
    "\n"
    "[gps]\n"
    "COM_port = COM1   \n"
    "Baud_Rate=9600\n"
    "  # baud_rate = 1 (a comment)\n"
    "\n"
    "[backup]\n"
    "baud_rate = 4800\n"
    "[empty]\n"
    "[last]\n"
    "x = 1"
)


@pytest.mark.parametrize(
    ("section", "key", "value", "expected"),
    [
        # The key's first line, wherever it is; its spelling and spacing stay.
        (None, "baud_rate", "19200", INI.replace("Baud_Rate=9600", "Baud_Rate=19200")),
        (None, " BAUD_RATE ", "1", INI.replace("Baud_Rate=9600", "Baud_Rate=1")),
        ("backup", "baud_rate", "2", INI.replace("baud_rate = 4800", "baud_rate = 2")),
        ("BACKUP", "baud_rate", "2", INI.replace("baud_rate = 4800", "baud_rate = 2")),
        ("", "top", "2", INI.replace("top = 1", "top = 2")),
        # Missing key: after the last line of its section ...
        ("gps", "parity", "N", INI.replace("\n\n[backup]", "\n\nparity = N\n[backup]")),
        # ... before any section for the keys outside one ...
        ("", "new", "v", INI.replace("\n\n[gps]", "\n\nnew = v\n[gps]")),
        # ... under the header of a section that has no lines yet ...
        ("empty", "k", "v", INI.replace("[empty]\n", "[empty]\nk = v\n")),
        # ... at the end of the last section (the text's end gets its line end) ...
        ("last", "y", "2", INI + "\ny = 2\n"),
        # ... and a missing section is added at the end.
        ("new", "k", "v", INI + "\n[new]\nk = v\n"),
    ],
)
def test_set_ini_value(section: str | None, key: str, value: str, expected: str) -> None:
    assert set_ini_value(INI, section, key, value) == expected
    crlf = INI.replace("\n", "\r\n")
    assert set_ini_value(crlf, section, key, value) == expected.replace("\n", "\r\n")


def test_set_ini_value_in_empty_and_one_line_texts() -> None:
    assert set_ini_value("", None, "k", "v") == "k = v\n"
    assert set_ini_value("", "gps", "k", "v") == "[gps]\nk = v\n"
    assert set_ini_value("[gps]", "gps", "k", "v") == "[gps]\nk = v\n"
    assert set_ini_value("k=1", None, "k", "2") == "k=2"
    assert set_ini_value("k =  1\r\n", None, "k", "2") == "k =  2\r\n"  # spacing kept
    assert set_ini_value("k = 1  // why\n", None, "k", "2") == "k = 2  // why\n"
    assert set_ini_value("url = http://a  \n", None, "url", "b") == "url = b  \n"
    # A commented-out key is no key.
    assert set_ini_value("# k = 1\nk = 2\n", None, "K", "3") == "# k = 1\nk = 3\n"
    assert set_ini_value("// k = 1\n", None, "k", "3") == "// k = 1\nk = 3\n"
    assert set_ini_value("; k = 1\n[s]\n", "", "k", "3") == "; k = 1\nk = 3\n[s]\n"


@pytest.mark.parametrize(
    ("text", "section", "key", "why"),
    [
        # MRPT reads nothing after a NUL (a binary file can carry one): a key added
        # at the end, or a value replaced NUL and all, would not be what it reads.
        ("\0", None, "k", "holds a NUL"),
        ("k=1\0\nj=1", None, "k", "holds a NUL"),
        # A "[" line without "]" starts a section no read can name: a key added to
        # the section before it would land after it, unread.
        ("[s]\na=1\n[x ", "s", "b", "would not read back"),
        # A "[" alone on the last line takes the next line as its name.
        ("a=1\n[ ", "", "b", "would not read back"),
        # A backslash at the end joins nothing, until a line is added after it.
        ("a=1\nb\\", None, "c", "would not read back"),
    ],
)
def test_set_ini_value_refuses_an_edit_mrpt_would_not_read_back(
    text: str, section: str | None, key: str, why: str
) -> None:
    # Inputs the fuzzer found (fuzz/crashes/ini): each edit, made, read differently.
    with pytest.raises(EditError, match=why) as e:
        set_ini_value(text, section, key, "v", table="A:M:0")
    assert "settings A:M:0" in str(e.value) and "'settings set'" in str(e.value)


def test_set_ini_value_refuses_a_value_holding_a_nul() -> None:
    with pytest.raises(EditError, match="the value of 'k' holds a NUL character"):
        set_ini_value("k = 1\n", None, "k", "a\0b")


def test_set_ini_value_reads_a_value_with_a_comment_as_mrpt_does() -> None:
    # " // note" in the value is MRPT's comment: the key reads "a", as asked.
    assert set_ini_value("k = 1\n", None, "k", "a // b") == "k = a // b\n"


def test_set_ini_value_knows_only_mrpts_line_ends_and_blanks() -> None:
    # A form feed ends no line for MRPT (str.splitlines would make "[s]" a header)...
    assert set_ini_value("a=1\n;\f[s]\nb=2", "", "c", "3") == "a=1\n;\f[s]\nb=2\nc = 3\n"
    # ... and \x1f after a value is part of it, not a blank to keep after the new one.
    assert set_ini_value("k=1\x1f", None, "k", "new") == "k=new"


def test_a_missing_key_needs_its_section_where_the_text_has_sections() -> None:
    # Added before the first section, MRPT would read it as a key of no section.
    with pytest.raises(SectionNeededError) as e:
        set_ini_value(INI, None, "parity", "N", table="A:HAD_GPS:0")
    assert str(e.value) == (
        "settings table 'A:HAD_GPS:0' has no key 'parity': say where to add it with "
        "--section NAME (its sections: 'gps', 'backup', 'empty', 'last') or --section '' "
        "(before any section)"
    )
    assert (e.value.table, e.value.key, e.value.sections) == (
        "A:HAD_GPS:0",
        "parity",
        ("gps", "backup", "empty", "last"),
    )
    assert isinstance(e.value, EditError)
    # Sections compare folded, as MRPT's do: each is listed once, as first spelled.
    with pytest.raises(SectionNeededError, match=r"its sections: 'GPS'\)"):
        set_ini_value("[GPS]\na = 1\n[gps]\nb = 2\n", None, "c", "3")
    # A text of no sections (or only "[]", the section of none) has one place for it.
    assert set_ini_value("a = 1\n", None, "b", "2") == "a = 1\nb = 2\n"
    assert set_ini_value("[]\na = 1\n", None, "b", "2") == "[]\na = 1\nb = 2\n"


def test_set_key_of_a_missing_key_without_section_changes_nothing(
    store_url: str, tmp_path: Path
) -> None:
    settings = {"A": {("HAD_GPS", "0"): INI}, "B": {("HAD_GPS", "0"): "[gps]\nparity = E\n"}}
    cli(store_url, "import", rpd_file(tmp_path / "f.db", ["A", "B"], settings=settings))
    before = content(store_url, tmp_path)
    line = one_error(
        invoke("--db", store_url, "settings", "set-key", "HAD_GPS", "0", "parity", "N", "--all")
    )
    assert line.startswith("error: settings table 'A:HAD_GPS:0' has no key 'parity': ")
    assert "'gps', 'backup'" in line and "--section" in line
    assert content(store_url, tmp_path) == before  # B, which has the key, is not changed either
    # Saying where: in a section, or explicitly before any.
    cli(store_url, "settings", "set-key", "HAD_GPS", "0", "parity", "N", "-s", "gps", "--all")
    with rpdstore.open_store(store_url) as store:
        assert store.setting("HAD_GPS", "0", "parity", "gps", "A").value == "N"
        assert store.setting("HAD_GPS", "0", "parity", "gps", "B").value == "N"
    cli(store_url, "settings", "set-key", "HAD_GPS", "0", "top2", "1", "--section", "", "-r", "A")
    with rpdstore.open_store(store_url) as store:
        assert store.setting("HAD_GPS", "0", "top2", "", "A").line == 4  # after "top = 1"


def test_set_key_edits_settings_text_in_place(store_url: str, tmp_path: Path) -> None:
    sonar = "[sonar]\r\nCOM_port = COM5\r\nsensor_count = 8\r\n"
    settings = {
        "A": {("HAD_GPS", "0"): INI, ("HAD_SONAR", "0"): sonar, ("HAD_SONAR", "1"): sonar},
        "B": {("HAD_SONAR", "0"): sonar},
        "C": {("HAD_LASER", "0"): "[laser]\n"},
    }
    cli(store_url, "import", rpd_file(tmp_path / "f.db", ["A", "B", "C"], settings=settings))
    assert cli(store_url, "settings", "set-key", "HAD_GPS", "0", "baud_rate", "1", "-r", "A") == (
        "changeset 2: 1 robot changed\n"
    )
    with rpdstore.open_store(store_url) as store:
        assert store.settings_for_module("HAD_GPS", robot="A") == INI.replace(
            "Baud_Rate=9600", "Baud_Rate=1"
        )
    cli(store_url, "settings", "set-key", "HAD_GPS", "0", "k", "v", "--section", "empty", "-r", "A")
    with rpdstore.open_store(store_url) as store:
        assert store.settings_for_module("HAD_GPS", robot="A") == INI.replace(
            "Baud_Rate=9600", "Baud_Rate=1"
        ).replace("[empty]\n", "[empty]\nk = v\n")
    # Every alias matching the glob, on every chosen robot that has the module: one changeset.
    assert cli(store_url, "settings", "set-key", "HAD_SONAR", "*", "COM_port", "COM7", "--all") == (
        "changeset 4: 2 robots changed\n"
    )
    assert changed_robots(store_url, 4) == ["A", "B"]
    moved = sonar.replace("COM5", "COM7")
    for who, alias in (("A", "0"), ("A", "1"), ("B", "0")):
        (s,) = [s for s in robot(store_url, who).settings if s[:2] == ("HAD_SONAR", alias)]
        assert s.config == moved  # CRLF kept
    cli(store_url, "settings", "set-key", "HAD_SONAR", "1", "parity", "N", "-s", "sonar", "-r", "A")
    (s,) = [s for s in robot(store_url, "A").settings if s[:2] == ("HAD_SONAR", "1")]
    assert s.config == moved + "parity = N\r\n"
    # The same value again, or a robot without the module: nothing to change.
    assert cli(store_url, "settings", "set-key", "HAD_SONAR", "*", "COM_port", "COM7", "--all") == (
        "nothing to change\n"
    )
    assert cli(store_url, "settings", "set-key", "HAD_GPS", "0", "k", "v", "-r", "C") == (
        "nothing to change\n"
    )
    assert history_ids(store_url) == [5, 4, 3, 2, 1]
    line = one_error(
        invoke("--db", store_url, "settings", "set-key", "HAD_GPS", "0", "k", "a\nb", "--all")
    )
    assert line == "error: the value of 'k' spans lines"


# -- robots ----------------------------------------------------------------------------


def test_robot_add_remove_rename_copy(store_url: str, tmp_path: Path) -> None:
    cli(store_url, "import", EXTRA)  # Picasso (with table Picasso:notes), Sancho selected
    original = robot(store_url, "Picasso")
    out = tmp_path / "out.db"

    assert cli(store_url, "robot", "copy", "Picasso", "Picasso-2") == (
        "changeset 2: 1 robot changed\n"
    )
    back = exported(store_url, out)
    assert [r.name for r in back.robots] == ["Picasso", "Sancho", "Picasso-2"]
    copy = back.robots[2]
    assert (copy.params, copy.settings) == (original.params, original.settings)
    notes = {o.name: o for o in back.opaque if o.name.endswith(":notes")}
    assert set(notes) == {"Picasso:notes", "Picasso-2:notes"}
    assert notes["Picasso-2:notes"].records == notes["Picasso:notes"].records
    assert back.selected == "Sancho"  # a copy does not take the selection

    cli(store_url, "robot", "rename", "Sancho", "Sancho-X")  # the selected robot
    cli(store_url, "robot", "rename", "Picasso", "Pablo")
    assert cli(store_url, "selected") == "Sancho-X\n"
    back = exported(store_url, out)
    assert [r.name for r in back.robots] == ["Pablo", "Sancho-X", "Picasso-2"]  # in place
    assert back.robots[0].params == original.params
    assert back.selected == "Sancho-X"
    assert sorted(o.name for o in back.opaque) == [
        "Pablo:notes",
        "Picasso-2:notes",
        "calibration_offsets",
        "maintenance_log",
        "zz_empty_custom",
    ]
    assert [o.robot for o in fleet(store_url).opaque if o.name == "Pablo:notes"] == ["Pablo"]
    # The copy travels with its table, and a removal takes it away.
    assert cli(store_url, "robot", "add", "New") == "changeset 5: 1 robot changed\n"
    with rpdstore.open_store(store_url) as store:
        assert store.robots() == ["Pablo", "Sancho-X", "Picasso-2", "New"]
        with pytest.raises(NotFoundError):
            store.get_param("anything", "New")
    cli(store_url, "robot", "remove", "Pablo", "Picasso-*")
    removed = json.loads(cli(store_url, "show", "6", "--json"))["changes"]["robots"]
    assert [(r["robot"], r["kind"]) for r in removed] == [
        ("Pablo", "removed"),
        ("Picasso-2", "removed"),
    ]
    back = exported(store_url, out)
    assert [r.name for r in back.robots] == ["Sancho-X", "New"]
    assert [o.name for o in back.opaque] == [
        "calibration_offsets",
        "maintenance_log",
        "zz_empty_custom",
    ]
    cli(store_url, "robot", "remove", "--all")
    assert fleet(store_url).robots == ()
    assert history_ids(store_url) == [7, 6, 5, 4, 3, 2, 1]


def test_robot_add_creates_a_missing_store(tmp_path: Path) -> None:
    path = tmp_path / "new.sqlite"
    assert one_error(invoke("--db", path, "param", "set", "k", "v", "--all")) == (
        f"error: no store at {path}: import a file first or run 'rpdstore db upgrade'"
    )
    one_error(invoke("--db", path, "robot", "add", "a:b"))
    assert not path.exists()  # neither a refused edit nor a bad name leaves a store behind
    assert ok(invoke("--db", path, "robot", "add", "First", "--actor", "ann")) == (
        "changeset 1: 1 robot changed\n"
    )
    (first,) = json.loads(ok(invoke("--db", path, "history", "--json")))
    assert (first["command"], first["actor"], first["message"]) == (
        "edit",
        "ann",
        "robot add First",
    )


# -- choosing robots -------------------------------------------------------------------


def test_bulk_edits_are_one_changeset(sample: str) -> None:
    assert cli(sample, "param", "set", "k", "1", "-r", "S*") == "changeset 2: 3 robots changed\n"
    assert changed_robots(sample, 2) == ["SENA", "Sancho", "SimRobot"]
    cli(sample, "param", "set", "k", "2", "-r", "Picasso", "-r", "Sim*", "-r", "Picasso")
    assert changed_robots(sample, 3) == ["Picasso", "SimRobot"]
    cli(sample, "param", "set", "k", "3", "-r", "[PS]?N*")
    assert changed_robots(sample, 4) == ["SENA"]
    assert cli(sample, "param", "set", "k", "4", "--all") == "changeset 5: 4 robots changed\n"
    # --with-module keeps those of the chosen robots having the module (case as getParam).
    cli(sample, "param", "set", "k", "5", "--all", "--with-module", "HAD_GPS")
    assert changed_robots(sample, 6) == ["Picasso"]
    cli(sample, "param", "set", "k", "6", "-r", "S*", "--with-module", "had_sonar")
    assert changed_robots(sample, 7) == ["Sancho"]
    cli(sample, "settings", "remove", "HAD_LASER", "0", "--all", "--with-module", "HAD_GPS")
    assert changed_robots(sample, 8) == ["Picasso"]
    assert cli(sample, "param", "set", "k", "6", "--all", "--with-module", "HAD_NONE") == (
        "nothing to change\n"
    )
    with rpdstore.open_store(sample) as store:
        values = {r: store.get_param("k", r) for r in store.robots()}
        done = store.unset_param("k", robots=["S*"], message="tidy up")
    assert values == {"SENA": "4", "Sancho": "6", "Picasso": "5", "SimRobot": "4"}
    assert (done.changeset, done.robots, str(done)) == (
        9,
        ("SENA", "Sancho", "SimRobot"),
        "changeset 9: 3 robots changed",
    )
    assert history_ids(sample) == [9, 8, 7, 6, 5, 4, 3, 2, 1]


def test_an_edit_that_changes_nothing_writes_no_changeset(sample: str) -> None:
    for args in (
        ("param", "set", "max_linear_speed", "0.45", "-r", "Picasso"),
        ("param", "set", "MAX_LINEAR_SPEED", "0.45", "-r", "Picasso"),
        ("param", "unset", "no_such_param", "--all"),
        ("settings", "remove", "HAD_GPS", "7", "--all"),
        ("settings", "set-key", "HAD_GPS", "0", "baud_rate", "9600", "--all"),
        ("settings", "set-key", "HAD_NONE", "*", "k", "v", "--all"),
    ):
        assert cli(sample, *args) == "nothing to change\n", args
    assert cli(sample, "settings", "set", "HAD_GPS", "0", "-", "-r", "Picasso", input=GPS) == (
        "nothing to change\n"
    )
    with rpdstore.open_store(sample) as store:
        done = store.set_param("max_angular_speed_deg", "60", robots=["Picasso"])
        assert (done.changeset, done.robots, str(done)) == (None, (), "nothing to change")
        assert store.select("Picasso").changeset is None
    assert history_ids(sample) == [1]


# -- what edits refuse -----------------------------------------------------------------


def test_refused_edits_are_one_line_and_change_nothing(sample: str, tmp_path: Path) -> None:
    before = content(sample, tmp_path)
    nul = "error: {} contains a NUL byte, which the legacy format cannot hold"
    names = "robots: 'SENA', 'Sancho', 'Picasso', 'SimRobot'"
    cases: list[tuple[tuple[str, ...], str | None, str]] = [
        (("param", "set", "x", "a\x00b", "--all"), None, nul.format("parameter 'x'")),
        (("param", "set", "x\x00", "v", "--all"), None, nul.format("parameter name")),
        (("param", "set", " ", "v", "--all"), None, "error: parameter name is empty"),
        (
            ("settings", "set", "HAD_GPS", "0", "-", "--all"),
            "[gps]\x00",
            nul.format("settings HAD_GPS:0"),
        ),
        (
            ("settings", "set-key", "HAD_GPS", "0", "k", "\x00", "--all"),
            None,
            nul.format("key 'k'"),
        ),
        (("robot", "add", "R\x00"), None, nul.format("robot name")),
        (("robot", "add", ""), None, "error: robot name is empty"),
        (
            ("robot", "add", "a:b"),
            None,
            "error: robot name 'a:b' contains ':', which separates the parts of table names",
        ),
        (
            ("robot", "rename", "SENA", "SENA:2"),
            None,
            "error: robot name 'SENA:2' contains ':', which separates the parts of table names",
        ),
        (
            ("robot", "copy", "SENA", ":x"),
            None,
            "error: robot name ':x' contains ':', which separates the parts of table names",
        ),
        (
            ("settings", "set", "HAD:GPS", "0", "-", "--all"),
            "[gps]",
            "error: module name 'HAD:GPS' contains ':', which separates table name parts",
        ),
        (
            ("param", "set", "x", "1", "-r", "Picasso", "-r", "Nobody"),
            None,
            f"error: unknown robot 'Nobody'; {names}",
        ),
        (("param", "unset", "x", "-r", "Z*"), None, "error: no robot matches 'Z*'"),
        (
            ("settings", "remove", "HAD_GPS", "0", "-r", "S*", "-r", "Q?"),
            None,
            "error: no robot matches 'Q?'",
        ),
        (
            ("param", "set", "x", "1"),
            None,
            "error: name the robots to edit with --robot NAME (globs allowed) or --all",
        ),
        (
            ("settings", "set-key", "HAD_GPS", "0", "k", "v"),
            None,
            "error: name the robots to edit with --robot NAME (globs allowed) or --all",
        ),
        (
            ("robot", "remove"),
            None,
            "error: name the robots to remove (globs allowed) or pass --all",
        ),
        (("robot", "remove", "SENA", "Nobody"), None, f"error: unknown robot 'Nobody'; {names}"),
        (
            ("robot", "rename", "SENA", "Sancho"),
            None,
            "error: robot 'Sancho' is already in the store",
        ),
        (("robot", "rename", "SENA", "SENA"), None, "error: robot 'SENA' is already in the store"),
        (
            ("robot", "copy", "SENA", "Picasso"),
            None,
            "error: robot 'Picasso' is already in the store",
        ),
        (("robot", "add", "SimRobot"), None, "error: robot 'SimRobot' is already in the store"),
        (("robot", "rename", "Nobody", "X"), None, f"error: unknown robot 'Nobody'; {names}"),
        (("robot", "copy", "Nobody", "X"), None, f"error: unknown robot 'Nobody'; {names}"),
        (("select", "Nobody"), None, f"error: unknown robot 'Nobody'; {names}"),
    ]
    for args, stdin, message in cases:
        assert one_error(invoke("--db", sample, *args, input=stdin)) == message, args
    with rpdstore.open_store(sample) as store:
        with pytest.raises(EditError):
            store.set_param("x", "\x00", all_robots=True)
        with pytest.raises(NotFoundError):
            store.rename_robot("Nobody", "X")
        with pytest.raises(ConflictError):
            store.copy_robot("SENA", "Sancho")
    assert content(sample, tmp_path) == before


def test_text_a_cp1252_robot_cannot_encode_is_refused(store_url: str, tmp_path: Path) -> None:
    cli(store_url, "import", LATIN1)
    before = content(store_url, tmp_path)
    assert one_error(
        invoke("--db", store_url, "settings", "set", "HAD_X", "0", "-", "--all", input="Ω = 1\n")
    ) == (
        "error: robot 'José': settings HAD_X:0 cannot be written in the robot's encoding (cp1252)"
    )
    assert one_error(invoke("--db", store_url, "param", "set", "x", "Ω", "-r", "Se*")) == (
        "error: robot 'Señor Bot': parameter 'x' cannot be written in the robot's encoding (cp1252)"
    )
    assert content(store_url, tmp_path) == before
    # What cp1252 has is fine, and is written in cp1252.
    cli(store_url, "param", "set", "price", "5 €", "-r", "José")
    assert robot(store_url, "José").params[-1] == GlobalParam("price", "5 €")
    (jose, _senor) = exported(store_url, tmp_path / "out.db").robots
    assert (jose.encoding, jose.params[-1]) == ("cp1252", GlobalParam("price", "5 €"))


def test_edits_refuse_the_name_of_a_verbatim_table(store_url: str, tmp_path: Path) -> None:
    # A file whose RPD_list lacks B and C keeps their tables verbatim; a robot B or C
    # made later must not write a table of the same name (an export would write it twice).
    f = rpd_file(
        tmp_path / "f.db",
        ["A"],
        params={"A": [("k", "v")]},
        settings={"A": {("HAD_GPS", "0"): "[gps]\n"}},
        extra=[
            LegacyTable("B:global_params", ("param", "value"), (("x", "1"),)),
            LegacyTable("C:HAD_GPS:0", ("config",), (("[c]",),)),
        ],
    )
    cli(store_url, "import", f)
    cli(store_url, "robot", "add", "B")
    before = content(store_url, tmp_path)
    taken = (
        "error: robot {!r} would write table {!r}, "
        "which the store keeps verbatim from an earlier file"
    )
    assert one_error(invoke("--db", store_url, "param", "set", "k", "1", "-r", "B")) == (
        taken.format("B", "B:global_params")
    )
    assert one_error(invoke("--db", store_url, "robot", "copy", "A", "C")) == (
        taken.format("C", "C:HAD_GPS:0")
    )
    assert one_error(invoke("--db", store_url, "robot", "rename", "A", "C")) == (
        taken.format("C", "C:HAD_GPS:0")
    )
    assert content(store_url, tmp_path) == before
    # Names no verbatim table holds are fine, and the store still exports.
    cli(store_url, "settings", "set", "HAD_GPS", "0", "-", "-r", "B", input="[b]\n")
    cli(store_url, "robot", "rename", "A", "D")
    out = tmp_path / "out.db"
    cli(store_url, "export", out)
    for name in ("B:global_params", "B:HAD_GPS:0", "C:HAD_GPS:0", "D:global_params", "D:HAD_GPS:0"):
        assert out.read_bytes().count(f'<table name="{name}">'.encode()) == 1, name


def test_usage_errors_and_table_name_clashes_of_edits(sample: str, tmp_path: Path) -> None:
    before = content(sample, tmp_path)
    line = one_error(invoke("--db", sample, "settings", "set", "HAD_GPS", "0", "-r", "SENA"), 2)
    assert line == "error: give the text with --file FILE or '-' (standard input)"
    # A copy whose own tables would take a name the store already has.
    log = LegacyTable("Picasso:log", ("when",), (("today",),))
    cli(sample, "import", rpd_file(tmp_path / "log.db", ["Picasso"], extra=[log]), "--replace")
    taken = LegacyTable("P2:log", ("when",), (("other",),))
    cli(sample, "import", rpd_file(tmp_path / "taken.db", ["X"], extra=[taken]))
    before = content(sample, tmp_path)
    line = one_error(invoke("--db", sample, "robot", "copy", "Picasso", "P2"))
    assert line == "error: the store already has a table named 'P2:log'"
    assert content(sample, tmp_path) == before
