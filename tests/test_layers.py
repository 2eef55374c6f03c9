"""``rpdstore.layers``: a robot's profiles and own values merged, explained and factored.

One small case per merge rule of the module docstring, the one-line explanations
``rpdstore layers explain`` prints, and hypothesis properties: whatever the
inherited layers and whatever robot is wanted, the robot's own layer that
:func:`factor` finds merges back to exactly that robot (``same_rpd``), and a
robot that is just its profiles has an empty own layer.
"""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from rpdstore.errors import EditError
from rpdstore.layers import (
    KeySetting,
    Layer,
    explain_key,
    explain_param,
    factor,
    merge,
    merge_params,
    merge_tables,
    robot_layer_name,
    same_rpd,
    set_key,
)
from rpdstore.model import GlobalParam, ModuleSettings, Robot

P = GlobalParam
GPS = "// GPS of a PatrolBot\n[gps]\nCOM_port = COM3\nbaud_rate = 9600\n"


def _model() -> Layer:
    return Layer(
        "model/PatrolBot",
        (P("model", "PatrolBot"), P("max_speed", "1.0"), P("shape_2D", "[1 2; 3 4]")),
        (ModuleSettings("HAD_GPS", "0", GPS),),
    )


def _table(layers: list[Layer], module: str = "HAD_GPS", alias: str = "0") -> str:
    return next(s.config for s in merge_tables(layers) if (s.module, s.alias) == (module, alias))


# -- parameters ------------------------------------------------------------------------


def test_a_parameter_replaces_the_inherited_one_in_place_whatever_its_case() -> None:
    own = Layer("robot Scout2", (P("MAX_SPEED", "0.5"),))
    assert merge_params([_model(), own]) == (
        P("model", "PatrolBot"),
        P("MAX_SPEED", "0.5"),
        P("shape_2D", "[1 2; 3 4]"),
    )


def test_a_parameter_the_profiles_lack_is_appended() -> None:
    own = Layer("robot Scout2", (P("site", "lab-3"),))
    assert merge_params([_model(), own])[-1] == P("site", "lab-3")
    assert len(merge_params([_model(), own])) == 4


def test_unset_params_drops_every_inherited_one_of_the_name_before_the_layer_sets_its_own() -> None:
    base = Layer("model/X", (P("a", "1"), P("b", "2"), P("A", "3")))
    assert merge_params([base, Layer("r", unset_params=("a",))]) == (P("b", "2"),)
    # Unset then set in one layer: the name is new again, so it goes to the end.
    assert merge_params([base, Layer("r", (P("a", "9"),), unset_params=("A",))]) == (
        P("b", "2"),
        P("a", "9"),
    )


def test_a_single_layer_is_its_own_list_duplicates_and_order_included() -> None:
    params = (P("b", "1"), P("a", "2"), P("B", "3"))
    assert merge_params([Layer("r", params)]) == params


def test_each_inherited_parameter_is_replaced_once() -> None:
    # A layer's second "a" has no inherited one left to replace: it is a duplicate.
    got = merge_params([Layer("p", (P("a", "1"),)), Layer("r", (P("a", "2"), P("a", "3")))])
    assert got == (P("a", "2"), P("a", "3"))


# -- settings tables -------------------------------------------------------------------


def test_keys_of_the_same_and_more_specific_layers_apply_in_order() -> None:
    model = Layer(
        "model/PatrolBot",
        tables=(ModuleSettings("HAD_GPS", "0", GPS),),
        keys=(KeySetting("HAD_GPS", "0", "gps", "COM_port", "COM4"),),
    )
    site = Layer("site/lab-3", keys=(KeySetting("HAD_GPS", "0", "gps", "COM_port", "COM5"),))
    robot = Layer("robot Scout2", keys=(KeySetting("HAD_GPS", "0", "GPS", "baud_rate", "4800"),))
    assert _table([model]) == GPS.replace("COM3", "COM4")
    assert _table([model, site]) == GPS.replace("COM3", "COM5")
    assert _table([model, site, robot]) == GPS.replace("COM3", "COM5").replace("9600", "4800")


