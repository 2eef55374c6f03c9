"""Conflicts that merge instead of overwrite (issue 14, part 5), over HTTP on both backends.

A save is guarded by the table its form was drawn from, not by the whole robot;
a save that meets another one to the same table is merged key by key (settings)
or name by name (parameters) against the text the form was drawn from, and only
what both changed is asked.  Forms are read back from the pages as a browser
would submit them (``FormReader``), so a test saves exactly what the page offers.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Iterator
from html.parser import HTMLParser

import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st

from rpdstore import ini
from rpdstore.db.timeline import Expect
from rpdstore.errors import StaleError
from rpdstore.ini_edit import set_ini_value
from rpdstore.merge_fields import drop_key, merge_lines, merge_params, merge_settings
from rpdstore.server import asgi
from rpdstore.store import Store, open_store

BASE = "http://127.0.0.1:8642"
TOKEN = "m" * 43
GPS = "[gps]\nCOM_port = COM2\nbaud_rate = 4800 // NMEA"  # Guide's HAD_GPS:0 as imported


class FormReader(HTMLParser):
    """The fields a browser would submit from the form of id ``form_id``."""

    def __init__(self, form_id: str) -> None:
        super().__init__(convert_charrefs=True)
        self.form_id, self.inside, self.fields = form_id, False, {}  # type: ignore[var-annotated]
        self.textarea: str | None = None
        self.select: str | None = None
        self.found = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "form":
            self.inside = a.get("id") == self.form_id
            self.found |= self.inside
        if not self.inside or ("name" not in a and tag != "option"):
            return
        if tag == "input":
            if a.get("type") not in ("radio", "checkbox", "submit") or "checked" in a:
                self.fields[a["name"]] = a.get("value", "")
        elif tag == "textarea":
            self.textarea = a["name"]
            self.fields[a["name"]] = ""
        elif tag == "select":
            self.select = a["name"]
        elif tag == "option" and self.select and "selected" in a:
            self.fields[self.select] = a.get("value", "")

    def handle_data(self, data: str) -> None:
        if self.textarea is not None:
            self.fields[self.textarea] += data
        elif self.select is not None and self.fields.get(self.select) == "":
            self.fields[self.select] = data

    def handle_endtag(self, tag: str) -> None:
        if tag == "textarea" and self.textarea is not None:
            # HTML drops the one line break right after <textarea>.
            self.fields[self.textarea] = self.fields[self.textarea].removeprefix("\n")
            self.textarea = None
        elif tag == "select":
            self.select = None
        elif tag == "form":
            self.inside = False


def form_of(html: str, form_id: str) -> dict[str, str]:
    reader = FormReader(form_id)
    reader.feed(html)
    assert reader.found, f"no form {form_id!r} on the page"
    return dict(reader.fields)


def field_named(html: str, form_id: str, key: str) -> str:
    """The typed field (``f<line>``) of ``key`` in a settings form."""
    body = html.split(f'id="{form_id}"', 1)[1].split("</form>", 1)[0]
    m = re.search(rf'<label for="[^"]*-(f\d+)">{re.escape(key)}</label>', body)
    assert m, f"no field {key!r}"
    return m.group(1)


@pytest.fixture
def web(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        assert client.post("/login", data={"token": TOKEN}, follow_redirects=False).is_redirect
        yield client


def gps_form(web: TestClient, **keys: str) -> dict[str, str]:
    """Guide's HAD_GPS:0 form as the page offers it, with typed fields set."""
    html = web.get("/robots/Guide").text
    data = form_of(html, "settings-HAD_GPS-0")
    for key, value in keys.items():
        data[field_named(html, "settings-HAD_GPS-0", key)] = value
    return {**data, "action": "save"}


def params_form(web: TestClient, **values: str) -> dict[str, str]:
    data = form_of(web.get("/robots/Guide").text, "params-form")
    names = {data[k]: k[4:] for k in data if k.startswith("name") and data[k]}
    for name, value in values.items():
        data[f"value{names[name]}"] = value
    return {**data, "action": "save"}


def gps(store: Store) -> str:
    return store.settings_for_module("HAD_GPS", "0", "Guide")


