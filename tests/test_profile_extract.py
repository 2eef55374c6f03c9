"""``rpdstore.profile_extract``: a fleet factored into profiles, no robot changed.

On every genuine legacy vector (written by MRPT) and on copies of their robots,
extracting by each parameter they hold leaves every robot the same RPD and the
exported legacy bytes the same; on the generated fleet of copied descriptors
(``benchmarks/layered_fleet.py``, 20,000 robots) extracting by model, then by
site, moves nearly everything into the profiles.  Then the rules: the share,
the names, an existing profile, a robot a profile's key cannot apply to.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from layered_fleet import SITES, layered_fleet, layered_fleet_xml

from rpdstore.errors import EditError, UsageError
from rpdstore.importers.csimpledb.binary import Format
from rpdstore.importers.csimpledb.files import encode, read_fleet, read_legacy
from rpdstore.importers.csimpledb.mapping import document_to_fleet, fleet_to_document
from rpdstore.ini import fold
from rpdstore.layers import KeySetting, Layer, merge, same_rpd, set_key
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, Robot
from rpdstore.profile_extract import Extraction, Layered, extract, profile_name

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
P = GlobalParam


def _genuine() -> list[str]:
    """The vectors MRPT itself wrote (saveAsXML, CArchive) and read back."""
    manifest = json.loads((LEGACY / "MANIFEST.json").read_text())
    return [
        v["file"]
        for v in manifest["vectors"]
        if v["loads"] and v["kind"].startswith(("saveAsXML", "CArchive"))
    ]


GENUINE = _genuine()


def _layered(fleet: Fleet) -> list[Layered]:
    return [Layered.flat(r) for r in fleet.robots]


def _effective(robots: Sequence[Layered], profiles: Mapping[str, Layer]) -> tuple[Robot, ...]:
    """Each robot as its layers merge (``layers.merge`` itself, nothing cached)."""
    return tuple(
        merge(r.robot.name, [*(profiles[p] for p in r.profiles), r.own], r.robot.encoding)
        for r in robots
    )


def _run(
    robots: list[Layered], profiles: dict[str, Layer], by: str, min_share: float = 0.8
) -> tuple[list[Layered], dict[str, Layer], Extraction]:
    """One extraction applied: the robots and profiles after it, every robot checked."""
    e = extract(robots, profiles, by, min_share)
    after = [e.robots.get(r.robot.name, r) for r in robots]
    assert all(a.robot is b.robot for a, b in zip(after, robots, strict=True))
    merged = {**profiles, **e.profiles}
    for r, got in zip(after, _effective(after, merged), strict=True):
        assert same_rpd(got, r.robot), r.robot.name
    for name, r in e.robots.items():
        assert r.profiles[-1] in e.profiles and r.own.name == f"robot {name}"
    return after, merged, e


def _exported(fleet: Fleet, robots: tuple[Robot, ...], fmt: Format) -> bytes:
    return encode(fleet_to_document(Fleet(robots, fleet.selected, fleet.opaque)), fmt)


def _param_names(fleet: Fleet) -> list[str]:
    return list(dict.fromkeys(fold(p.name) for r in fleet.robots for p in r.params))


def _copied(fleet: Fleet) -> Fleet:
    """The fleet with each robot copied once (``NAME-2``): what a fleet of descriptors
    copied robot to robot looks like, each group of the vector now of two or more."""
    copies = tuple(Robot(f"{r.name}-2", r.params, r.settings, r.encoding) for r in fleet.robots)
    return Fleet(fleet.robots + copies, fleet.selected, fleet.opaque)


# -- genuine vectors -------------------------------------------------------------------


@pytest.mark.parametrize("name", GENUINE)
@pytest.mark.parametrize("copied", [False, True], ids=["as-is", "copied"])
def test_extract_by_each_parameter_of_a_genuine_vector_changes_no_byte(
    name: str, copied: bool
) -> None:
    legacy = read_legacy(LEGACY / name)
    fleet = document_to_fleet(legacy.document)
    if copied:
        fleet = _copied(fleet)
    fmt = legacy.source.format
    before = _exported(fleet, fleet.robots, fmt)
    made = 0
    for by in _param_names(fleet):
        if not by.strip() or not by.isprintable():  # special_chars has such names
            with pytest.raises(UsageError, match="a parameter name to extract by"):
                extract(_layered(fleet), {}, by)
            continue
        for share in (0.8, 0.5):
            robots, profiles, e = _run(_layered(fleet), {}, by, share)
            made += len(e.profiles)
            assert _exported(fleet, _effective(robots, profiles), fmt) == before, (by, share)
    if copied and _param_names(fleet):
        assert made  # every value is held by a robot and its copy at least


def test_fleet_200_by_shape_layers_the_robots_that_share_one() -> None:
    fleet = document_to_fleet(read_legacy(LEGACY / "fleet_200.db").document)
    _robots, _profiles, e = _run(_layered(fleet), {}, "shape_2d")
    assert len(e.profiles) > 10
    for report in e.reports:
        assert report.params == 1 and report.params_after == report.params_before - report.robots
    # One robot's shape is its own: that group is skipped and named.
    assert all("one robot only" in s for s in e.skipped)
    assert len(e.robots) == len(fleet.robots) - len(e.skipped)


def test_a_value_that_cannot_name_a_profile_is_skipped_with_why() -> None:
    # special_chars holds an empty shape_2D: no profile "shape_2D/".
    fleet = _copied(document_to_fleet(read_legacy(LEGACY / "special_chars.db").document))
    _robots, _profiles, e = _run(_layered(fleet), {}, "shape_2D")
    assert not e.profiles
    assert any("is empty: it cannot name a profile" in s for s in e.skipped)


# -- the generated fleet ---------------------------------------------------------------


def _totals(robots: Sequence[Layered]) -> tuple[int, int, int]:
    return (
        sum(len(r.own.params) for r in robots),
        sum(len(r.own.tables) for r in robots),
        sum(len(r.own.keys) for r in robots),
    )


def test_a_generated_fleet_by_model_then_by_site_moves_nearly_everything_to_profiles() -> None:
    n = 20_000
    fleet = layered_fleet(n)
    before = _exported(fleet, fleet.robots, "xml")
    robots = _layered(fleet)
    params0, tables0, keys0 = _totals(robots)
    assert (params0, keys0) == (5 * n, 0) and tables0 > 8 * n

    robots, profiles, by_model = _run(robots, {}, "model")
    assert sorted(by_model.profiles) == [
        "model/PatrolBot",
        "model/Pioneer3",
        "model/Rhino",
        "model/SENA",
    ]
    params1, tables1, keys1 = _totals(robots)
    # model and shape_2D go; the site's COM_port becomes a key over the model's HAD_GPS.
    assert params1 == 3 * n
    assert tables1 < 0.02 * n and keys1 < n

    robots, profiles, by_site = _run(robots, profiles, "site")
    assert sorted(by_site.profiles) == sorted(f"site/{s}" for s in SITES)
    params2, tables2, keys2 = _totals(robots)
    assert params2 == n  # max_speed only
    assert tables2 == tables1  # the robot-only tables stay the robot's
    assert keys2 < 0.05 * n  # the drift (3 % of the robots, 1 or 2 keys), no site's port:
    assert not any(k.value.startswith(("COM", "/dev/")) for r in robots for k in r.own.keys)
    for r in robots:
        assert len(r.profiles) == 2 and r.profiles[0].startswith("model/")
    for report in by_site.reports:
        assert report.keys == 1 and report.params == 2  # COM_port; site and map_file
    assert _exported(fleet, _effective(robots, profiles), "xml") == before


def test_the_generated_fleet_is_what_its_legacy_file_imports_as(tmp_path: Path) -> None:
    path = tmp_path / "layered.db"
    path.write_bytes(layered_fleet_xml(200, seed=3))
    assert read_fleet(path)[1] == layered_fleet(200, seed=3)
    assert layered_fleet(200, seed=3) != layered_fleet(200, seed=4)


def test_second_run_layers_over_the_first() -> None:
    fleet = layered_fleet(300, seed=7)
    robots, profiles, first = _run(_layered(fleet), {}, "model")
    robots2, profiles2, second = _run(robots, profiles, "site")
    for r in robots2:
        model, site = r.robot.params[0].value, r.robot.params[2].value
        assert r.profiles == (f"model/{model}", f"site/{site}")
    # What the site profiles hold came from the robots' own layers, not their models.
    for report in second.reports:
        assert report.keys_after < report.keys_before
        assert report.params_after == report.params_before - 2 * report.robots
    assert set(profiles2) == set(first.profiles) | set(second.profiles)


# -- the share -------------------------------------------------------------------------


def _fleet(values: Sequence[str], *, texts: Sequence[str] | None = None) -> list[Layered]:
    """Robots R0.. of model M, ``values[i]`` their ``speed``, ``texts[i]`` their HAD_IR."""
    out = []
    for i, v in enumerate(values):
        settings = () if texts is None else (ModuleSettings("HAD_IR", "0", texts[i]),)
        out.append(Layered.flat(Robot(f"R{i}", (P("model", "M"), P("speed", v)), settings)))
    return out


@pytest.mark.parametrize("bad", [0, -0.5, 1.0001, 2, math.nan])
def test_min_share_must_be_above_0_and_at_most_1(bad: float) -> None:
    with pytest.raises(UsageError, match="--min-share must be above 0 and at most 1"):
        extract(_fleet(["1", "1"]), {}, "model", bad)


def test_a_share_of_exactly_min_share_is_enough() -> None:
    # 0.7 * 10 is 7.000000000000001 in floating point: 7 robots of 10 still make it.
    robots = _fleet(["1"] * 7 + ["2", "3", "4"])
    e = extract(robots, {}, "model", 0.7)
    assert e.profiles["model/M"].params == (P("model", "M"), P("speed", "1"))
    e = extract(robots, {}, "model", 0.71)
    assert e.profiles["model/M"].params == (P("model", "M"),)


def test_min_share_1_takes_what_every_robot_holds() -> None:
    texts = ["[ir]\nmax_range = 2\n"] * 3 + ["[ir]\nmax_range = 3\n"]
    robots = _fleet(["1", "1", "1", "1"], texts=texts)
    e = extract(robots, {}, "model", 1.0)
    assert e.profiles["model/M"].params == (P("model", "M"), P("speed", "1"))
    assert e.profiles["model/M"].tables == (ModuleSettings("HAD_IR", "0", texts[0]),)
    # The odd robot sets its key over the profile's text.
    assert e.robots["R3"].own.keys == (KeySetting("HAD_IR", "0", "ir", "max_range", "3"),)
    strict = extract(robots, {}, "model", 1.0, keyed=False)
    assert strict.profiles["model/M"].tables == ()


def test_a_low_share_takes_one_value_per_name_the_most_held() -> None:
    # At 0.3 both speeds reach the share; the profile holds the more common one only.
    robots = _fleet(["1", "2", "2", "1", "2"])
    e = extract(robots, {}, "model", 0.3)
    assert e.profiles["model/M"].params == (P("model", "M"), P("speed", "2"))
    _run(robots, {}, "model", 0.3)  # and every robot is unchanged


# -- names and errors ------------------------------------------------------------------


def test_profile_name() -> None:
    assert profile_name("model", "PatrolBot") == "model/PatrolBot"
    assert profile_name("site", "Müller lab 3") == "site/Müller lab 3"
    assert profile_name("site", "x" * 200) == "site/" + "x" * 200


@pytest.mark.parametrize(
    ("value", "why"),
    [
        ("", "is empty"),
        ("  ", "is empty"),
        ("a\nb", "control character"),
        ("a\rb", "control character"),
        ("a\tb", "control character"),
        ("a\x00b", "control character"),
        ("a\x85b", "control character"),
        ("x" * 201, "201 characters long, over 200"),
    ],
)
def test_a_value_that_cannot_name_a_profile(value: str, why: str) -> None:
    with pytest.raises(UsageError, match=why):
        profile_name("model", value)


@pytest.mark.parametrize("by", ["", " ", "mo\ndel", "x" * 201])
def test_a_parameter_name_that_cannot_start_a_profile_name(by: str) -> None:
    with pytest.raises(UsageError, match="a parameter name to extract by is 1 to 200"):
        extract(_fleet(["1", "1"]), {}, by)
    with pytest.raises(UsageError, match="a parameter name to extract by is 1 to 200"):
        profile_name(by, "PatrolBot")


def test_a_new_profile_that_exists_already_is_an_error() -> None:
    with pytest.raises(UsageError, match="profile 'model/M' already exists"):
        extract(_fleet(["1", "1"]), {"model/M": Layer("model/M")}, "model")


def test_a_robot_inheriting_an_unknown_profile_is_an_error() -> None:
    lost = Layered(Robot("R9", (P("model", "M"),)), ("model/Gone",), Layer("robot R9"))
    with pytest.raises(UsageError, match="profiles that do not exist: model/Gone"):
        extract([*_fleet(["1", "1"]), lost], {}, "model")


def test_groups_of_one_and_robots_without_the_parameter_are_left_alone() -> None:
    robots = [
        *_fleet(["1", "1"]),
        Layered.flat(Robot("Solo", (P("MODEL", "Other"),))),
        Layered.flat(Robot("Bare", (P("speed", "1"),))),
    ]
    e = extract(robots, {}, "Model")  # getParam: the name with ASCII case folded
    assert set(e.profiles) == {"Model/M"} and set(e.robots) == {"R0", "R1"}
    assert e.skipped == (
        "1 robot(s) have no parameter 'Model': left as they are",
        "Model/Other: one robot only (Solo)",
    )
    [report] = e.reports
    assert (report.robots, report.params_before, report.params_after) == (2, 4, 0)


def test_a_robot_a_profile_key_cannot_apply_to_keeps_its_layers() -> None:
    plain = "[gps]\nCOM_port = COM3\n"
    odd = "[gps]\nCOM_port = COM3\\\nbaud = 1\n"  # a continued line: no key edit there
    profiles = {
        "model/A": Layer("model/A", tables=(ModuleSettings("HAD_GPS", "0", plain),)),
        "model/B": Layer("model/B", tables=(ModuleSettings("HAD_GPS", "0", odd),)),
    }
    port = KeySetting("HAD_GPS", "0", "gps", "COM_port", "COM5")
    robots = []
    for name, model, text in (("R1", "A", plain), ("R2", "A", plain), ("R3", "B", odd)):
        settings = (ModuleSettings("HAD_GPS", "0", text.replace("COM3", "COM5", 1)),)
        want = Robot(name, (P("site", "lab"),), settings)
        own = (
            Layer(f"robot {name}", want.params, keys=(port,))
            if model == "A"
            else Layer(f"robot {name}", want.params, settings, unset_tables=(("HAD_GPS", "0"),))
        )
        robots.append(Layered(want, (f"model/{model}",), own))
    assert all(
        same_rpd(got, r.robot) for got, r in zip(_effective(robots, profiles), robots, strict=True)
    )
    e = extract(robots, profiles, "site", 0.6)
    assert e.profiles["site/lab"].keys == (port,)
    assert set(e.robots) == {"R1", "R2"}
    assert any(s.startswith("R3: not layered over site/lab: ") for s in e.skipped)
    _run(robots, profiles, "site", 0.6)


# -- any fleet -------------------------------------------------------------------------

#: Settings texts as copied descriptors hold them, quirks included: CRLF, a comment,
#: a repeated key, a case variant, a continued line, keys before any section.
TEXTS = (
    "// GPS\n[gps]\nCOM_port = COM3\nbaud_rate = 9600 // bps\n",
    "; sonar\r\n[sonar]\r\nmax_range = 5\r\nMax_Range = 6\r\n[SONAR]\r\nbeam = 0.3",
    "x = 1\n[ir]\nmax_range = 2.5\\\n3\n",
    "[a]\n[b]\nk = v\n",
)
SLOTS = (("HAD_GPS", "0"), ("HAD_SONAR", "1"), ("HAD_IR", "0"), ("HAD_X", "0"))
EDITS = st.tuples(
    st.sampled_from([None, "gps", "SONAR", "ir", "b", "new"]),
    st.sampled_from(["COM_port", "max_range", "beam", "k", "z"]),
    st.sampled_from(["COM5", "7", "", "w"]),
)


@st.composite
def copied_robot(draw: st.DrawFn, i: int) -> Robot:
    """A copy of one of two models' descriptors, with a few values of its own."""
    model = draw(st.sampled_from(["A", "B"]))
    params = [P("model", model)]
    if draw(st.booleans()):
        params.append(P("site", draw(st.sampled_from(["lab", "hall"]))))
    params += draw(
        st.lists(
            st.builds(P, st.sampled_from(["speed", "Speed", "MODEL", "x"]), st.sampled_from("12")),
            max_size=3,
        )
    )
    if draw(st.booleans()):
        params.reverse()
    settings_ = []
    for n, (module, alias) in enumerate(SLOTS):
        if draw(st.integers(0, 4)) == 0:
            continue  # a table this copy lacks
        text = TEXTS[(n + (model == "B")) % len(TEXTS)]
        for section, key, value in draw(st.lists(EDITS, max_size=2)):
            with contextlib.suppress(EditError):
                text = set_key(text, KeySetting(module, alias, section, key, value))
        if draw(st.integers(0, 9)) == 0:
            text = draw(st.sampled_from(TEXTS))  # replaced whole
        settings_.append(ModuleSettings(module, alias, text))
    return Robot(f"R{i}", tuple(params), tuple(settings_), "utf-8")


@st.composite
def copied_fleets(draw: st.DrawFn) -> list[Robot]:
    return [draw(copied_robot(i)) for i in range(draw(st.integers(2, 9)))]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(copied_fleets(), st.sampled_from([0.3, 0.5, 0.8, 1.0]), st.booleans())
def test_extract_by_model_then_site_never_changes_a_robot(
    fleet: list[Robot], share: float, keyed: bool
) -> None:
    robots = [Layered.flat(r) for r in fleet]
    profiles: dict[str, Layer] = {}
    for by in ("model", "site"):
        e = extract(robots, profiles, by, share, keyed=keyed)  # AssertionError: a bug
        robots = [e.robots.get(r.robot.name, r) for r in robots]
        profiles = {**profiles, **e.profiles}
        for layer in e.profiles.values():
            event(f"by {by}: a profile holds " + ("keys" if layer.keys else "no keys"))
            event(f"by {by}: a profile holds " + ("tables" if layer.tables else "no tables"))
        for r, got in zip(robots, _effective(robots, profiles), strict=True):
            assert same_rpd(got, r.robot), r.robot.name
