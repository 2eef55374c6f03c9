"""The export benchmark's baselines: plain ``sqlite3``, the standard library only.

Kept apart from ``bench_export.py`` so that a fresh process running one of them
imports nothing of rpdstore (its peak RSS is the baseline's own).
"""

from __future__ import annotations

import gc
import os
import sqlite3
from collections.abc import Iterable, Sequence
from itertools import groupby
from operator import itemgetter
from pathlib import Path
from xml.sax.saxutils import escape

Table = tuple[str, tuple[str, ...], list[tuple[str, ...]]]

_HEAD = '\ufeff<?xml version="1.0" encoding="utf-8"?>\n'


def _esc(s: str) -> str:
    """The five entities MRPT's XMLParser writes (like ``xml.sax.saxutils.escape``)."""
    return (
        s.replace("&", "&amp;")
        .replace("<", "&lt;")
        .replace(">", "&gt;")
        .replace('"', "&quot;")
        .replace("'", "&apos;")
    )


def raw_tables(db: Path) -> list[Table]:
    """The store's legacy tables, read with plain sqlite3 (utf-8 robots only)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        robots = conn.execute("SELECT id, name FROM robot ORDER BY position").fetchall()
        name_of = dict(robots)
        params: dict[int, list[tuple[str, str]]] = {}
        for rid, k, v in conn.execute(
            "SELECT robot_id, name, value FROM global_param ORDER BY robot_id, position"
        ):
            params.setdefault(rid, []).append((k, v))
        tables: list[Table] = [("RPD_list", ("robot_name",), [(n,) for _id, n in robots])]
        selected = conn.execute(
            "SELECT robot.name FROM selection JOIN robot ON robot.id = selection.robot_id"
        ).fetchone()
        if selected is not None:
            tables.append(("selected_RPD", ("selected_robot",), [(selected[0],)]))
        for rid, recs in params.items():
            tables.append((f"{name_of[rid]}:global_params", ("param", "value"), list(recs)))
        for rid, module, alias, config in conn.execute(
            "SELECT robot_id, module, alias, config FROM module_settings"
        ):
            tables.append((f"{name_of[rid]}:{module}:{alias}", ("config",), [(config,)]))
    finally:
        conn.close()
    tables.sort(key=lambda t: t[0])
    return tables


def raw_xml(tables: list[Table]) -> bytes:
    """MRPT's saveAsXML layout, written the obvious way."""
    out = [_HEAD, "<CSimpleDatabase-MRPT-Object>\n"]
    for name, fields, records in tables:
        out.append(f'\t<table name="{_esc(name)}">\n\t\t<fields>\n')
        out += [f"\t\t\t<{f}/>\n" for f in fields]
        out.append("\t\t</fields>\n")
        for rec in records:
            out.append("\t\t<record>\n")
            out += [f"\t\t\t<{f}>{_esc(v)}</{f}>\n" for f, v in zip(fields, rec, strict=True)]
            out.append("\t\t</record>\n")
        out.append("\t</table>\n")
    out.append("</CSimpleDatabase-MRPT-Object>\n")
    return "".join(out).encode()


def raw_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def raw_export(db: Path, out: Path) -> None:
    raw_write(out, raw_xml(raw_tables(db)))


def raw_export_nogc(db: Path, out: Path) -> None:
    """The baseline with the cyclic GC paused, as rpdstore's export pauses it."""
    gc.disable()
    try:
        raw_export(db, out)
    finally:
        gc.enable()


def raw_writer(db: Path, out: Path) -> None:
    """The issue's raw writer: the same rows in table order, written as they come.

    Plain ``sqlite3`` and ``xml.sax.saxutils.escape``, no sorting, nothing held:
    the same bytes as rpdstore's export but for the order of the tables (same
    size within 5 %), the same durability (temp file, fsync, rename).
    """
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    tmp = out.with_name(f".{out.name}.tmp")
    ents = {'"': "&quot;", "'": "&apos;"}
    with open(tmp, "w", encoding="utf-8", newline="\n") as f:

        def table(name: str, fields: tuple[str, ...], records: Iterable[Sequence[str]]) -> None:
            f.write(f'\t<table name="{escape(name, ents)}">\n\t\t<fields>\n')
            f.write("".join(f"\t\t\t<{k}/>\n" for k in fields) + "\t\t</fields>\n")
            for rec in records:
                vals = "".join(
                    f"\t\t\t<{k}>{escape(v, ents)}</{k}>\n"
                    for k, v in zip(fields, rec, strict=True)
                )
                f.write(f"\t\t<record>\n{vals}\t\t</record>\n")
            f.write("\t</table>\n")

        f.write(_HEAD + "<CSimpleDatabase-MRPT-Object>\n")
        name_of = dict(conn.execute("SELECT id, name FROM robot ORDER BY position"))
        table("RPD_list", ("robot_name",), [(n,) for n in name_of.values()])
        sel = "SELECT name FROM robot JOIN selection ON robot.id = selection.robot_id"
        table("selected_RPD", ("selected_robot",), conn.execute(sel))
        params = "SELECT robot_id, name, value FROM global_param ORDER BY robot_id, position"
        for rid, recs in groupby(conn.execute(params), key=itemgetter(0)):
            table(f"{name_of[rid]}:global_params", ("param", "value"), [r[1:] for r in recs])
        settings = "SELECT robot_id, module, alias, config FROM module_settings"
        for rid, m, a, c in conn.execute(settings):
            table(f"{name_of[rid]}:{m}:{a}", ("config",), [(c,)])
        f.write("</CSimpleDatabase-MRPT-Object>\n")
        f.flush()
        os.fsync(f.fileno())
    conn.close()
    os.replace(tmp, out)
