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
from collections.abc import Mapping
from typing import cast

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
    for name, (before, after) in changes.items():
        old = {(s.module, s.alias): s.config for s in before.robot.settings}
        rows += [
            {"b_robot": ids[name], "b_module": s.module, "b_alias": s.alias, "b_config": s.config}
            for s in after.settings
            if old[(s.module, s.alias)] != s.config
        ]
    if not rows:
        return
    conn.execute(_UPDATE, rows)
    by_id = {ids[n]: after for n, (_before, after) in changes.items()}
    new_text = {
        (rid, x.module, x.alias): x.config for rid, after in by_id.items() for x in after.settings
    }
    texts = {(r["b_robot"], r["b_module"], r["b_alias"]) for r in rows}
    s = settings_t.c
    changed: list[tuple[int, str]] = []
    for chunk in _chunks(sorted(by_id)):
        q = select(s.id, s.robot_id, s.module, s.alias).where(s.robot_id.in_(chunk))
        for sid, rid, module, alias in conn.execute(q):
            if (rid, module, alias) in texts:
                changed.append((int(sid), new_text[(rid, module, alias)]))
    for chunk in _chunks([sid for sid, _text in changed]):
        conn.execute(delete(entry_t).where(entry_t.c.settings_id.in_(chunk)))
    out = derived.Derived()
    out.entries.extend((sid, *row) for sid, text in changed for row in _rows(text))
    # The devices inferred from HAD_* tables follow their texts.
    for chunk in _chunks(sorted(by_id)):
        derived.clear(conn, chunk)
    bound = {rid: before.opaque for n, (before, _a) in changes.items() for rid in [ids[n]]}
    items = derived.with_unbound(conn, [(rid, r, bound[rid]) for rid, r in by_id.items()])
    for rid, robot, tables in items:
        parsed = [_rows(x.config) for x in robot.settings]
        found, _problem = devices.robot_devices(robot, tables, parsed)
        out.add_devices(rid, found)
    out.write(conn, _bulk_insert)


@functools.lru_cache(maxsize=8192)
def _rows(text: str) -> tuple[ini.Row, ...]:
    # Memoised: the robots of a profile share most of their texts, and each robot's
    # devices are read from all of its texts again (~0.1 ms a text).
    return tuple(ini.rows(text))