def test_a_whole_table_shadows_the_keys_of_less_specific_layers() -> None:
    site = Layer("site/lab-3", keys=(KeySetting("HAD_GPS", "0", "gps", "COM_port", "COM5"),))
    own_text = "[gps]\nbaud_rate = 1\n"
    robot = Layer("robot Scout2", tables=(ModuleSettings("HAD_GPS", "0", own_text),))
    assert _table([_model(), site, robot]) == own_text
    # ...but not those of a more specific one.
    over = Layer("robot Scout2", keys=(KeySetting("HAD_GPS", "0", "gps", "COM_port", "COM7"),))
    assert _table([_model(), robot, over]) == "[gps]\nbaud_rate = 1\nCOM_port = COM7\n"


def test_key_settings_alone_make_no_table() -> None:
    # As settings set-key: a key changes the robots that have the table, and a robot
    # without a GPS does not get a GPS table holding one port (nor a GPS device).
    keys = (KeySetting("HAD_IR", "1", "ir", "max_range", "2.5"),)
    assert merge_tables([Layer("site/x", keys=keys)]) == ()
    whole = Layer("model/M", tables=(ModuleSettings("HAD_IR", "1", "[ir]\nmax_range = 1"),))
    assert _table([whole, Layer("site/x", keys=keys)], "HAD_IR", "1") == "[ir]\nmax_range = 2.5"


def test_unset_tables_drops_an_inherited_table_and_a_later_layer_may_give_it_again() -> None:
    gone = Layer("robot Scout2", unset_tables=(("HAD_GPS", "0"),))
    assert merge_tables([_model(), gone]) == ()
    back = Layer("robot Scout2", tables=(ModuleSettings("HAD_GPS", "0", "x = 1"),))
    assert merge_tables([_model(), gone, back]) == (ModuleSettings("HAD_GPS", "0", "x = 1"),)


def test_a_key_mrpt_would_not_read_back_names_the_layer() -> None:
    text = "[gps]\nCOM_port = COM3\\\nbaud_rate = 9600\n"  # a continued line
    model = Layer("model/Odd", tables=(ModuleSettings("HAD_GPS", "0", text),))
    site = Layer("site/lab-3", keys=(KeySetting("HAD_GPS", "0", "gps", "COM_port", "COM5"),))
    with pytest.raises(EditError, match=r"^site/lab-3: "):
        merge_tables([model, site])


def test_merge_names_the_robot_and_keeps_its_encoding() -> None:
    got = merge("Scout2", [_model()], "cp1252")
    assert (got.name, got.encoding, got.params) == ("Scout2", "cp1252", _model().params)


def test_same_rpd_compares_tables_by_name_as_exports_write_them() -> None:
    a, b = ModuleSettings("A", "0", "x"), ModuleSettings("B", "0", "y")
    assert same_rpd(Robot("r", (), (a, b)), Robot("r", (), (b, a)))
    assert not same_rpd(
        Robot("r", (P("a", "1"), P("b", "2"))), Robot("r", (P("b", "2"), P("a", "1")))
    )
    assert not same_rpd(Robot("r"), Robot("r", encoding="latin-1"))


# -- explaining ------------------------------------------------------------------------


def _three() -> list[Layer]:
    site = Layer("site/lab-3", keys=(KeySetting("HAD_GPS", "0", "gps", "COM_port", "COM5"),))
    robot = Layer(
        "robot Scout2",
        (P("MAX_SPEED", "0.5"),),
        keys=(KeySetting("HAD_GPS", "0", "gps", "baud_rate", "4800"),),
    )
    return [_model(), site, robot]


def test_explain_a_key_a_robot_sets_over_its_model_table() -> None:
    e = explain_key(_three(), "HAD_GPS", "0", "baud_rate")
    assert e.value == "4800"
    assert e.line() == "robot Scout2: 4800  (overrides model/PatrolBot: 9600, line 4 of HAD_GPS:0)"


