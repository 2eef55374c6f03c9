"""Layered profiles: named layers of parameters, settings tables and keys, and the
profiles each robot inherits (issue 15).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18

A robot's effective RPD stays in ``global_param`` and ``module_settings``; these
tables hold the layers it is made from (``rpdstore.profiles`` materialises it).
A store upgraded to 0004 has no profiles: every robot is flat, as before.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0004"
down_revision: str | Sequence[str] | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "profile",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.Text(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_profile")),
        sa.UniqueConstraint("name", name=op.f("uq_profile_name")),
    )
    op.create_table(
        "layer_key",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("profile_id", sa.Integer(), nullable=True),
        sa.Column("robot_id", sa.Integer(), nullable=True),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("module", sa.Text(), nullable=False),
        sa.Column("alias", sa.Text(), nullable=False),
        sa.Column("section", sa.Text(), nullable=True),
        sa.Column("key", sa.Text(), nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.CheckConstraint(
            "(profile_id IS NULL) <> (robot_id IS NULL)", name=op.f("ck_layer_key_one_owner")
        ),
        sa.ForeignKeyConstraint(
            ["profile_id"],
            ["profile.id"],
            name=op.f("fk_layer_key_profile_id_profile"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["robot_id"], ["robot.id"], name=op.f("fk_layer_key_robot_id_robot"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_layer_key")),
    )
    op.create_index(op.f("ix_layer_key_profile_id"), "layer_key", ["profile_id"], unique=False)
    op.create_index(op.f("ix_layer_key_robot_id"), "layer_key", ["robot_id"], unique=False)
    op.create_table(
        "layer_param",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("profile_id", sa.Integer(), nullable=True),
        sa.Column("robot_id", sa.Integer(), nullable=True),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("name", sa.Text(), nullable=False),
        sa.Column("value", sa.Text(), nullable=True),
        sa.CheckConstraint(
            "(profile_id IS NULL) <> (robot_id IS NULL)", name=op.f("ck_layer_param_one_owner")
        ),
        sa.ForeignKeyConstraint(
            ["profile_id"],
            ["profile.id"],
            name=op.f("fk_layer_param_profile_id_profile"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_layer_param_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_layer_param")),
    )
    op.create_index(op.f("ix_layer_param_profile_id"), "layer_param", ["profile_id"], unique=False)
    op.create_index(op.f("ix_layer_param_robot_id"), "layer_param", ["robot_id"], unique=False)
    op.create_table(
        "layer_table",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("profile_id", sa.Integer(), nullable=True),
        sa.Column("robot_id", sa.Integer(), nullable=True),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("module", sa.Text(), nullable=False),
        sa.Column("alias", sa.Text(), nullable=False),
        sa.Column("config", sa.Text(), nullable=True),
        sa.CheckConstraint(
            "(profile_id IS NULL) <> (robot_id IS NULL)", name=op.f("ck_layer_table_one_owner")
        ),
        sa.ForeignKeyConstraint(
            ["profile_id"],
            ["profile.id"],
            name=op.f("fk_layer_table_profile_id_profile"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_layer_table_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_layer_table")),
    )
    op.create_index(op.f("ix_layer_table_profile_id"), "layer_table", ["profile_id"], unique=False)
    op.create_index(op.f("ix_layer_table_robot_id"), "layer_table", ["robot_id"], unique=False)
    op.create_table(
        "robot_profile",
        sa.Column("robot_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("profile_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["profile_id"],
            ["profile.id"],
            name=op.f("fk_robot_profile_profile_id_profile"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["robot_id"],
            ["robot.id"],
            name=op.f("fk_robot_profile_robot_id_robot"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("robot_id", "position", name=op.f("pk_robot_profile")),
    )
    op.create_index(
        op.f("ix_robot_profile_profile_id"), "robot_profile", ["profile_id"], unique=False
    )


def downgrade() -> None:
    op.drop_index(op.f("ix_robot_profile_profile_id"), table_name="robot_profile")
    op.drop_table("robot_profile")
    op.drop_index(op.f("ix_layer_table_robot_id"), table_name="layer_table")
    op.drop_index(op.f("ix_layer_table_profile_id"), table_name="layer_table")
    op.drop_table("layer_table")
    op.drop_index(op.f("ix_layer_param_robot_id"), table_name="layer_param")
    op.drop_index(op.f("ix_layer_param_profile_id"), table_name="layer_param")
    op.drop_table("layer_param")
    op.drop_index(op.f("ix_layer_key_robot_id"), table_name="layer_key")
    op.drop_index(op.f("ix_layer_key_profile_id"), table_name="layer_key")
    op.drop_table("layer_key")
    op.drop_table("profile")
