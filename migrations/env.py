"""Alembic environment for rpdstore, for programmatic use only.

``rpdstore.db.migrate`` builds the Alembic ``Config`` in code and hands over a
connection already inside our transaction (``config.attributes["connection"]``),
so Alembic neither opens nor commits anything: a failing migration rolls back
with the rest.  There is no alembic.ini; use ``rpdstore db upgrade``.
"""

from __future__ import annotations

from typing import Literal

from alembic import context
from alembic.autogenerate.api import AutogenContext
from sqlalchemy import Connection
from sqlalchemy.types import TypeDecorator

from rpdstore.db.schema import metadata

target_metadata = metadata


def render_item(type_: str, obj: object, autogen_context: AutogenContext) -> str | Literal[False]:
    """Render our TypeDecorators as the SQLAlchemy type they wrap.

    A migration then describes the database (``sa.DateTime(timezone=True)``),
    not today's Python code, and keeps working when that code moves.
    """
    if type_ == "type" and isinstance(obj, TypeDecorator):
        return f"sa.{obj.impl_instance!r}"
    return False


def run_migrations() -> None:
    if context.is_offline_mode():
        raise RuntimeError("rpdstore migrations run online only (no --sql mode)")
    connection = context.config.attributes.get("connection")
    if not isinstance(connection, Connection):
        raise RuntimeError(
            "rpdstore migrations run through rpdstore.db.migrate (e.g. 'rpdstore db upgrade'), "
            "which passes config.attributes['connection']"
        )
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        # SQLite cannot ALTER most things: batch mode rebuilds the table instead,
        # and does plain ALTERs on PostgreSQL.
        render_as_batch=True,
        # Alembic's SQLite impl assumes pysqlite's autocommitted DDL; our engine
        # makes DDL transactional, so say so.
        transactional_ddl=True,
        compare_type=True,
        render_item=render_item,
    )
    # The connection is already in a transaction, so this is a no-op marker:
    # the caller commits or rolls back.
    with context.begin_transaction():
        context.run_migrations()


run_migrations()
