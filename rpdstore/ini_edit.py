"""Editing one key of a settings text, so that MRPT reads exactly the edit.

:func:`set_ini_value` changes a key on the line MRPT reads it from, or adds it at
the end of its section, keeping every other line as written.  A settings text can
hold what SimpleIni reads in surprising ways (``rpdstore.ini`` lists them): a NUL
that hides the rest of the text, a ``[`` line without ``]``, a ``[`` alone that
takes the next line as its name, a backslash that joins a line added after it.
Rather than guess for each, every edit is read back as MRPT reads it: when the key
does not then read as the new value, or any other key reads differently, the edit
is refused with an :class:`EditError` that says to edit the whole text instead.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from rpdstore import ini
from rpdstore.errors import EditError, SectionNeededError

__all__ = ["set_ini_value"]

# Only what SimpleIni skips or trims: spaces and tabs before a header or around a
# value, C's isspace() before a "//" comment; lines end at LF, CR or CR LF only
# (not at the form feeds, \x1c-\x1e or U+2028 that str.splitlines and \s take).
_SECTION = re.compile(r"^[ \t]*\[([^\]]*)\]")
_TAIL = re.compile(r"([ \t\n\v\f\r]+//.*|[ \t]*)$", re.S)
_LINE_END = re.compile(r"(\r\n|\r|\n)")


def _lines(text: str) -> list[str]:
    """``text`` cut after each line end MRPT knows, ends kept (``"".join`` gives it back)."""
    parts = _LINE_END.split(text)  # line, end, line, end, ..., line
    out = [parts[i] + parts[i + 1] for i in range(0, len(parts) - 1, 2)]
    if parts[-1]:
        out.append(parts[-1])
    return out


def _replace_value(line: str, value: str) -> str:
    """``line`` (``key = old  // note``) with the value replaced: the key, the spacing
    around the value, a trailing ``//`` comment and the line ending all kept."""
    before, _sep, rest = line.partition("=")
    body = rest.rstrip("\r\n")
    ending = rest[len(body) :]
    lead = body[: len(body) - len(body.lstrip(" \t"))]
    tail = _TAIL.search(body, len(lead))
    assert tail is not None  # the pattern matches the empty end
    return f"{before}={lead}{value}{tail.group(0)}{ending}"


def set_ini_value(
    text: str, section: str | None, key: str, value: str, *, table: str | None = None
) -> str:
    """``text`` with ``key`` set to ``value`` (``section`` as for ``edit.set_key``).

    ``table``: the settings table the text is, named in errors.

    An existing key is changed on the line MRPT reads it from (``rpdstore.ini``:
    of a repeated key, the last), so the edit is what the module then sees.
    A key, section or value that would write more than one line is refused, and
    so is an edit MRPT would not read back as asked (see the module doc).
    """
    for what, part in (("key", key), ("section", section or ""), (f"value of {key!r}", value)):
        if "\n" in part or "\r" in part:
            raise EditError(f"the {what} spans lines")
    if "=" in key or not key.strip(" \t"):
        raise EditError(f"key {key!r} is empty or has '='")
    if section is not None and "]" in section:
        raise EditError(f"section {section!r} contains ']'")
    if "\0" in value:
        raise EditError(f"the value of {key!r} holds a NUL character")
    where = f"settings {table}" if table else "the settings text"
    if "\0" in text:
        # MRPT reads nothing after the NUL, which only a binary legacy file carries.
        raise EditError(
            f"{where} holds a NUL character (MRPT reads nothing after it); "
            "edit the whole text with 'settings set'"
        )
    before = ini.entries(text)
    want = ini.fold(key.strip(" \t"))
    in_section = None if section is None else ini.fold(section.strip(" \t"))
    # ini.lookup's rule, on the entries read once for the read-back check too.
    hits = [
        e
        for e in before
        if ini.fold(e.key) == want and (in_section is None or ini.fold(e.section) == in_section)
    ]
    if hits:
        edited = _change_line(text, hits[0].line, key, value)
        slot = (ini.fold(hits[0].section), ini.fold(hits[0].key))
    else:
        edited = _add_line(text, section, key, value, table)
        slot = (ini.fold((section or "").strip(" \t")), ini.fold(key.strip(" \t")))
    _check_read_back(before, edited, slot, key, value, where)
    return edited


def _change_line(text: str, line: int, key: str, value: str) -> str:
    parts = _LINE_END.split(text)  # line, end, line, end, ..., line
    i = 2 * (line - 1)
    if parts[i].endswith("\\") and i + 1 < len(parts):
        raise EditError(
            f"the value of {key!r} continues on the next line (a trailing backslash); "
            "edit the whole text with 'settings set'"
        )
    parts[i] = _replace_value(parts[i], value)
    return "".join(parts)


def _add_line(text: str, section: str | None, key: str, value: str, table: str | None) -> str:
    newline = "\r\n" if "\r\n" in text else "\n"
    lines = _lines(text)
    if section is None:
        sections = _sections(lines)
        if sections:
            raise SectionNeededError(table, key, sections)
    want_section = None if section is None else ini.fold(section.strip())
    current = ""
    end_of_section: int | None = 0 if not want_section else None
    for i, line in enumerate(lines):
        m = _SECTION.match(line)
        if m:
            current = ini.fold(m.group(1).strip())
            if want_section and current == want_section and end_of_section is None:
                end_of_section = i + 1  # the section exists: add the key in it, even if empty
            continue
        if want_section is not None and current != want_section:
            continue
        if want_section is not None or current == "":
            end_of_section = i + 1
    new_line = f"{key} = {value}{newline}"
    if end_of_section is None:  # no such section: add it at the end
        if lines and not lines[-1].endswith(("\n", "\r")):
            lines[-1] += newline
        lines += [f"[{section}]{newline}", new_line]
    else:
        if end_of_section and not lines[end_of_section - 1].endswith(("\n", "\r")):
            lines[end_of_section - 1] += newline
        lines.insert(end_of_section, new_line)
    return "".join(lines)


def _check_read_back(
    before: list[ini.Entry],
    edited: str,
    slot: tuple[str, str],
    key: str,
    value: str,
    where: str,
) -> None:
    """Refuse an edit after which MRPT would not read ``key`` as ``value``, or would
    read any other key differently."""
    # What MRPT reads of the value on its own line (a " // note" in it is a comment).
    wanted = ini.entries(f"k={value}")
    expected = wanted[0].value if wanted else ""

    def others(entries: list[ini.Entry]) -> list[tuple[str, str, str, str]]:
        return [
            (e.section, e.key, ini.fold(e.section), e.value)
            for e in entries
            if (ini.fold(e.section), ini.fold(e.key)) != slot
        ]

    after = ini.entries(edited)
    mine = [e.value for e in after if (ini.fold(e.section), ini.fold(e.key)) == slot]
    if mine == [expected] and others(after) == others(before):
        return
    raise EditError(
        f"{where}: setting {key!r} there would not read back as written (a '[' line "
        "without ']', a backslash at the end of the text or a line it joins); "
        "edit the whole text with 'settings set'"
    )


def _sections(lines: Sequence[str]) -> list[str]:
    """The ``[section]`` names of the text, as first spelled (names compare folded)."""
    found: dict[str, str] = {}
    for line in lines:
        m = _SECTION.match(line)
        if m:
            name = m.group(1).strip()
            if name:  # "[]" is the section of no section: nothing to choose
                found.setdefault(ini.fold(name), name)
    return list(found.values())
