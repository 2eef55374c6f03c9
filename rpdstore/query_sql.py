"""The SQL of the RPD_Server services (``rpdstore.query``): the statements and their builders.

SQLite's and PostgreSQL's common SQL with ``:name`` placeholders (rewritten for
psycopg by ``query._Prepared``).
"""

from __future__ import annotations

from collections.abc import Callable

# The statements, in SQLite's and PostgreSQL's common SQL with :name
# placeholders (rewritten for psycopg by _Prepared).  The selected robot is a
# one-row subquery rather than a join: whatever the planner knows of the tables
# (PostgreSQL right after a bulk import has no statistics and hash-joined all
# 20,000 robots: 2.4 ms instead of 0.2 ms), it is one primary-key or index lookup.
SELECTED_ID = "(SELECT selection.robot_id FROM selection)"
ROBOT_ID = "SELECT robot.id FROM robot WHERE robot.name = :robot"
NAMED_ID = f"({ROBOT_ID})"
SELECTED = f"SELECT robot.name FROM robot WHERE robot.id = {SELECTED_ID}"
REVISION = "SELECT coalesce(max(changeset.id), 0) FROM changeset"
# What a run-time answer for one robot depends on, for its HTTP validator: the
# newest changeset that touched the robot (its write ETag's revision), found on
# the change table's (scope, key, changeset_id) index.  The first column says
# whether the robot is there (NULL: unknown robot, or none selected).
TOUCHED = "SELECT max(change.changeset_id) FROM change WHERE change.scope = "
NAMED_CHANGESET = f"SELECT ({ROBOT_ID}), ({TOUCHED}'robot' AND change.key = :robot), NULL"
# The selected robot's answers change with the robot and with the selection
# (a re-select, a rename): the newest changeset of either.
SELECTED_CHANGESET = (
    f"SELECT robot.id, ({TOUCHED}'robot' AND change.key = robot.name),"
    f" ({TOUCHED}'selection' AND change.key = '')"
    f" FROM robot WHERE robot.id = {SELECTED_ID}"
)
ROBOTS = "SELECT robot.name FROM robot ORDER BY robot.position"


def for_robot(table: str, named: bool) -> str:
    """The join and condition that narrow ``table`` to the named or selected robot."""
    if named:
        return f"JOIN robot ON robot.id = {table}.robot_id WHERE robot.name = :robot AND"
    return f"WHERE {table}.robot_id = {SELECTED_ID} AND"


def settings(named: bool) -> str:
    return (
        f"SELECT module_settings.config FROM module_settings {for_robot('module_settings', named)}"
        " module_settings.module = :module AND module_settings.alias = :alias"
    )


def param(named: bool, lower: Callable[[str], str]) -> str:
    # MRPT's query() returns the first record whose name matches ASCII
    # case-insensitively (strcasecmp); the (robot_id, name) index narrows the
    # scan to the robot's few parameters.
    return (
        f"SELECT global_param.value FROM global_param {for_robot('global_param', named)}"
        f" {lower('global_param.name')} = {lower('CAST(:name AS TEXT)')}"
        " ORDER BY global_param.position LIMIT 1"
    )


def alias_count(named: bool) -> str:
    return (
        f"SELECT count(*) FROM module_settings {for_robot('module_settings', named)}"
        " module_settings.module = :module"
    )


DEVICE_COLUMNS = (
    "device_id, type, x, y, z, yaw, pitch, roll, base_id, chaining, joint, module, alias, inferred"
)


def robot_key(named: bool) -> str:
    return NAMED_ID if named else SELECTED_ID


def devices(named: bool) -> str:
    return (
        f"SELECT {DEVICE_COLUMNS} FROM logical_device"
        f" WHERE logical_device.robot_id = {robot_key(named)} ORDER BY logical_device.position"
    )


def device_params(named: bool) -> str:
    return (
        "SELECT device_id, name, value FROM device_param"
        f" WHERE device_param.robot_id = {robot_key(named)} ORDER BY device_id, position"
    )


def links(named: bool) -> str:
    """What a pose needs of each of the robot's devices: id, base, joint, fixed pose."""
    return (
        "SELECT device_id, base_id, joint, x, y, z, yaw, pitch, roll FROM logical_device"
        f" WHERE logical_device.robot_id = {robot_key(named)}"
    )


MODULES = (
    "SELECT DISTINCT module_settings.module FROM module_settings"
    " JOIN robot ON robot.id = module_settings.robot_id WHERE robot.name = :robot"
)
ALIASES = (
    "SELECT module_settings.alias FROM module_settings"
    " JOIN robot ON robot.id = module_settings.robot_id"
    " WHERE robot.name = :robot AND module_settings.module = :module"
)
PARAMS = (
    "SELECT global_param.name, global_param.value FROM global_param"
    " JOIN robot ON robot.id = global_param.robot_id WHERE robot.name = :robot"
    " ORDER BY global_param.position"
)


def sqlite_lower(expr: str) -> str:
    return f"lower({expr})"  # SQLite's lower() folds ASCII letters only, like strcasecmp


def postgresql_lower(expr: str) -> str:
    # PostgreSQL's lower() follows the collation (É -> é under most locales);
    # under "C" it folds ASCII only (rpdstore.db.engine.ascii_lower).
    return f'lower(({expr}) COLLATE "C")'