# -- a conflict is per table ----------------------------------------------------------------


def test_a_save_to_another_settings_table_meanwhile_is_no_conflict(
    store: Store, web: TestClient
) -> None:
    mine = gps_form(web, baud_rate="9600")
    store.set_key("HAD_SONAR", "1", "max_range", "5.0", robots=["Guide"], actor="Bob")
    saved = web.post("/robots/Guide/settings", data=mine, follow_redirects=False)
    assert saved.status_code == 303 and "HAD_GPS%3A0+saved" in saved.headers["location"]
    assert gps(store) == GPS.replace("4800", "9600")
    assert "max_range = 5.0" in store.settings_for_module("HAD_SONAR", "1", "Guide")


def test_parameters_and_settings_do_not_conflict(store: Store, web: TestClient) -> None:
    mine = gps_form(web, COM_port="COM9")
    store.set_param("max_speed", "0.8", robots=["Guide"], actor="Bob")
    assert web.post("/robots/Guide/settings", data=mine, follow_redirects=False).is_redirect
    params = params_form(web, model="PatrolBot-3")
    store.set_key("HAD_GPS", "0", "baud_rate", "19200", robots=["Guide"], actor="Bob")
    assert web.post("/robots/Guide/params", data=params, follow_redirects=False).is_redirect
    assert store.get_param("model", "Guide") == "PatrolBot-3"
    assert store.get_param("max_speed", "Guide") == "0.8"  # Bob's, kept by the params save
    assert gps(store) == "[gps]\nCOM_port = COM9\nbaud_rate = 19200 // NMEA"


def test_the_per_table_guard_is_atomic(store_url: str) -> None:
    """Two writers based on one revision at the same moment: on one table exactly one
    wins; on two tables of the robot both do (the guard runs in the write's lock)."""
    with open_store(store_url) as first:
        from importlib.resources import files
        from pathlib import Path

        first.import_file(Path(str(files("rpdstore.data").joinpath("devices.db"))))
        seen = first.robot_revision("Guide")

    def race(tables: tuple[str, str], value: str) -> list[str]:
        outcomes: list[str] = []
        barrier = threading.Barrier(2)

        def write(alias: str) -> None:
            with open_store(store_url) as s:
                s.robots()
                barrier.wait()
                ex = Expect(parts={"Guide": (seen, [("settings", "HAD_SONAR", alias)])})
                try:
                    s.set_key("HAD_SONAR", alias, "max_range", value, robots=["Guide"], expect=ex)
                    outcomes.append("ok")
                except StaleError:
                    outcomes.append("stale")

        threads = [threading.Thread(target=write, args=(a,)) for a in tables]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        return sorted(outcomes)

    assert race(("0", "1"), "4") == ["ok", "ok"]
    seen += 2
    assert race(("0", "0"), "5") == ["ok", "stale"]


def test_a_third_writer_to_the_table_is_still_caught(store: Store, web: TestClient) -> None:
    mine = gps_form(web, COM_port="COM7")
    store.set_key("HAD_SONAR", "0", "max_range", "4.0", robots=["Guide"], actor="Bob")
    store.set_key("HAD_GPS", "0", "COM_port", "COM8", robots=["Guide"], actor="Carol")
    first = web.post("/robots/Guide/settings", data=mine)
    assert first.status_code == 409 and "COM8" in gps(store)
    # The merged form is based on Carol's save; Dave saves the table once more.
    merged = form_of(first.text, "settings-HAD_GPS-0")
    store.set_key("HAD_GPS", "0", "COM_port", "COM1", robots=["Guide"], actor="Dave")
    again = web.post("/robots/Guide/settings", data={**merged, "pick0": "mine", "action": "save"})
    assert again.status_code == 409 and gps(store) == GPS.replace("COM2", "COM1")
    assert "COM1" in again.text and "COM7" in again.text


# -- a real conflict merges ------------------------------------------------------------------


