"""Device inventory: settings entries, logical devices, and the reporting views.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14

``settings_entry``, ``logical_device`` and ``device_param`` are derived from
the settings and tables already stored (``rpdstore.db.derived``), so upgrading
a store fills them; they are never history.  The views are the SQL face of the
store for reports and ``rpdstore sql``; both backends run the same SQL.
"""

import json
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0003"
down_revision: str | Sequence[str] | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

#: Booleans come out as 0/1 on both backends (SQLite has no boolean type).
VIEWS = {
    "v_params": """
        SELECT r.name AS robot, p.position AS position, p.name AS name, p.value AS value
        FROM global_param p JOIN robot r ON r.id = p.robot_id
    """,
    "v_settings": """
        SELECT r.name AS robot, s.module AS module, s.alias AS alias,
               e.section AS section, e.key AS key, e.value AS value,
               e.value_num AS value_num, e.line AS line
        FROM settings_entry e
        JOIN module_settings s ON s.id = e.settings_id
        JOIN robot r ON r.id = s.robot_id
    """,
    "v_devices": """
        SELECT r.name AS robot, d.device_id AS device_id, d.type AS type,
               d.base_id AS base_id, CASE WHEN d.chaining THEN 1 ELSE 0 END AS chaining,
               d.x AS x, d.y AS y, d.z AS z, d.yaw AS yaw, d.pitch AS pitch, d.roll AS roll,
               d.joint AS joint, d.module AS module, d.alias AS alias,
               CASE WHEN d.inferred THEN 1 ELSE 0 END AS inferred
        FROM logical_device d JOIN robot r ON r.id = d.robot_id
    """,
    "v_device_inventory": """
        SELECT r.name AS robot, lower(d.type) AS type, count(*) AS count,
               CASE WHEN d.inferred THEN 1 ELSE 0 END AS inferred
        FROM logical_device d JOIN robot r ON r.id = d.robot_id
        GROUP BY r.name, lower(d.type), d.inferred
    """,
}


