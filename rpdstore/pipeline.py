"""Import and export: legacy file <-> codec <-> model <-> store, one transaction per import."""

from __future__ import annotations

import dataclasses
import gc
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sqlalchemy import Engine

from rpdstore.atomic import atomic_write
from rpdstore.db.engine import read_connection, write_transaction
from rpdstore.db.load import SaveResult, Source, load_fleet, save_fleet
from rpdstore.errors import InputError, NotFoundError, RpdstoreError
from rpdstore.importers.csimpledb.files import encode, read_fleet
from rpdstore.importers.csimpledb.mapping import CollisionError, fleet_to_document

Format = Literal["xml", "binary", "gzip"]


@contextmanager
def gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while building large acyclic structures.

    Import and export create millions of tuples and strings and no reference
    cycles; with the collector on, its repeated passes over the growing heap
    tripled the time of a 20,000-robot read (measured: 5.9 s -> 2.8 s read,
    1.3 s -> 0.35 s mapping).  Reference counting still frees everything.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class ExportError(RpdstoreError):
    """The store's content cannot be written as asked."""


@dataclass(frozen=True, slots=True)
class ImportSummary:
    """What one import did; ``str()`` is the one-line summary the CLI prints."""

    path: str
    format: str
    robots: int
    replaced: tuple[str, ...]
    tables: int
    opaque: int
    warnings: tuple[str, ...]

    def __str__(self) -> str:
        parts = [f"{self.robots} robot{'s' if self.robots != 1 else ''}"]
        if self.replaced:
            parts[0] += f" ({len(self.replaced)} replaced)"
        parts.append(f"{self.tables + self.opaque} tables")
        if self.opaque:
            parts[-1] += f" ({self.opaque} kept verbatim)"
        parts.append(f"{len(self.warnings)} warning{'s' if len(self.warnings) != 1 else ''}")
        return f"{self.path}: imported {self.format}: " + ", ".join(parts)


def import_file(
    engine: Engine, path: str | os.PathLike[str], *, replace: bool = False
) -> ImportSummary:
    """Read ``path`` like MRPT and add it to the store in one transaction.

    Raises InputError for a file MRPT would not load and ConflictError for a
    robot already in the store (unless ``replace``); the store is then unchanged.
    """
    with gc_paused():
        legacy, fleet = read_fleet(path)
        source = Source(str(Path(path).resolve()), legacy.sha256, legacy.format)
        with write_transaction(engine) as conn:
            result: SaveResult = save_fleet(conn, fleet, source=source, replace=replace)
    return ImportSummary(
        path=os.fspath(path),
        format=legacy.format,
        robots=result.robots,
        replaced=result.replaced,
        tables=result.tables + (1 if fleet.robots else 0) + (1 if fleet.selected else 0),
        opaque=result.opaque,
        warnings=fleet.warnings + result.notes,
    )


def format_for(path: str | os.PathLike[str], fmt: str | None) -> Format:
    """``fmt`` if given, else from the file name: ``.gz`` gzip, ``.bin`` binary, else XML."""
    if fmt is not None:
        if fmt not in ("xml", "binary", "gzip"):
            raise ExportError(f"unknown format {fmt!r}: use xml, binary or gzip")
        return fmt  # type: ignore[return-value]
    name = os.fspath(path).lower()
    if name.endswith(".gz"):
        return "gzip"
    if name.endswith(".bin"):
        return "binary"
    return "xml"


def export_bytes(
    engine: Engine,
    fmt: Format,
    *,
    robots: list[str] | None = None,
    select: str | None = None,
) -> bytes:
    """The legacy file's bytes for the store (or ``robots``).

    ``selected_RPD`` is ``select`` if given, else the store's selection.
    """
    with read_connection(engine) as conn:
        fleet = load_fleet(conn, robots or None)
    names = [r.name for r in fleet.robots]
    selected = fleet.selected
    if select is not None:
        if select not in names:
            raise NotFoundError(
                f"cannot select {select!r}: it is not among the exported robots "
                f"({', '.join(map(repr, names[:10])) or 'none'})"
            )
        selected = select
    elif selected is not None and selected not in names:
        raise ExportError(
            f"the store selects {selected!r}, which is not among the exported robots; "
            "pass --select NAME"
        )
    fleet = dataclasses.replace(fleet, selected=selected)
    try:
        doc = fleet_to_document(fleet)
    except CollisionError as e:
        raise ExportError(
            f"table {e.args[0]!r} would be written twice: an opaque table has the name of "
            "a robot's table; remove one of them"
        ) from None
    return encode(doc, fmt)


def export_file(
    engine: Engine,
    out: str | os.PathLike[str],
    *,
    fmt: str | None = None,
    robots: list[str] | None = None,
    select: str | None = None,
) -> Format:
    """Write the legacy file atomically (a failed export leaves no half file)."""
    chosen = format_for(out, fmt)
    try:
        with gc_paused():
            data = export_bytes(engine, chosen, robots=robots, select=select)
    except InputError as e:
        raise e.with_path(out) from None
    atomic_write(out, data)
    return chosen
