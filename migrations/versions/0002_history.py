"""History and sync: changesets, the before-image of everything each touched, sync links.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14

Robots already in a store at 0001 have no history: their state counts as "as
it is now" for every earlier changeset, and the first write that touches them
records it.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

# revision identifiers, used by Alembic.
revision: str = "0002"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "changeset",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("actor", sa.Text(), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
        sa.Column("command", sa.String(length=16), nullable=False),
        sa.Column("source_file_id", sa.Integer(), nullable=True),
        sa.Column("reverts", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(
            ["reverts"],
            ["changeset.id"],
            name=op.f("fk_changeset_reverts_changeset"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["source_file_id"],
            ["source_file.id"],
            name=op.f("fk_changeset_source_file_id_source_file"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_changeset")),
    )
    op.create_table(
        "change",
        sa.Column("changeset_id", sa.Integer(), nullable=False),
        sa.Column("scope", sa.String(length=16), nullable=False),
        sa.Column("key", sa.Text(), nullable=False),
        sa.Column("before", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(
            ["changeset_id"],
            ["changeset.id"],
            name=op.f("fk_change_changeset_id_changeset"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("changeset_id", "scope", "key", name=op.f("pk_change")),
    )
    op.create_index(
        op.f("ix_change_scope_key_changeset_id"),
        "change",
        ["scope", "key", "changeset_id"],
        unique=False,
    )
    op.create_table(
        "sync_link",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("path", sa.Text(), nullable=False),
        sa.Column("format", sa.String(length=16), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("changeset_id", sa.Integer(), nullable=False),
        sa.Column("robots", sa.JSON(), nullable=False),
        sa.Column("tables", sa.JSON(), nullable=False),
        sa.Column("skipped", sa.JSON(), nullable=False),
        sa.Column("synced_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_sync_link")),
        sa.UniqueConstraint("path", name=op.f("uq_sync_link_path")),
    )


def downgrade() -> None:
    op.drop_table("sync_link")
    op.drop_index(op.f("ix_change_scope_key_changeset_id"), table_name="change")
    op.drop_table("change")
    op.drop_table("changeset")