def upgrade() -> None:
    op.create_table(
        "settings_entry",
        sa.Column("settings_id", sa.Integer(), nullable=False),
        sa.Column("line", sa.Integer(), nullable=False),
        sa.Column("section", sa.Text(), nullable=False),
        sa.Column("key", sa.Text(), nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.Column("value_num", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(
            ["settings_id"],
            ["module_settings.id"],
            name=op.f("fk_settings_entry_settings_id_module_settings"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("settings_id", "line", name=op.f("pk_settings_entry")),
        sqlite_with_rowid=False,
    )
    op.create_table(
        "logical_device",
        sa.Column("robot_id", sa.Integer(), nullable=False),
        sa.Column("device_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("type", sa.Text(), nullable=False),
        sa.Column("base_id", sa.Integer(), nullable=True),
        sa.Column("chaining", sa.Boolean(), nullable=False),
        sa.Column("x", sa.Float(), nullable=False),
        sa.Column("y", sa.Float(), nullable=False),
        sa.Column("z", sa.Float(), nullable=False),
        sa.Column("yaw", sa.Float(), nullable=False),
        sa.Column("pitch", sa.Float(), nullable=False),
        sa.Column("roll", sa.Float(), nullable=False),
        sa.Column("joint", sa.String(length=16), nullable=True),
        sa.Column("module", sa.Text(), nullable=True),
        sa.Column("alias", sa.Text(), nullable=True),
        sa.Column("inferred", sa.Boolean(), nullable=False),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_logical_device_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("robot_id", "device_id", name=op.f("pk_logical_device")),
        sqlite_with_rowid=False,
    )
    op.create_table(
        "device_param",
        sa.Column("robot_id", sa.Integer(), nullable=False),
        sa.Column("device_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.Text(), nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_device_param_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("robot_id", "device_id", "name", name=op.f("pk_device_param")),
        sqlite_with_rowid=False,
    )
    for name, sql in VIEWS.items():
        op.execute(f"CREATE VIEW {name} AS {sql}")
    _fill_derived()


def _fill_derived() -> None:
    """Derive the rows of the robots already stored, with this revision's columns.

    The reading rules (``rpdstore.ini``, ``rpdstore.devices``) are today's code;
    the tables are spelled out here as they are at 0003, so a later revision
    that changes them cannot break this one.  Imported here, not at the top:
    Alembic loads every revision to build its graph.
    """
    from rpdstore import devices, ini
    from rpdstore.db.engine import text_codec
    from rpdstore.model import ModuleSettings, OpaqueTable, Robot

    bind = op.get_bind()
    codec = text_codec(bind.dialect)

    def text(v: str) -> str:
        return v if codec is None else codec[1](v)

    def store(v: object) -> object:
        return codec[0](v) if codec is not None and isinstance(v, str) else v

    names = {rid: text(name) for rid, name in bind.execute(sa.text("SELECT id, name FROM robot"))}
    settings: dict[int, list[tuple[int, ModuleSettings]]] = {}
    for sid, rid, module, alias, config in bind.execute(
        sa.text("SELECT id, robot_id, module, alias, config FROM module_settings ORDER BY id")
    ):
        settings.setdefault(rid, []).append(
            (sid, ModuleSettings(text(module), text(alias), text(config)))
        )
    by_name: dict[str, OpaqueTable] = {}
    for name, fields, records in bind.execute(
        sa.text("SELECT name, fields, records FROM opaque_table")
    ):
        name = text(name)
        if name.endswith(":" + devices.TABLE):
            fields = json.loads(fields) if isinstance(fields, str) else fields
            records = json.loads(records) if isinstance(records, str) else records
            by_name[name] = OpaqueTable(name, tuple(fields), tuple(tuple(r) for r in records))
    entry_t = sa.table(
        "settings_entry",
        *(sa.column(c) for c in ("settings_id", "line", "section", "key", "value", "value_num")),
    )
    device_cols = (
        "robot_id", "device_id", "position", "type", "base_id", "chaining",
        "x", "y", "z", "yaw", "pitch", "roll", "joint", "module", "alias", "inferred",
    )  # fmt: skip
    device_t = sa.table("logical_device", *(sa.column(c) for c in device_cols))
    param_t = sa.table(
        "device_param",
        *(sa.column(c) for c in ("robot_id", "device_id", "name", "value", "position")),
    )
    entries: list[dict[str, object]] = []
    found_devices: list[dict[str, object]] = []
    params: list[dict[str, object]] = []
    for rid, name in names.items():
        own = settings.get(rid, [])
        parsed = [ini.rows(s.config) for _sid, s in own]
        for (sid, _s), rows in zip(own, parsed, strict=True):
            for line, section, key, value, num in rows:
                entries.append(dict(settings_id=sid, line=line, section=section, key=key,
                                    value=value, value_num=num))  # fmt: skip
        robot = Robot(name, settings=tuple(s for _sid, s in own))
        table = by_name.get(devices.table_name(name))
        found, _problem = devices.robot_devices(robot, () if table is None else (table,), parsed)
        for pos, d in enumerate(found):
            p = d.pose
            found_devices.append(dict(
                robot_id=rid, device_id=d.id, position=pos, type=d.type, base_id=d.base,
                chaining=d.chaining, x=p.x, y=p.y, z=p.z, yaw=p.yaw, pitch=p.pitch,
                roll=p.roll, joint=d.joint, module=d.module, alias=d.alias, inferred=d.inferred,
            ))  # fmt: skip
            params += [
                dict(robot_id=rid, device_id=d.id, name=k, value=v, position=i)
                for i, (k, v) in enumerate(d.params)
            ]
    for table_, rows_ in ((entry_t, entries), (device_t, found_devices), (param_t, params)):
        if rows_:
            bind.execute(table_.insert(), [{k: store(v) for k, v in r.items()} for r in rows_])


def downgrade() -> None:
    for name in reversed(list(VIEWS)):
        op.execute(f"DROP VIEW {name}")
    op.drop_table("device_param")
    op.drop_table("logical_device")
    op.drop_table("settings_entry")
