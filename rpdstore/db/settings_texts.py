"""Writing new texts into robots' existing settings tables, and only that.

A key edit in a profile changes one settings text on each of thousands of
robots and nothing else.  ``history.put_robots`` writes a robot whole (its
parameters, all its settings rows and every row derived from them); at 5,000
robots that took 6 s.  :func:`put_texts` updates the changed ``config`` rows in
place, derives the settings entries of those rows and the robots' devices
again, and records each robot's before image as every write does, so history,
revert and the derived tables cannot tell the difference.
"""

from __future__ import annotations

import functools
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import replace
from typing import Any, cast

from sqlalchemy import Connection, Table, and_, bindparam, delete, select, update

from rpdstore import devices, ini
from rpdstore.model import Robot

from . import derived, schema
from .history import Recorder, RobotState
from .load import _bulk_insert, _chunks, robot_ids

settings_t = cast(Table, schema.ModuleSettings.__table__)
entry_t = cast(Table, schema.SettingsEntry.__table__)

_UPDATE = (
    update(settings_t)
    .where(
        and_(
            settings_t.c.robot_id == bindparam("b_robot"),
            settings_t.c.module == bindparam("b_module"),
            settings_t.c.alias == bindparam("b_alias"),
        )
    )
    .values(config=bindparam("b_config"))
)


_DELETE_ENTRY = delete(entry_t).where(
    and_(entry_t.c.settings_id == bindparam("b_sid"), entry_t.c.line == bindparam("b_line"))
)


def texts_only(before: Robot, after: Robot) -> bool:
    """Whether ``after`` differs from ``before`` only in the texts of tables both have."""
    return (
        before.params == after.params
        and before.encoding == after.encoding
        # In any order: the rows stay where they are, and exports sort tables by name.
        and sorted((s.module, s.alias) for s in before.settings)
        == sorted((s.module, s.alias) for s in after.settings)
    )


def put_texts(
    conn: Connection, changes: Mapping[str, tuple[RobotState, Robot]], rec: Recorder
) -> None:
    """Give each robot of ``changes`` (name -> (its current state, the robot it becomes,
    which :func:`texts_only` allows)) its new settings texts, recorded."""
    if not changes:
        return
    rec.robots_known({n: before for n, (before, _after) in changes.items()})
    ids = robot_ids(conn, list(changes))
    rows = []
    was_text: dict[tuple[int, str, str], str] = {}
    moved: set[str] = set()  # robots whose devices a new text may move
    for name, (before, after) in changes.items():
        old = {(s.module, s.alias): s.config for s in before.robot.settings}
        for s in after.settings:
            was = old[(s.module, s.alias)]
            if was == s.config:
                continue
            rid = ids[name]
            rows.append(
                {"b_robot": rid, "b_module": s.module, "b_alias": s.alias, "b_config": s.config}
            )
            was_text[(rid, s.module, s.alias)] = was
            if devices.module_type(s.module) is not None and _pose(was) != _pose(s.config):
                moved.add(name)
    if not rows:
        return
    conn.execute(_UPDATE, rows)
    # The settings entries of each new text: only the lines that read differently are
    # deleted and inserted again (a key edit changes one line of thousands of texts).
    gone: list[dict[str, int]] = []
    out = derived.Derived()
    for sid, was, text in _settings_ids(conn, rows, was_text):
        lines, added = _entries_diff(was, text)
        gone += ({"b_sid": sid, "b_line": line} for line in lines)
        out.entries.extend((sid, *row) for row in added)
    if gone:
        conn.execute(_DELETE_ENTRY, gone)
    # The devices inferred from HAD_* tables follow their pose keys (devices.infer; a
    # device table reads no settings): derived again where a new text moves one, from
    # the tables in the order the rows keep (the order of the merged robot may differ).
    by_id = {ids[n]: _in_stored_order(*changes[n]) for n in moved}
    for chunk in _chunks(sorted(by_id)):
        derived.clear(conn, chunk)
    bound = {ids[n]: changes[n][0].opaque for n in moved}
    items = derived.with_unbound(conn, [(rid, r, bound[rid]) for rid, r in by_id.items()])
    for rid, robot, tables in items:
        parsed = [ini.parsed(x.config) for x in robot.settings]
        found, _problem = devices.robot_devices(robot, tables, parsed)
        out.add_devices(rid, found)
    out.write(conn, _bulk_insert)


def _in_stored_order(before: RobotState, after: Robot) -> Robot:
    """``after`` with its settings in ``before``'s order: the rows stay where they are."""
    text = {(s.module, s.alias): s.config for s in after.settings}
    settings = tuple(s._replace(config=text[(s.module, s.alias)]) for s in before.robot.settings)
    return replace(after, settings=settings)


def _settings_ids(
    conn: Connection, rows: list[dict[str, Any]], was_text: Mapping[tuple[int, str, str], str]
) -> list[tuple[int, str, str]]:
    """(settings row id, its old text, its new text) of each updated row, looked up table
    by table (the usual profile edit changes the same table of every robot)."""
    s = settings_t.c
    by_table: dict[tuple[str, str], dict[int, str]] = defaultdict(dict)
    for r in rows:
        by_table[(r["b_module"], r["b_alias"])][r["b_robot"]] = r["b_config"]
    out: list[tuple[int, str, str]] = []
    for (module, alias), texts in by_table.items():
        q = select(s.id, s.robot_id).where(s.module == module, s.alias == alias)
        for chunk in _chunks(sorted(texts)):
            for sid, rid in conn.execute(q.where(s.robot_id.in_(chunk))):
                out.append((int(sid), was_text[(rid, module, alias)], texts[rid]))
    return out


@functools.lru_cache(maxsize=8192)
def _entries_diff(was: str, text: str) -> tuple[tuple[int, ...], tuple[ini.Row, ...]]:
    """The entry lines of ``was`` that ``text`` does not read the same (to delete), and
    the entries of ``text`` not in ``was`` as they are (to insert)."""
    # repr: a NaN value reads the same as itself, -0.0 differently from 0.0.
    old = {row[0]: repr(row) for row in ini.parsed(was)}
    new = ini.parsed(text)
    kept = {row[0] for row in new if old.get(row[0]) == repr(row)}
    return tuple(line for line in old if line not in kept), tuple(
        row for row in new if row[0] not in kept
    )


@functools.lru_cache(maxsize=8192)
def _pose(text: str) -> str:
    # repr: -0.0 and 0.0 are stored differently, and a NaN equals itself here.
    return repr(devices.pose_from_entries(ini.parsed(text)).as_tuple())
