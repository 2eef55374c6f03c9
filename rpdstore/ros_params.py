"""A module's settings as a ROS 2 parameter file (``node: {ros__parameters: {...}}``), pure.

One file per settings table ``<robot>:<module>:<alias>``, one node in it, named
:func:`ros_name` of ``<module>_<alias>`` (``HAD_SONAR_1``).  Its parameters are
the table's entries as MRPT reads them (``settings_entry``: the last value of a
repeated key, under its first spelling): the keys before any ``[section]`` at
the top of ``ros__parameters``, every section a nested namespace
(``sonar.COM_port``).

Values are typed as ROS 2's YAML loader (``rcl_yaml_param_parser``) types them:

* a value that is exactly a decimal number (``settings_entry.value_num``):
  an integer if it is written as one and fits in 64 bits, else a double, always
  written with a ``.`` and a signed exponent (``1.0e-05``), which YAML 1.1 and
  1.2 both read as a float;
* ``true`` / ``false`` in any case: a bool;
* anything else: a string, always double-quoted, so ``yes``, ``on``, ``~`` or
  ``0x10`` stay strings (rcl reads an unquoted ``y`` or ``yes`` as a bool).
  Space-separated numbers (``"1 2 3"``) stay strings too: MRPT reads them with
  its own vector parsers, and a ROS node would parse them the same way.

Names: a parameter name token is ``[A-Za-z_][A-Za-z0-9_]*``.  :func:`ros_name`
maps any other character to ``_`` and puts ``_`` before a leading digit
(``COM port`` -> ``COM_port``, ``3d`` -> ``_3d``, an empty name -> ``_``).  Two
names of one namespace that map to one token (``a-b`` and ``a b``, or a key and
a section) each get ``__`` and 8 hex digits of the SHA-256 of the original
name (a section's as written, ``[name]``; a node's ``MODULE:ALIAS``).  Every
name that was changed keeps its original spelling in a comment on its line
(``# RPD: "COM port"``); the file's first lines name the robot, module and
alias.  A name YAML would read as a bool or null (``on``, ``yes``, ``null``) is
written quoted, so it stays a string key.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Iterable, Sequence
from typing import NamedTuple

from rpdstore import ini

__all__ = ["Entry", "parameter_file", "ros_name", "yaml_string"]

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NOT_TOKEN = re.compile(r"[^A-Za-z0-9_]")
_INT = re.compile(r"[-+]?[0-9]+")
_INT64 = 2**63
_DECIMAL = re.compile(r"-?[0-9]+\.[0-9]+")
#: Characters that stand as themselves in a double-quoted scalar: YAML's c-printable
#: less '"' and '\\', the line breaks of YAML 1.1 (U+2028, U+2029) and the BOM.
_PLAIN = re.compile(
    r"[ !#-\[\]-~\xa0-\u2027\u202a-\ud7ff\ue000-\ufefe\uff00-\ufffd\U00010000-\U0010ffff]*"
)


class Entry(NamedTuple):
    """One key of a settings table, as ``settings_entry`` holds it."""

    section: str
    key: str
    value: str
    number: float | None


def ros_name(name: str) -> str:
    """``name`` as a ROS parameter (or node) name token (module doc)."""
    if _TOKEN.fullmatch(name):
        return name
    out = _NOT_TOKEN.sub("_", name) or "_"
    return "_" + out if out[0].isdigit() else out


#: Tokens a YAML reader would not take as a string key (PyYAML: a bool or null).
_SPECIAL_KEYS = frozenset({"y", "n", "yes", "no", "on", "off", "true", "false", "null"})


def _key(token: str) -> str:
    """A token as a mapping key: quoted where YAML would read it as a bool or null."""
    return f'"{token}"' if token.lower() in _SPECIAL_KEYS else token


def _tagged(token: str, name: str) -> str:
    return f"{token}__{hashlib.sha256(name.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"


def _names(originals: Sequence[str]) -> dict[str, str]:
    """Original name -> token, distinct within one namespace (module doc)."""
    return dict(zip(originals, _distinct([(n, n) for n in originals]), strict=True))


def _distinct(originals: Sequence[tuple[str, str]]) -> list[str]:
    """A token for each (name, what it is written as), distinct: a token two of them
    map to gets the hash of what each is written as (a section: ``[name]``)."""
    tokens = [ros_name(name) for name, _written in originals]
    count: dict[str, int] = {}
    for t in tokens:
        count[t] = count.get(t, 0) + 1
    return [
        _tagged(t, written) if count[t] > 1 else t
        for t, (_name, written) in zip(tokens, originals, strict=True)
    ]


def yaml_string(text: str) -> str:
    """``text`` as a YAML double-quoted scalar (escapes for all but printable characters)."""
    if _PLAIN.fullmatch(text):
        return f'"{text}"'
    out = ['"']
    for c in text:
        if c == '"' or c == "\\":
            out.append("\\" + c)
        elif _PLAIN.fullmatch(c):
            out.append(c)
        else:
            o = ord(c)
            out.append(
                f"\\x{o:02x}" if o < 0x100 else f"\\u{o:04x}" if o < 0x10000 else f"\\U{o:08x}"
            )
    out.append('"')
    return "".join(out)


def _double(x: float) -> str:
    text = repr(x)
    mantissa, e, exp = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    if e and exp[0] not in "+-":
        exp = "+" + exp
    return mantissa + (e + exp if e else "")


def typed(value: str, number: float | None) -> str:
    """The YAML text of one value, typed as the module doc says."""
    if number is not None and math.isfinite(number):
        if _INT.fullmatch(value) and -_INT64 <= int(value) < _INT64:
            return str(int(value))
        if _DECIMAL.fullmatch(value):  # "0.35": every reader makes it this very double
            return value
        return _double(number)
    folded = ini.fold(value)
    if folded in ("true", "false"):
        return folded
    return yaml_string(value)


def _comment(original: str, token: str) -> str:
    if original == token:
        return ""
    return f"  # RPD: {yaml_string(original)}"


def node_names(tables: Sequence[tuple[str, str]]) -> list[str]:
    """The node name of each (module, alias) of one robot, distinct (module doc)."""
    return _distinct([(f"{m}_{a}", f"{m}:{a}") for m, a in tables])


def parameter_file(
    robot: str, module: str, alias: str, entries: Iterable[Entry], node: str | None = None
) -> str:
    """The parameter file of one settings table (module doc), as text; ``node``: its
    node's name, :func:`node_names` (default: that of a robot with this table alone)."""
    node = node or ros_name(f"{module}_{alias}")
    top: list[Entry] = []
    sections: dict[str, list[Entry]] = {}
    for e in entries:
        if e.section == "":
            top.append(e)
        else:
            sections.setdefault(e.section, []).append(e)
    # A key and a section of one name are two names, told apart by what is written.
    named = [*((e.key, e.key) for e in top), *((x, f"[{x}]") for x in sections)]
    tokens = _distinct(named)
    names = dict(zip((w for _n, w in named), tokens, strict=True))
    lines = [
        f"# rpdstore: robot {yaml_string(robot)}, module {yaml_string(module)},"
        f" alias {yaml_string(alias)}",
        "# Names changed to ROS parameter names keep their RPD spelling in a comment.",
        f"{_key(node)}:{_comment(f'{module}_{alias}', node)}",
        "  ros__parameters:",
    ]
    if not top and not sections:
        lines[-1] += " {}"
    for e in top:
        token = names[e.key]
        lines.append(f"    {_key(token)}: {typed(e.value, e.number)}{_comment(e.key, token)}")
    for section, keyed in sections.items():
        token = names[f"[{section}]"]
        lines.append(f"    {_key(token)}:{_comment(section, token)}")
        inner = _names([e.key for e in keyed])
        for e in keyed:
            t = inner[e.key]
            lines.append(f"      {_key(t)}: {typed(e.value, e.number)}{_comment(e.key, t)}")
    return "\n".join(lines) + "\n"
