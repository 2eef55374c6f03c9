"""Sync links: which legacy files the store keeps in step with, and their sync base."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, cast

from sqlalchemy import Connection, Table, bindparam, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert

from . import schema

link_t = cast(Table, schema.SyncLink.__table__)


@dataclass(frozen=True, slots=True)
class Link:
    """A linked file (a resolved path) and its base: the store at ``changeset``."""

    path: str
    format: str
    sha256: str
    changeset: int
    robots: tuple[str, ...]
    tables: tuple[str, ...]  # opaque tables bound to no robot
    skipped: tuple[str, ...] = ()


_COLUMNS = ("path", "format", "sha256", "changeset_id", "robots", "tables", "skipped", "synced_at")


def _upsert(dialect: str) -> Any:
    """INSERT ... ON CONFLICT (path) DO UPDATE, as both backends spell it; built once."""
    stmt = (pg_insert if dialect == "postgresql" else sqlite_insert)(link_t).values(
        {c: bindparam(c) for c in _COLUMNS}
    )
    return stmt.on_conflict_do_update(
        index_elements=[link_t.c.path],
        set_={c: stmt.excluded[c] for c in _COLUMNS if c != "path"},
    )


_UPSERTS = {name: _upsert(name) for name in ("sqlite", "postgresql")}


def put_link(conn: Connection, link: Link) -> None:
    """Create or replace the link of ``link.path`` (one statement: a bulk import has many)."""
    conn.execute(
        _UPSERTS[conn.dialect.name],
        {
            "path": link.path,
            "format": link.format,
            "sha256": link.sha256,
            "changeset_id": link.changeset,
            "robots": list(link.robots),
            "tables": list(link.tables),
            "skipped": list(link.skipped),
            "synced_at": datetime.now(UTC),
        },
    )


def links(conn: Connection, paths: list[str] | None = None) -> dict[str, Link]:
    """The links (of ``paths``, or all), by path."""
    q = select(
        link_t.c.path,
        link_t.c.format,
        link_t.c.sha256,
        link_t.c.changeset_id,
        link_t.c.robots,
        link_t.c.tables,
        link_t.c.skipped,
    )
    if paths is not None:
        q = q.where(link_t.c.path.in_(paths))
    return {
        path: Link(path, fmt, sha, int(cs), tuple(robots), tuple(tables), tuple(skipped))
        for path, fmt, sha, cs, robots, tables, skipped in conn.execute(q)
    }