def test_explain_a_key_a_site_sets_and_a_section() -> None:
    e = explain_key(_three(), "HAD_GPS", "0", "com_port", section="GPS")
    assert e.what == "HAD_GPS:0 [GPS] com_port"
    assert e.line() == "site/lab-3: COM5  (overrides model/PatrolBot: COM3, line 3 of HAD_GPS:0)"


def test_explain_a_line_of_a_whole_table() -> None:
    e = explain_key([_model()], "HAD_GPS", "0", "baud_rate")
    assert e.line() == "model/PatrolBot: 9600  (line 4 of HAD_GPS:0)"


def test_explain_a_key_a_whole_table_shadows() -> None:
    layers = _three()
    own = Layer("robot Scout2", tables=(ModuleSettings("HAD_GPS", "0", "[gps]\nCOM_port = C9\n"),))
    e = explain_key([*layers[:2], own], "HAD_GPS", "0", "COM_port")
    assert e.line() == (
        "robot Scout2: C9  (line 2 of HAD_GPS:0)  (overrides site/lab-3: COM5, shadowed by a "
        "whole table above; model/PatrolBot: COM3, line 3 of HAD_GPS:0)"
    )


def test_explain_a_parameter() -> None:
    assert explain_param(_three(), "max_speed").line() == (
        "robot Scout2: 0.5  (overrides model/PatrolBot: 1.0)"
    )
    assert explain_param(_three(), "model").line() == "model/PatrolBot: PatrolBot"


def test_explain_what_is_removed_or_never_set() -> None:
    gone = Layer("robot Scout2", unset_params=("MAX_speed",), unset_tables=(("HAD_GPS", "0"),))
    assert explain_param([_model(), gone], "max_speed").line() == (
        "param max_speed: not set  (robot Scout2: removed)"
    )
    assert explain_key([_model(), gone], "HAD_GPS", "0", "baud_rate").line() == (
        "HAD_GPS:0 baud_rate: not set  (robot Scout2: removed)"
    )
    assert explain_param(_three(), "nothing").line() == "param nothing: not set"


# -- factoring -------------------------------------------------------------------------


def test_factor_keeps_only_what_differs() -> None:
    want = Robot(
        "Scout2",
        (P("model", "PatrolBot"), P("max_speed", "0.5"), P("shape_2D", "[1 2; 3 4]"), P("x", "1")),
        (ModuleSettings("HAD_GPS", "0", GPS.replace("9600", "4800")),),
    )
    own = factor(want, [_model()])
    assert own == Layer(
        robot_layer_name("Scout2"),
        (P("max_speed", "0.5"), P("x", "1")),
        keys=(KeySetting("HAD_GPS", "0", "gps", "baud_rate", "4800"),),
    )


def test_factor_of_a_robot_that_keeps_inherited_duplicates_is_empty() -> None:
    # Found by the property below: the second "a" was listed as the robot's own.
    base = [Layer("profile/0", (P("a", "1"), P("a", "1")))]
    assert factor(merge("Scout2", base), base).empty


def test_factor_a_reordered_list_or_a_changed_comment_whole() -> None:
    want = Robot(
        "Scout2",
        (P("max_speed", "1.0"), P("model", "PatrolBot")),
        (ModuleSettings("HAD_GPS", "0", GPS.replace("of a", "for a")),),
    )
    own = factor(want, [_model()])
    assert own.params == want.params
    assert set(own.unset_params) == {"model", "max_speed", "shape_2d"}
    assert own.tables == want.settings and not own.keys
    assert same_rpd(merge("Scout2", [_model(), own]), want)


# -- properties ------------------------------------------------------------------------

