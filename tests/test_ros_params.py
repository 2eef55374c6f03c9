"""ROS 2 parameter files from settings entries: names, types, and rcl's rules for any text."""

from __future__ import annotations

import math

import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from roskit import param_file_problems

from rpdstore import ini
from rpdstore.ros_params import Entry, parameter_file, ros_name


def entries(config: str) -> list[Entry]:
    return [Entry(e.section, e.key, e.value, e.number) for e in ini.entries(config)]


def test_names_become_tokens_and_keep_their_spelling() -> None:
    assert ros_name("COM port") == "COM_port"
    assert ros_name("3d") == "_3d"
    assert ros_name("") == "_"
    assert ros_name("ok_name") == "ok_name"
    text = parameter_file("R", "HAD X", "0", entries("[a-b]\nk.1 = 1\n[a b]\nk = 2\n"))
    data = yaml.safe_load(text)
    (node,) = data
    assert node == "HAD_X_0"
    params = data[node]["ros__parameters"]
    assert sorted(params) == sorted(k for k in params if k.startswith("a_b__"))
    assert len(params) == 2  # a-b and a b: told apart by a hash
    assert '# RPD: "a-b"' in text and '# RPD: "k.1"' in text
    assert param_file_problems(text) == []


def test_values_are_typed_as_rcl_reads_them() -> None:
    config = (
        "int = 42\nneg = -7\nlead = 007\ndouble = 0.5\nexp = 1e-5\nbig = 99999999999999999999\n"
        "t = TRUE\nf = false\nyes = yes\ny = y\nhex = 0x10\nlist = 1 2 3\nempty =\n"
        'quote = say "hi" \\ ok\nnull = ~\n'
    )
    text = parameter_file("R", "M", "0", entries(config))
    assert param_file_problems(text) == []
    got = yaml.safe_load(text)["M_0"]["ros__parameters"]
    assert got == {
        "int": 42,
        "neg": -7,
        "lead": 7,
        "double": 0.5,
        "exp": 1e-05,
        "big": 1e20,
        "t": True,
        "f": False,
        "yes": "yes",
        "y": "y",
        "hex": "0x10",
        "list": "1 2 3",
        "empty": "",
        "quote": 'say "hi" \\ ok',
        "null": "~",
    }
    assert '"yes": "yes"' in text and '"y": "y"' in text  # keys YAML would read as bools


def test_an_empty_table_is_a_node_without_parameters() -> None:
    text = parameter_file("R", "M", "0", [])
    assert yaml.safe_load(text) == {"M_0": {"ros__parameters": {}}}
    assert param_file_problems(text) == []


_TEXT = st.text(st.characters(codec="utf-8"), max_size=12)


@settings(max_examples=200, deadline=None)
@given(
    # settings_entry holds a key once per section, both compared as SimpleIni does
    st.lists(
        st.tuples(_TEXT, _TEXT, _TEXT),
        max_size=8,
        unique_by=lambda r: (ini.fold(r[0]), ini.fold(r[1])),
    ),
    _TEXT,
    _TEXT,
)
def test_any_settings_make_a_file_rcl_reads(
    rows: list[tuple[str, str, str]], module: str, robot: str
) -> None:
    found = [Entry(s, k, v, ini.number(v.strip())) for s, k, v in rows]
    text = parameter_file(robot, module, "0", found)
    assert param_file_problems(text) == []
    params = yaml.safe_load(text)[ros_name(f"{module}_0")]["ros__parameters"]
    leaves = []
    for value in params.values():
        leaves += list(value.values()) if isinstance(value, dict) else [value]
    assert all(isinstance(v, str | int | float | bool) for v in leaves)
    assert not any(isinstance(v, float) and not math.isfinite(v) for v in leaves)


def test_a_key_and_a_section_of_one_name_are_two_parameters() -> None:
    """``top = 1`` and ``[top]`` (or ``on`` and ``[on]``): two names, neither lost."""
    for name in ("top", "on"):
        text = parameter_file("R", "HAD_A", "0", entries(f"{name} = 1\n[{name}]\nx = 2\n"))
        assert param_file_problems(text) == []
        params = yaml.safe_load(text)["HAD_A_0"]["ros__parameters"]
        assert sorted(params.values(), key=str) == [1, {"x": 2}]
        assert all(k.startswith(f"{name}__") for k in params)


def test_only_tables_whose_node_names_clash_get_other_file_names() -> None:
    """HAD_A + B_1 and HAD_A_B + 1 (and HAD-G + 0 and HAD_G + 0) are told apart by a hash in
    their node's name and their file's; every other table keeps MODULE_ALIAS.yaml."""
    from rpdstore.db.ros_rows import RosRobot
    from rpdstore.ros_export import robot_files

    tables = [("HAD_A", "B_1"), ("HAD_A_B", "1"), ("HAD_GPS", "0"), ("HAD-G", "0"), ("HAD_G", "0")]
    robot = RosRobot("R", settings=[(m, a, entries("k = 1\n")) for m, a in tables])
    _top, params, _problem = robot_files(robot, "R")
    assert "HAD_GPS_0.yaml" in params and len(params) == 5
    nodes = [next(iter(yaml.safe_load(text))) for text in params.values()]
    assert len(set(nodes)) == 5 and "HAD_GPS_0" in nodes
    clashing = sorted(name for name in params if name != "HAD_GPS_0.yaml")
    assert all("~" in name for name in clashing), clashing