def test_disjoint_keys_merge_into_a_form_to_confirm(store: Store, web: TestClient) -> None:
    mine = gps_form(web, COM_port="COM7")
    store.set_key("HAD_GPS", "0", "baud_rate", "9600", robots=["Guide"], actor="Bob")
    page = web.post("/robots/Guide/settings", data=mine)
    assert page.status_code == 409 and gps(store) == GPS.replace("4800", "9600")  # not saved yet
    banner = page.text.split('id="conflict"', 1)[1].split("</div>", 1)[0]
    assert "by Bob" in banner and "your change was merged with theirs" in banner
    assert "kept their change to <code>[gps] baud_rate</code>" in banner
    assert "your change to <code>[gps] COM_port</code> merged in" in banner
    assert 'id="merge"' not in page.text and "changed by both" not in banner
    merged = form_of(page.text, "settings-HAD_GPS-0")
    assert merged["shown"] == merged["config"] == "[gps]\nCOM_port = COM7\nbaud_rate = 9600 // NMEA"
    assert int(merged["rev"]) == store.robot_revision("Guide")
    saved = web.post("/robots/Guide/settings", data={**merged, "action": "save"})
    assert saved.status_code == 200 and "HAD_GPS:0 saved" in saved.text
    assert gps(store) == "[gps]\nCOM_port = COM7\nbaud_rate = 9600 // NMEA"


def test_a_true_conflict_asks_only_the_field_both_changed(store: Store, web: TestClient) -> None:
    mine = gps_form(web, COM_port="COM7", baud_rate="38400")
    store.set_key("HAD_GPS", "0", "baud_rate", "19200", robots=["Guide"], actor="Bob")
    page = web.post("/robots/Guide/settings", data=mine)
    assert page.status_code == 409 and gps(store) == GPS.replace("4800", "19200")
    rows = re.findall(r'<tr id="choice-(\d+)" data-field="([^"]+)"', page.text)
    assert rows == [("0", "[gps] baud_rate")]  # COM_port merged by itself: not asked
    row = page.text.split('id="choice-0"', 1)[1].split("</tr>", 1)[0]
    was = re.findall(r'<td class="was">([^<]+)', row)
    sides = re.findall(r'value="(theirs|mine)" required> <span class="value">([^<]+)', row)
    assert (was, sides) == (["4800"], [("theirs", "19200"), ("mine", "38400")])
    merged = form_of(page.text, "settings-HAD_GPS-0")
    assert "pick0" not in merged  # no choice made for the user
    assert merged["config"] == "[gps]\nCOM_port = COM7\nbaud_rate = 19200 // NMEA"


@pytest.mark.parametrize(("pick", "baud"), [("mine", "38400"), ("theirs", "19200")])
def test_choosing_theirs_or_mine(store: Store, web: TestClient, pick: str, baud: str) -> None:
    mine = gps_form(web, COM_port="COM7", baud_rate="38400")
    store.set_key("HAD_GPS", "0", "baud_rate", "19200", robots=["Guide"], actor="Bob")
    merged = form_of(web.post("/robots/Guide/settings", data=mine).text, "settings-HAD_GPS-0")
    unchosen = web.post("/robots/Guide/settings", data={**merged, "action": "save"})
    assert unchosen.status_code == 400
    assert "choose theirs or yours for [gps] baud_rate" in unchosen.text
    assert 'id="choice-0"' in unchosen.text and gps(store) == GPS.replace("4800", "19200")
    saved = web.post("/robots/Guide/settings", data={**merged, "pick0": pick, "action": "save"})
    assert saved.status_code == 200 and "HAD_GPS:0 saved" in saved.text
    assert gps(store) == f"[gps]\nCOM_port = COM7\nbaud_rate = {baud} // NMEA"


