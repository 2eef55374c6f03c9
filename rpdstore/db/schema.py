"""The normalised schema (DESIGN.md §3) as SQLAlchemy typed declarative models.

Every schema change goes through a migration in ``migrations/versions/``; a test
runs ``alembic check`` so these models and the migrations cannot drift.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    CheckConstraint,
    DateTime,
    Dialect,
    Float,
    ForeignKey,
    Index,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from rpdstore.db.engine import text_codec

#: Every constraint gets a predictable name, so a later batch migration can
#: drop or alter it by name on SQLite and PostgreSQL alike.
NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

metadata = MetaData(naming_convention=NAMING_CONVENTION)

_Processor = Callable[[Any], Any]

#: Length of the ``encoding`` and ``format`` columns: codec and format names are short.
SHORT = 16


class UTCDateTime(TypeDecorator[datetime]):
    """An aware datetime, stored in UTC and always read back aware (UTC).

    SQLite has no timestamp type: SQLAlchemy stores the wall-clock digits and
    drops the offset, so a non-UTC value would be silently shifted.  Converting
    to UTC on the way in and attaching UTC on the way out gives both backends
    the same behaviour.  Migrations render this as plain
    ``sa.DateTime(timezone=True)`` (see ``migrations/env.py``).
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: pass an aware one (e.g. UTC)")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:  # SQLite: we stored UTC digits without an offset
            return value.replace(tzinfo=UTC)
        return value.astimezone(UTC)


class FileText(TypeDecorator[str]):
    """Text read from a legacy file: any string, NUL included, stored as ``Text``.

    PostgreSQL's ``text`` cannot hold NUL, so there the value goes through the
    NUL escape of ``engine.escape_nul`` (which leaves text without NUL or
    U+2400 as it is); SQLite stores it as is.  Migrations render this as plain
    ``sa.Text()`` (see ``migrations/env.py``).
    """

    impl = Text
    cache_ok = True

    def process_bind_param(self, value: str | None, dialect: Dialect) -> str | None:
        codec = text_codec(dialect)
        return value if value is None or codec is None else codec[0](value)

    def process_result_value(self, value: str | None, dialect: Dialect) -> str | None:
        codec = text_codec(dialect)
        return value if value is None or codec is None else codec[1](value)

    # No processors at all where there is no codec (SQLite): a call per value that
    # returns it unchanged cost ~0.6 s of a profile key edit over 5,000 robots.
    def bind_processor(self, dialect: Dialect) -> _Processor | None:
        return None if text_codec(dialect) is None else super().bind_processor(dialect)

    def result_processor(self, dialect: Dialect, coltype: object) -> _Processor | None:
        if text_codec(dialect) is None:
            return None
        return super().result_processor(dialect, coltype)


class Base(DeclarativeBase):
    metadata = metadata


class SourceFile(Base):
    """Provenance: a legacy file that was imported."""

    __tablename__ = "source_file"

    id: Mapped[int] = mapped_column(primary_key=True)
    path: Mapped[str] = mapped_column(FileText())
    sha256: Mapped[str] = mapped_column(String(64))
    format: Mapped[str] = mapped_column(String(SHORT))  # 'xml' | 'binary' | 'gzip'
    imported_at: Mapped[datetime] = mapped_column(UTCDateTime())


class Robot(Base):
    """One robot named in ``RPD_list``; ``position`` keeps the list order."""

    __tablename__ = "robot"
    __table_args__ = (UniqueConstraint("name"),)

    # The loader assigns ids itself so bulk inserts need no RETURNING; no
    # sequence/SERIAL on PostgreSQL that would fall out of step with them.
    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    name: Mapped[str] = mapped_column(FileText())
    position: Mapped[int]
    # The codec the robot's bytes were decoded with (model.ENCODINGS).
    encoding: Mapped[str] = mapped_column(String(SHORT), default="utf-8", server_default="utf-8")
    source_file_id: Mapped[int | None] = mapped_column(
        ForeignKey("source_file.id", ondelete="SET NULL")
    )


class Selection(Base):
    """The one ``selected_RPD`` record: the CHECK keeps it a single row."""

    __tablename__ = "selection"
    __table_args__ = (CheckConstraint("id = 1", name="single_row"),)

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robot.id", ondelete="CASCADE"))


class GlobalParam(Base):
    """One record of ``<robot>:global_params``; duplicates kept in record order."""

    __tablename__ = "global_param"
    # Lookups by name return the first match by position, as MRPT's query() does.
    __table_args__ = (Index(None, "robot_id", "name"),)

    robot_id: Mapped[int] = mapped_column(
        ForeignKey("robot.id", ondelete="CASCADE"), primary_key=True
    )
    position: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    name: Mapped[str] = mapped_column(FileText())
    value: Mapped[str] = mapped_column(FileText())


