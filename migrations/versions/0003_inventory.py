"""Device inventory: settings entries, logical devices, and the reporting views.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14

``settings_entry``, ``logical_device`` and ``device_param`` are derived from
the settings and tables already stored (``rpdstore.db.derived``), so upgrading
a store fills them; they are never history.  The views are the SQL face of the
store for reports and ``rpdstore sql``; both backends run the same SQL.
"""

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
    )
    op.create_index(op.f("ix_settings_entry_key"), "settings_entry", ["key"], unique=False)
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
    )
    for name, sql in VIEWS.items():
        op.execute(f"CREATE VIEW {name} AS {sql}")
    # Fill the derived rows of the robots already stored.  Imported here, not at
    # the top: Alembic loads every revision to build its graph.
    from rpdstore.db.derived import rebuild
    from rpdstore.db.load import _bulk_insert

    rebuild(op.get_bind(), _bulk_insert)


def downgrade() -> None:
    for name in reversed(list(VIEWS)):
        op.execute(f"DROP VIEW {name}")
    op.drop_table("device_param")
    op.drop_table("logical_device")
    op.drop_index(op.f("ix_settings_entry_key"), table_name="settings_entry")
    op.drop_table("settings_entry")