def test_a_second_save_after_a_conflict_does_not_undo_their_change(
    store: Store, web: TestClient
) -> None:
    """The old page kept the typed text under the new revision: Save again, and
    the colleague's edit was gone.  Now the form is the merge, based on theirs."""
    mine = gps_form(web, COM_port="COM7")
    store.set_key("HAD_GPS", "0", "baud_rate", "9600", robots=["Guide"], actor="Bob")
    page = web.post("/robots/Guide/settings", data=mine)
    assert page.status_code == 409
    # The stale form again (a second tab, the back button): caught again, not saved.
    assert web.post("/robots/Guide/settings", data=mine).status_code == 409
    # The page's own form, saved again as it is.
    again = form_of(page.text, "settings-HAD_GPS-0")
    assert web.post("/robots/Guide/settings", data={**again, "action": "save"}).status_code == 200
    assert "baud_rate = 9600" in gps(store) and "COM_port = COM7" in gps(store)
    # Edited further on the merged page (a typed field), then saved: Bob's value stays.
    mine = gps_form(web, COM_port="COM3")
    store.set_key("HAD_GPS", "0", "baud_rate", "57600", robots=["Guide"], actor="Bob")
    page = web.post("/robots/Guide/settings", data=mine)
    html = page.text
    again = form_of(html, "settings-HAD_GPS-0")
    assert "baud_rate = 57600" in again["shown"]
    again[field_named(html, "settings-HAD_GPS-0", "COM_port")] = "COM4"
    assert web.post("/robots/Guide/settings", data={**again, "action": "save"}).is_success
    assert gps(store) == "[gps]\nCOM_port = COM4\nbaud_rate = 57600 // NMEA"


def test_appended_keys_from_two_editors_both_land(store: Store, web: TestClient) -> None:
    base = gps_form(web)
    store.set_settings("HAD_GPS", "0", GPS + "\na = 1\n", robots=["Guide"], actor="Bob")
    page = web.post("/robots/Guide/settings", data={**base, "config": GPS + "\nb = 2\n"})
    assert page.status_code == 409 and "Somebody else saved Guide" in page.text
    merged = form_of(page.text, "settings-HAD_GPS-0")
    assert merged["config"] == GPS + "\na = 1\nb = 2\n"
    assert web.post("/robots/Guide/settings", data={**merged, "action": "save"}).is_success
    assert gps(store) == GPS + "\na = 1\nb = 2\n"


def test_a_comment_both_changed_is_one_choice_on_the_whole_text(
    store: Store, web: TestClient
) -> None:
    laser = store.settings_for_module("HAD_LASER", "0", "Guide")  # "// SICK LMS-200\n[laser]..."
    data = {**form_of(web.get("/robots/Guide").text, "settings-HAD_LASER-0"), "action": "save"}
    theirs = laser.replace("LMS-200", "LMS-291")
    store.set_settings("HAD_LASER", "0", theirs, robots=["Guide"], actor="Bob")
    mine = laser.replace("LMS-200", "LMS-100").replace("COM3", "COM4")
    page = web.post("/robots/Guide/settings", data={**data, "config": mine})
    assert page.status_code == 409
    rows = re.findall(r'<tr id="choice-\d+" data-field="([^"]+)"', page.text)
    assert rows == ["the rest of the text"] and "+// SICK LMS-100" in page.text
    merged = form_of(page.text, "settings-HAD_LASER-0")
    assert merged["config"] == theirs.replace("COM3", "COM4")  # theirs, with my key change
    saved = web.post("/robots/Guide/settings", data={**merged, "pick0": "mine", "action": "save"})
    assert saved.status_code == 200
    assert store.settings_for_module("HAD_LASER", "0", "Guide") == mine


def test_parameters_merge_by_name(store: Store, web: TestClient) -> None:
    mine = params_form(web, model="PatrolBot-2", robot_description="guide, hall B")
    store.replace_params(
        "Guide",
        [(p.name, "PatrolBot-X" if p.name == "model" else p.value)
         for p in store.robot_view("Guide").params] + [("max_speed", "0.7")],
        actor="Bob",
    )  # fmt: skip
    page = web.post("/robots/Guide/params", data=mine)
    assert page.status_code == 409
    assert re.findall(r'<tr id="choice-\d+" data-field="([^"]+)"', page.text) == ["model"]
    assert "kept their change to <code>max_speed</code>" in page.text
    merged = form_of(page.text, "params-form")
    unchosen = web.post("/robots/Guide/params", data={**merged, "action": "save"})
    assert unchosen.status_code == 400 and "choose theirs or yours for model" in unchosen.text
    saved = web.post("/robots/Guide/params", data={**merged, "pick0": "mine", "action": "save"})
    assert saved.status_code == 200 and "parameters saved" in saved.text
    assert store.get_param("model", "Guide") == "PatrolBot-2"
    assert store.get_param("robot_description", "Guide") == "guide, hall B"
    assert store.get_param("max_speed", "Guide") == "0.7"


