"""Commit notification: what a changeset announces, and what a watcher reads back.

On PostgreSQL every changeset sends ``NOTIFY rpdstore_changes, '<schema>:<id>'``
(from the RETURNING of its INSERT: :func:`announced`) in its own transaction,
so it is delivered when, and only if, the write commits, to every session
that ``LISTEN``\\ s, in any process (``rpdstore serve``'s change feed).
The channel is per database; the schema in the payload lets a listener
ignore the other stores of its database.  SQLite has no such
channel: a watcher there notices commits by ``PRAGMA data_version``
(``rpdstore.server.changes``).

Either way the watcher then reads what moved with the two statements here
(plain SQL for sqlite3 and psycopg: ``{p}`` is the driver's placeholder).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import ColumnElement, Connection, Text, cast, func, text

#: The PostgreSQL notification channel (per database).
CHANNEL = "rpdstore_changes"

_NOTIFY = text("SELECT pg_notify(:channel, current_schema() || ':' || :payload)")

#: The store's revision: its newest changeset (0 before any).
REVISION = "SELECT coalesce(max(id), 0) FROM changeset"

#: Each robot name a changeset after ``{p}`` touched, with the newest that did;
#: ``{p}`` 0 gives every robot's revision.  ``{scope}`` is ``scope``, or on
#: SQLite ``+scope``: its planner would otherwise take the (scope, key,
#: changeset_id) index and read every robot change ever made at each commit;
#: the unary plus leaves it the primary key's range on changeset_id.
TOUCHED = (
    "SELECT key, max(changeset_id) FROM change"
    " WHERE {scope} = 'robot' AND changeset_id > {p} GROUP BY key"
)


def announce(conn: Connection, changeset: int) -> None:
    """Tell listeners, at commit, that ``changeset`` was written (PostgreSQL only)."""
    if conn.dialect.name == "postgresql":
        conn.execute(_NOTIFY, {"channel": CHANNEL, "payload": str(changeset)})


def announced(changeset_id: ColumnElement[Any]) -> ColumnElement[Any]:
    """:func:`announce` as a column, for the RETURNING of the changeset's INSERT (PostgreSQL).

    The same notification, sent by the statement that writes the changeset:
    one round trip less per write (a wait for the server, a few ms on a busy
    machine: ~1 s of a 500-file bulk import).
    """
    payload = func.concat(func.current_schema(), ":", cast(changeset_id, Text))
    return func.pg_notify(CHANNEL, payload)
