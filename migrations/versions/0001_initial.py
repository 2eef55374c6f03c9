"""The first schema: robots, their parameters and settings, opaque tables, provenance.

Revision ID: 0001
Revises:
Create Date: 2026-12-13

Every constraint carries the name the naming convention in
``rpdstore/db/schema.py`` gives it, so later batch migrations can address it.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "source_file",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("path", sa.Text(), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("format", sa.String(length=16), nullable=False),
        sa.Column("imported_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_source_file")),
    )
    op.create_table(
        "robot",
        sa.Column("id", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("name", sa.Text(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("encoding", sa.String(length=16), server_default="utf-8", nullable=False),
        sa.Column("source_file_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["source_file_id"],
            ["source_file.id"],
            name=op.f("fk_robot_source_file_id_source_file"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_robot")),
        sa.UniqueConstraint("name", name=op.f("uq_robot_name")),
    )
    op.create_table(
        "selection",
        sa.Column("id", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("robot_id", sa.Integer(), nullable=False),
        sa.CheckConstraint("id = 1", name=op.f("ck_selection_single_row")),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_selection_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_selection")),
    )
    op.create_table(
        "global_param",
        sa.Column("robot_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("name", sa.Text(), nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_global_param_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("robot_id", "position", name=op.f("pk_global_param")),
    )
    op.create_index(
        op.f("ix_global_param_robot_id_name"), "global_param", ["robot_id", "name"], unique=False
    )
    op.create_table(
        "module_settings",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("robot_id", sa.Integer(), nullable=False),
        sa.Column("module", sa.Text(), nullable=False),
        sa.Column("alias", sa.Text(), nullable=False),
        sa.Column("config", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_module_settings_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_module_settings")),
        sa.UniqueConstraint(
            "robot_id", "module", "alias", name=op.f("uq_module_settings_robot_id_module_alias")
        ),
    )
    op.create_table(
        "opaque_table",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.Text(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("fields", sa.JSON(), nullable=False),
        sa.Column("records", sa.JSON(), nullable=False),
        sa.Column("encoding", sa.String(length=16), server_default="utf-8", nullable=False),
        sa.Column("robot_id", sa.Integer(), nullable=True),
        sa.Column("source_file_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_opaque_table_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["source_file_id"],
            ["source_file.id"],
            name=op.f("fk_opaque_table_source_file_id_source_file"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_opaque_table")),
        sa.UniqueConstraint("name", name=op.f("uq_opaque_table_name")),
    )


def downgrade() -> None:
    op.drop_table("opaque_table")
    op.drop_table("module_settings")
    op.drop_index(op.f("ix_global_param_robot_id_name"), table_name="global_param")
    op.drop_table("global_param")
    op.drop_table("selection")
    op.drop_table("robot")
    op.drop_table("source_file")