def test_removing_a_table_someone_changed_shows_their_text(store: Store, web: TestClient) -> None:
    mine = gps_form(web)
    store.set_key("HAD_GPS", "0", "baud_rate", "9600", robots=["Guide"], actor="Bob")
    # An old page's Remove goes to the confirm page, drawn from the table as it is now.
    page = web.post("/robots/Guide/settings", data={**mine, "action": "remove"})
    assert page.status_code == 200 and "9600" in gps(store)  # nothing removed yet
    assert "baud_rate" in page.text and "9600" in page.text


def test_adding_a_sensor_is_guarded_by_the_device_table(store: Store, web: TestClient) -> None:
    html = web.get("/robots/Guide").text
    hidden = {k: v for k, v in form_of(html, "params-form").items() if k in ("csrf", "rev")}
    sensor = {**hidden, "type": "sonar", "x": "0.1", "action": "save"}
    store.set_key("HAD_GPS", "0", "baud_rate", "9600", robots=["Guide"], actor="Bob")
    added = web.post("/robots/Guide/sensors", data=sensor, follow_redirects=False)
    assert added.is_redirect  # another table changed: no conflict
    before = len(store.all_logical_devices("Guide"))
    again = web.post("/robots/Guide/sensors", data={**sensor, "x": "0.2"})
    assert again.status_code == 409 and 'id="conflict"' in again.text  # the device table moved
    assert len(store.all_logical_devices("Guide")) == before


def test_a_damaged_merge_field_is_one_line(store: Store, web: TestClient) -> None:
    data = {**gps_form(web), "merge": '{"expected": "x"}'}
    r = web.post("/robots/Guide/settings", data=data)
    assert r.status_code == 400 and "merge data is damaged: reload the page" in r.text
    # Well-formed JSON, but a conflict of a shape no merge gives (it was an IndexError).
    html = web.get("/robots/Guide").text
    hidden = {k: v for k, v in form_of(html, "params-form").items() if k in ("csrf", "rev")}
    odd = json.dumps({"expected": 1, "current": 2, "theirs": [], "mine": [],
                      "conflicts": [[["a"], "l", ["x"], ["y"], ["z"]]]})  # fmt: skip
    data = {**hidden, "merge": odd, "pick0": "mine", "name0": "model", "value0": "X"}
    r = web.post("/robots/Guide/params", data={**data, "action": "save"})
    assert r.status_code == 400 and "merge data is damaged" in r.text


def test_the_http_client_refuses_a_per_table_guard_rather_than_drop_it(store: Store) -> None:
    from rpdstore.client import RemoteStore
    from rpdstore.errors import UsageError

    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as http:
        remote = RemoteStore(http=http, token=TOKEN)
        ex = Expect(parts={"Guide": (1, [("params",)])})
        with pytest.raises(UsageError, match=r"not Expect\.parts"):
            remote.set_param("max_speed", "1", robots=["Guide"], expect=ex)
    assert store.revision() == 1


# -- the merge itself ------------------------------------------------------------------------


def test_settings_merge_keeps_both_sides_comments_and_line_ends() -> None:
    base = "; ports\r\n[gps]\r\nCOM_port = COM2\r\nbaud_rate = 4800 // NMEA\r\n"
    mine = base.replace("COM2", "COM7")
    theirs = base.replace("; ports", "; ports (checked)").replace("4800", "9600")
    m = merge_settings(base, theirs, mine)
    assert (
        m.value == "; ports (checked)\r\n[gps]\r\nCOM_port = COM7\r\nbaud_rate = 9600 // NMEA\r\n"
    )
    assert (m.theirs, m.mine, m.conflicts) == (["[gps] baud_rate"], ["[gps] COM_port"], [])


