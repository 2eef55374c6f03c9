"""What the ROS export tests check files with: ROS's own parsers, or their rules.

* :func:`check_urdf`: Debian's ``/usr/bin/check_urdf`` (urdfdom, the parser
  ``robot_state_publisher`` links), package ``liburdfdom-tools``.  Without it the
  calling test skips, unless ``$RPDSTORE_TEST_URDF=1`` (CI sets it): then a
  missing ``check_urdf`` fails.
* :func:`param_file_problems`: a ROS 2 parameter file read as
  ``rcl_yaml_param_parser`` reads it: node names at the top, each holding
  ``ros__parameters``, nested mappings as namespaces, leaves scalars or
  homogeneous lists, names ``[A-Za-z_][A-Za-z0-9_]*``; and every plain scalar
  typed by rcl's rules (its bool words, then ``strtol`` base 0, then
  ``strtod``, else a string), which must agree with what PyYAML read.
* :func:`matrix`: a pose as a 4x4 transform (MRPT's R = Rz(yaw) Ry(pitch) Rx(roll)).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml

from rpdstore.pose import Pose3D

CHECK_URDF = "check_urdf"
#: libyaml's loader where PyYAML has it (the same rules, faster), else PyYAML's own.
_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NODE = re.compile(r"/?(?:[A-Za-z_][A-Za-z0-9_]*/)*[A-Za-z_][A-Za-z0-9_]*|/\*\*")
# rcl_yaml_param_parser/src/parse.c: the plain scalars it reads as bools.
_RCL_TRUE = {"Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_RCL_FALSE = {"N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_STRTOL0 = re.compile(r"\s*[-+]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
_STRTOD = re.compile(
    r"\s*[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?|inf(?:inity)?|nan)", re.I
)


def check_urdf_path() -> str:
    """The check_urdf to run; skips (or fails under $RPDSTORE_TEST_URDF=1) without one."""
    found = shutil.which(CHECK_URDF)
    if found is None:
        if os.environ.get("RPDSTORE_TEST_URDF") == "1":
            raise RuntimeError("$RPDSTORE_TEST_URDF=1 but there is no check_urdf on PATH")
        pytest.skip("no check_urdf (apt-get install liburdfdom-tools)")
    return found


def check_urdf(tool: str, path: Path) -> str:
    """urdfdom's verdict on ``path``: its output; an AssertionError if it refuses it."""
    run = subprocess.run([tool, str(path)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "Successfully Parsed XML" in run.stdout, (
        f"check_urdf refused {path}: {run.stdout}{run.stderr}"
    )
    return run.stdout


def _rcl_scalar(node: yaml.ScalarNode) -> object:
    """The value rcl gives a scalar node (parse.c ``get_value``)."""
    text = node.value
    if node.style in ("'", '"'):
        return text
    if text in _RCL_TRUE:
        return True
    if text in _RCL_FALSE:
        return False
    if _STRTOL0.fullmatch(text):
        return int(text, 0) if not re.fullmatch(r"\s*[-+]?0[0-7]+", text) else int(text, 8)
    if text in (".nan", ".NaN", ".NAN"):
        return math.nan
    if text in (".inf", ".Inf", ".INF", "-.inf", "-.Inf", "-.INF"):
        return -math.inf if text.startswith("-") else math.inf
    if _STRTOD.fullmatch(text):
        return float(text)
    return text


def _same(rcl: object, py: object) -> bool:
    if type(rcl) is not type(py):
        return False
    if isinstance(rcl, float) and isinstance(py, float):
        return rcl == py or (math.isnan(rcl) and math.isnan(py))
    return rcl == py


def _leaves(node: yaml.Node, value: object, where: str, out: list[str]) -> None:
    """Check ``node`` (and ``value``, what PyYAML made of it) as rcl would read it."""
    if isinstance(node, yaml.MappingNode):
        assert isinstance(value, dict)
        keys = [k.value for k, _ in node.value]
        if not keys:
            out.append(f"{where}: an empty namespace")
        if len(set(keys)) != len(keys) or list(value) != keys:
            out.append(f"{where}: repeated names, or names YAML reads as no string")
            return
        for (key, child), name in zip(node.value, keys, strict=True):
            if not isinstance(key, yaml.ScalarNode) or not _TOKEN.fullmatch(name):
                out.append(f"{where}: name {name!r} is not a token")
                continue
            _leaves(child, value[name], f"{where}.{name}", out)
        return
    if isinstance(node, yaml.SequenceNode):
        items = node.value
        if not items or not all(isinstance(i, yaml.ScalarNode) for i in items):
            out.append(f"{where}: a list must hold scalars")
            return
        kinds = {type(_rcl_scalar(i)) for i in items}
        if len(kinds) != 1:
            out.append(f"{where}: a list of mixed types {sorted(k.__name__ for k in kinds)}")
        return
    assert isinstance(node, yaml.ScalarNode)
    rcl = _rcl_scalar(node)
    if not _same(rcl, value):
        out.append(f"{where}: rcl reads {rcl!r}, PyYAML {value!r}")


def param_file_problems(text: str) -> list[str]:
    """Why ``rcl_yaml_param_parser`` would refuse or misread ``text`` (module doc)."""
    data: Any = yaml.load(text, Loader=_LOADER)
    if not isinstance(data, dict) or not data:
        return ["the top level is not a mapping of node names"]
    root = yaml.compose(text, Loader=_LOADER)
    assert isinstance(root, yaml.MappingNode)
    out: list[str] = []
    for key, value in root.value:
        node = key.value
        if not isinstance(key, yaml.ScalarNode) or not _NODE.fullmatch(node):
            out.append(f"node name {node!r} is not a ROS node name")
            continue
        if not isinstance(value, yaml.MappingNode) or [k.value for k, _ in value.value] != [
            "ros__parameters"
        ]:
            out.append(f"{node}: holds no ros__parameters (or more than it)")
            continue
        params = value.value[0][1]
        if not isinstance(params, yaml.MappingNode):
            out.append(f"{node}: ros__parameters is not a mapping")
        elif params.value:
            _leaves(params, data[node]["ros__parameters"], node, out)
    return out


def matrix(p: Pose3D) -> list[list[float]]:
    """``p`` as a 4x4 homogeneous transform."""
    cy, sy = math.cos(math.radians(p.yaw)), math.sin(math.radians(p.yaw))
    cp, sp = math.cos(math.radians(p.pitch)), math.sin(math.radians(p.pitch))
    cr, sr = math.cos(math.radians(p.roll)), math.sin(math.radians(p.roll))
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, p.x],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, p.y],
        [-sp, cp * sr, cp * cr, p.z],
        [0.0, 0.0, 0.0, 1.0],
    ]


def transform_gap(a: Any, b: Any) -> tuple[float, float]:
    """(metres, radians) between two 4x4 transforms: translation distance, and the
    rotation's Frobenius distance over sqrt(2) (the angle between them, when small)."""
    metres = math.dist([float(a[i][3]) for i in range(3)], [float(b[i][3]) for i in range(3)])
    frob = math.sqrt(
        sum((float(a[i][j]) - float(b[i][j])) ** 2 for i in range(3) for j in range(3))
    )
    return metres, frob / math.sqrt(2)