class ModuleSettings(Base):
    """The ``config`` text of table ``<robot>:<module>:<alias>``, byte for byte."""

    __tablename__ = "module_settings"
    # The unique constraint's index also serves the lookup by (robot, module, alias).
    __table_args__ = (UniqueConstraint("robot_id", "module", "alias"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robot.id", ondelete="CASCADE"))
    module: Mapped[str] = mapped_column(FileText())
    alias: Mapped[str] = mapped_column(FileText())
    config: Mapped[str] = mapped_column(FileText())


class SettingsEntry(Base):
    """One key of a ``config`` text as MRPT reads it (``rpdstore.ini``).

    Derived: rebuilt whenever the ``config`` changes, never the source of truth
    (not in history, not exported).  ``value_num`` is the value when it is
    exactly a number.
    """

    __tablename__ = "settings_entry"
    # ~10^6 rows at 20,000 robots, written by every import.  On SQLite the rows
    # live in their primary key's B-tree (WITHOUT ROWID: one tree, not two), and
    # there is no index on key: the reports compare keys case-insensitively,
    # which a plain index cannot serve, and it cost a quarter of the insert time.
    __table_args__ = ({"sqlite_with_rowid": False},)

    settings_id: Mapped[int] = mapped_column(
        ForeignKey("module_settings.id", ondelete="CASCADE"), primary_key=True
    )
    line: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    section: Mapped[str] = mapped_column(FileText())
    key: Mapped[str] = mapped_column(FileText())
    value: Mapped[str] = mapped_column(FileText())
    value_num: Mapped[float | None] = mapped_column(Float())


class LogicalDevice(Base):
    """A robot's logical device (``rpdstore.devices``): derived like settings_entry.

    From the robot's ``<robot>:RPD_logical_devices`` table, else inferred from
    its ``HAD_*`` modules (``inferred``).  Angles in degrees (CPose3D order).
    """

    __tablename__ = "logical_device"
    __table_args__ = ({"sqlite_with_rowid": False},)

    robot_id: Mapped[int] = mapped_column(
        ForeignKey("robot.id", ondelete="CASCADE"), primary_key=True
    )
    device_id: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    position: Mapped[int]
    type: Mapped[str] = mapped_column(FileText())
    base_id: Mapped[int | None]
    chaining: Mapped[bool]
    x: Mapped[float] = mapped_column(Float())
    y: Mapped[float] = mapped_column(Float())
    z: Mapped[float] = mapped_column(Float())
    yaw: Mapped[float] = mapped_column(Float())
    pitch: Mapped[float] = mapped_column(Float())
    roll: Mapped[float] = mapped_column(Float())
    joint: Mapped[str | None] = mapped_column(String(SHORT))
    module: Mapped[str | None] = mapped_column(FileText())
    alias: Mapped[str | None] = mapped_column(FileText())
    inferred: Mapped[bool]


class DeviceParam(Base):
    """A free parameter of a logical device (a field of its table beyond the known ones)."""

    __tablename__ = "device_param"
    __table_args__ = ({"sqlite_with_rowid": False},)

    robot_id: Mapped[int] = mapped_column(
        ForeignKey("robot.id", ondelete="CASCADE"), primary_key=True
    )
    device_id: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    name: Mapped[str] = mapped_column(FileText(), primary_key=True)
    value: Mapped[str] = mapped_column(FileText())
    position: Mapped[int]  # the field's place in the table: parameters come back in order


class OpaqueTable(Base):
    """A table the mapping does not interpret, kept verbatim."""

    __tablename__ = "opaque_table"
    __table_args__ = (UniqueConstraint("name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(FileText())
    position: Mapped[int]
    fields: Mapped[list[str]] = mapped_column(JSON)
    records: Mapped[list[list[str]]] = mapped_column(JSON)
    encoding: Mapped[str] = mapped_column(String(SHORT), default="utf-8", server_default="utf-8")
    # The robot whose name prefixes the table, if any: it travels with that robot.
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robot.id", ondelete="CASCADE"))
    source_file_id: Mapped[int | None] = mapped_column(
        ForeignKey("source_file.id", ondelete="SET NULL")
    )


class Changeset(Base):
    """One write to the store (an import, sync, edit, revert or selection).

    Its ``change`` rows hold the exact state before it of everything it touched;
    the state after it is the next changeset's "before" of the same thing, or
    the current rows (see ``rpdstore.db.history``).
    """

    __tablename__ = "changeset"

    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime())
    actor: Mapped[str] = mapped_column(FileText())
    message: Mapped[str] = mapped_column(FileText())
    # import | sync | edit | revert | select
    command: Mapped[str] = mapped_column(String(SHORT))
    source_file_id: Mapped[int | None] = mapped_column(
        ForeignKey("source_file.id", ondelete="SET NULL")
    )
    reverts: Mapped[int | None] = mapped_column(ForeignKey("changeset.id", ondelete="SET NULL"))


class Change(Base):
    """What one changeset found before it touched one thing.

    ``scope``: "robot" (``key`` a robot name: the robot with its parameters,
    settings and the opaque tables travelling with it), "table" (an opaque table
    bound to no robot) or "selection" (``key`` empty).  ``before`` is the JSON
    snapshot (``rpdstore.db.history``), NULL when the thing did not exist.
    """

    __tablename__ = "change"
    # The primary key's index serves "what did changeset N touch"; this one
    # serves "the next change of this thing after N" (state at a changeset).
    __table_args__ = (Index(None, "scope", "key", "changeset_id"),)

    changeset_id: Mapped[int] = mapped_column(
        ForeignKey("changeset.id", ondelete="CASCADE"), primary_key=True
    )
    scope: Mapped[str] = mapped_column(String(SHORT), primary_key=True)
    key: Mapped[str] = mapped_column(FileText(), primary_key=True)
    before: Mapped[str | None] = mapped_column(FileText())


class SyncLink(Base):
    """A legacy file linked to the store by import or sync: its sync base.

    The base is the store as it was at ``changeset_id`` (0: before any history),
    narrowed to the file's ``robots`` and ``tables``; ``sha256`` is the file's
    content then.  ``skipped``: names of the robots and unbound tables the
    import left to the store's version (``--on-conflict skip``), which sync
    leaves alone in the file.
    """

    __tablename__ = "sync_link"
    __table_args__ = (UniqueConstraint("path"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    path: Mapped[str] = mapped_column(FileText())
    format: Mapped[str] = mapped_column(String(SHORT))
    sha256: Mapped[str] = mapped_column(String(64))
    changeset_id: Mapped[int]
    robots: Mapped[list[str]] = mapped_column(JSON)
    tables: Mapped[list[str]] = mapped_column(JSON)
    skipped: Mapped[list[str]] = mapped_column(JSON)
    synced_at: Mapped[datetime] = mapped_column(UTCDateTime())


# -- layered profiles (issue 15) ---------------------------------------------------------
#
# A profile is a named layer; a robot that inherits profiles (``robot_profile``) has
# its own values as a layer too, in the same three tables with ``robot_id`` set
# instead of ``profile_id``.  The robot's effective RPD stays in ``global_param`` and
# ``module_settings`` (materialised by ``rpdstore.profiles``), so every reader and
# export is unchanged; a robot without profiles has no layer rows at all.

#: Exactly one owner: a profile or a robot.
_ONE_OWNER = "(profile_id IS NULL) <> (robot_id IS NULL)"


class Profile(Base):
    """A named layer (``model/PatrolBot``, ``site/lab-3``)."""

    __tablename__ = "profile"
    __table_args__ = (UniqueConstraint("name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(FileText())


class RobotProfile(Base):
    """The profiles a robot inherits, least specific first (``position``)."""

    __tablename__ = "robot_profile"
    __table_args__ = (Index(None, "profile_id"),)

    robot_id: Mapped[int] = mapped_column(
        ForeignKey("robot.id", ondelete="CASCADE"), primary_key=True
    )
    position: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
    # A profile in use cannot be dropped under its robots (RESTRICT: remove it from them).
    profile_id: Mapped[int] = mapped_column(ForeignKey("profile.id", ondelete="RESTRICT"))


class LayerParam(Base):
    """A global parameter of a layer; ``value`` NULL: the layer removes the inherited
    parameters of that name (``name`` then folded)."""

    __tablename__ = "layer_param"
    __table_args__ = (
        CheckConstraint(_ONE_OWNER, name="one_owner"),
        Index(None, "profile_id"),
        Index(None, "robot_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    profile_id: Mapped[int | None] = mapped_column(ForeignKey("profile.id", ondelete="CASCADE"))
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robot.id", ondelete="CASCADE"))
    position: Mapped[int]
    name: Mapped[str] = mapped_column(FileText())
    value: Mapped[str | None] = mapped_column(FileText())


class LayerTable(Base):
    """A whole settings table of a layer; ``config`` NULL: the layer removes it."""

    __tablename__ = "layer_table"
    __table_args__ = (
        CheckConstraint(_ONE_OWNER, name="one_owner"),
        Index(None, "profile_id"),
        Index(None, "robot_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    profile_id: Mapped[int | None] = mapped_column(ForeignKey("profile.id", ondelete="CASCADE"))
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robot.id", ondelete="CASCADE"))
    position: Mapped[int]
    module: Mapped[str] = mapped_column(FileText())
    alias: Mapped[str] = mapped_column(FileText())
    config: Mapped[str | None] = mapped_column(FileText())


class LayerKey(Base):
    """One key of one settings table set by a layer (``section`` NULL: no section given,
    as ``settings set-key`` without ``--section``)."""

    __tablename__ = "layer_key"
    __table_args__ = (
        CheckConstraint(_ONE_OWNER, name="one_owner"),
        Index(None, "profile_id"),
        Index(None, "robot_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    profile_id: Mapped[int | None] = mapped_column(ForeignKey("profile.id", ondelete="CASCADE"))
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robot.id", ondelete="CASCADE"))
    position: Mapped[int]
    module: Mapped[str] = mapped_column(FileText())
    alias: Mapped[str] = mapped_column(FileText())
    section: Mapped[str | None] = mapped_column(FileText())
    key: Mapped[str] = mapped_column(FileText())
    value: Mapped[str] = mapped_column(FileText())