NAMES = st.sampled_from(["model", "Model", "MAX_SPEED", "max_speed", "site", "Ärger", "ärger"])
VALUES = st.sampled_from(["", "1", "PatrolBot", "0.5", " spaced ", "a=b", "x // y"])
PARAMS = st.lists(st.builds(GlobalParam, NAMES, VALUES), max_size=6).map(tuple)
LINES = st.sampled_from(
    [
        "[gps]",
        "[GPS]",
        "[ sonar ]",
        "[]",
        "; a comment",
        "# another",
        "// SICK LMS-200",
        "COM_port = COM3",
        "com_port=COM4",
        "baud_rate = 9600 // bps",
        "Baud_Rate = 4800",
        "  pose_x = 0.1",
        "pose_x = ",
        "",
        "no equals sign",
        "cont = 1\\",
        "[open",
    ]
)
ENDS = st.sampled_from(["\n", "\r\n", "\r"])


@st.composite
def texts(draw: st.DrawFn) -> str:
    lines = draw(st.lists(LINES, max_size=8))
    end = draw(ENDS) if draw(st.booleans()) else None  # one ending, or a mix
    out = "".join(line + (end or draw(ENDS)) for line in lines)
    return out if draw(st.booleans()) else out.rstrip("\r\n")


SLOTS = st.sampled_from([("HAD_GPS", "0"), ("HAD_GPS", "1"), ("HAD_SONAR", "0")])


@st.composite
def tables(draw: st.DrawFn) -> tuple[ModuleSettings, ...]:
    slots = draw(st.lists(SLOTS, max_size=3, unique=True))
    return tuple(ModuleSettings(m, a, draw(texts())) for m, a in slots)


KEYS = st.builds(
    KeySetting,
    SLOTS.map(lambda s: s[0]),
    SLOTS.map(lambda s: s[1]),
    st.sampled_from([None, "gps", "GPS", "sonar", "new"]),
    st.sampled_from(["COM_port", "baud_rate", "pose_x", "extra"]),
    st.sampled_from(["COM5", "1", "", "x"]),
)


@st.composite
def layers(draw: st.DrawFn, name: str) -> Layer:
    return Layer(
        name,
        draw(PARAMS),
        draw(tables()),
        tuple(draw(st.lists(KEYS, max_size=3))),
        tuple(draw(st.lists(NAMES, max_size=2))),
        tuple(draw(st.lists(SLOTS, max_size=1))),
    )


@st.composite
def inherited(draw: st.DrawFn) -> list[Layer]:
    n = draw(st.integers(0, 3))
    out = [draw(layers(f"profile/{i}")) for i in range(n)]
    try:
        merge("x", out)
    except EditError:
        assume(False)  # profiles no robot could inherit
    return out


ROBOTS = st.builds(Robot, st.just("Scout2"), PARAMS, tables(), st.sampled_from(["utf-8", "cp1252"]))
PROPERTY = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(inherited(), ROBOTS)
def test_factor_merges_back_to_any_wanted_robot(base: list[Layer], want: Robot) -> None:
    own = factor(want, base)
    assert own.name == "robot Scout2"
    assert same_rpd(merge(want.name, [*base, own], want.encoding), want)


@PROPERTY
@given(inherited(), st.data())
def test_factor_merges_back_to_a_robot_near_its_profiles(
    base: list[Layer], data: st.DataObject
) -> None:
    """The wanted robot is what it inherits with a few keys and parameters changed: the
    case key settings are for."""
    near = merge("Scout2", base)
    settings_ = list(near.settings)
    for k in data.draw(st.lists(KEYS, max_size=3)):
        for i, s in enumerate(settings_):
            if (s.module, s.alias) == (k.module, k.alias):
                with contextlib.suppress(EditError):
                    settings_[i] = s._replace(config=set_key(s.config, k))
    params = near.params + data.draw(PARAMS)
    want = Robot("Scout2", params, tuple(settings_))
    own = factor(want, base)
    assert same_rpd(merge("Scout2", [*base, own]), want)


@PROPERTY
@given(inherited())
def test_a_robot_that_is_just_its_profiles_has_an_empty_own_layer(base: list[Layer]) -> None:
    want = merge("Scout2", base)
    own = factor(want, base)
    assert own.empty, own