def test_settings_merge_of_removed_and_added_keys() -> None:
    base = "[a]\nx = 1\ny = 2\nz = 3\n"
    m = merge_settings(base, base.replace("z = 3", "z = 4"), "[a]\nx = 1\nz = 3\nw = 5\n")
    assert m.value == "[a]\nx = 1\nz = 4\nw = 5\n" and not m.conflicts
    # Removed by me, changed by them: a conflict, and the form keeps theirs.
    m = merge_settings(base, base.replace("y = 2", "y = 9"), base.replace("y = 2\n", ""))
    assert [(c.label, c.base, c.theirs, c.mine) for c in m.conflicts] == [
        ("[a] y", ("2",), ("9",), ())
    ]
    assert m.value == base.replace("y = 2", "y = 9")
    assert drop_key("[a]\nx = 1\n[b]\nx = 2\nx = 3\n", "b", "X") == "[a]\nx = 1\n[b]\n"


def test_an_edit_beyond_keys_that_cannot_merge_is_one_text_conflict() -> None:
    base = "[a]\n; note\nx = 1\n"
    m = merge_settings(base, "[a]\n; their note\nx = 1\n", "[a]\n; my note\nx = 2\n")
    assert m.value == "[a]\n; their note\nx = 2\n"  # theirs, with my key changes
    assert [c.item for c in m.conflicts] == [("text",)]
    assert merge_lines("a\nb\nc\n", "A\nb\nc\n", "a\nb\nC\n") == "A\nb\nC\n"
    assert merge_lines("a\nb\n", "A\nb\n", "a2\nb\n") is None


def test_parameters_merge_name_by_name_in_my_order() -> None:
    base = [("a", "1"), ("b", "2"), ("c", "3")]
    m = merge_params(base, [("a", "1"), ("b", "3"), ("d", "x")], [("b", "2"), ("a", "9")])
    assert m.value == [("b", "3"), ("a", "9"), ("d", "x")]  # their c removal kept
    assert (m.theirs, m.mine, m.conflicts) == (["b", "d", "c"], ["a"], [])
    m = merge_params(base, [("a", "5"), *base[1:]], [("a", "6"), *base[1:]])
    assert [(c.label, c.base, c.theirs, c.mine) for c in m.conflicts] == [
        ("a", ("1",), ("5",), ("6",))
    ]


_names = st.sampled_from(["a", "b", "c", "baud", "port", "rate"])
_values = st.text(alphabet="0123456789xyz", min_size=1, max_size=4)


@st.composite
def _edits(draw: st.DrawFn) -> tuple[str, dict[str, str], dict[str, str]]:
    """A settings text, and the keys each side sets (some shared, some new)."""
    keys = draw(st.lists(_names, unique=True, min_size=1, max_size=5))
    base = "; made\n[s]\n" + "".join(f"{k} = {draw(_values)}\n" for k in keys)
    mine = draw(st.dictionaries(_names, _values, max_size=3))
    theirs = draw(st.dictionaries(_names, _values, max_size=3))
    return base, mine, theirs


@settings(max_examples=150, deadline=None)
@given(_edits())
def test_a_merge_keeps_every_key_change_of_both_sides(
    case: tuple[str, dict[str, str], dict[str, str]],
) -> None:
    base, mine_keys, their_keys = case
    mine, theirs = base, base
    for k, v in mine_keys.items():
        mine = set_ini_value(mine, "s", k, v)
    for k, v in their_keys.items():
        theirs = set_ini_value(theirs, "s", k, v)
    m = merge_settings(base, theirs, mine)
    was = {e.key: e.value for e in ini.entries(base)}
    clash = {
        k
        for k in mine_keys.keys() & their_keys.keys()
        if mine_keys[k] != their_keys[k] and mine_keys[k] != was.get(k) != their_keys[k]
    }
    assert {c.label for c in m.conflicts} == {f"[s] {k}" for k in clash}
    want = {**was, **{k: v for k, v in mine_keys.items() if k not in clash}, **{
        k: v for k, v in their_keys.items() if v != was.get(k)
    }}  # fmt: skip
    assert {e.key: e.value for e in ini.entries(m.value)} == want
    assert m.value.startswith("; made\n[s]\n")  # the comment and layout stay
