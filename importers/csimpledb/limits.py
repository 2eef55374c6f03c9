"""What a legacy file may hold before a reader refuses it (README "Input limits").

Every reader takes a :class:`ReadLimits` and stops with a one-line
:class:`InputError` naming the file, the limit and the option that lifts it as
soon as the file passes one, before the memory for it is spent: a gzip stream
is refused when its inflated bytes pass ``max_size``, a binary table whose
counts would pass ``max_records`` or ``max_cells`` before its records are read.

The defaults let a 20,000-robot fleet through by a wide margin (72 MB of XML,
266,566 tables, 326,565 records, 386,565 cells, largest value under 1 KB) while
bounding what a hostile file can cost: a record costs a reader at most about
100 bytes (a tuple and its strings), a cell 8 (a pointer; equal short strings
are shared), so 2.5 million records and 50 million cells stay within a few
hundred megabytes whatever the file claims.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Final

from rpdstore.errors import InputError

PathArg = str | os.PathLike[str] | None

#: Total bytes of a file's content after decompression.
MAX_SIZE: Final = 1 << 30
#: Records in all of a file's tables together.
MAX_RECORDS: Final = 2_500_000
#: Cells (records times fields) in all of a file's tables together.
MAX_CELLS: Final = 50_000_000
#: Bytes of the largest single value, field name or table name.
MAX_VALUE: Final = 64 << 20


@dataclass(frozen=True, slots=True)
class ReadLimits:
    """The limits one read enforces (see module doc); each has a CLI option of the same name."""

    max_size: int = MAX_SIZE
    max_records: int = MAX_RECORDS
    max_cells: int = MAX_CELLS
    max_value: int = MAX_VALUE

    def exceeded(
        self, path: PathArg, what: str, limit: str, table: str | None = None
    ) -> InputError:
        """The one-line error for passing ``limit`` (a field name): ``what`` says by how much."""
        value = getattr(self, limit)
        option = "--" + limit.replace("_", "-")
        return InputError(
            path,
            f"{what}, over the limit of {value:,} {_UNITS[limit]} ({option} lifts it)",
            table=table,
        )

    def check_size(self, path: PathArg, size: int) -> None:
        if size > self.max_size:
            raise self.exceeded(path, f"holds {size:,} bytes", "max_size")


_UNITS: Final = {
    "max_size": "bytes",
    "max_records": "records",
    "max_cells": "cells",
    "max_value": "bytes per value",
}

DEFAULT: Final = ReadLimits()

#: How a process hands its limits to a reader process it starts (the bulk import's
#: ``rpdstore._reader``): ``max_size=N,max_records=N,...``.
ENV: Final = "RPDSTORE_READ_LIMITS"


def to_env(limits: ReadLimits) -> str:
    """``limits`` as :data:`ENV` holds them."""
    return ",".join(f"{f.name}={getattr(limits, f.name)}" for f in dataclasses.fields(limits))


def _from_env() -> ReadLimits:
    text = os.environ.get(ENV, "")
    if not text:
        return DEFAULT
    names = {f.name for f in dataclasses.fields(ReadLimits)}
    changes = {}
    for part in text.split(","):
        name, _, value = part.partition("=")
        if name in names and value.isdigit():
            changes[name] = int(value)
    return dataclasses.replace(DEFAULT, **changes)


_START: Final = _from_env()  # frozen: a default shared by every context is safe
_current: contextvars.ContextVar[ReadLimits] = contextvars.ContextVar(
    "rpdstore_read_limits", default=_START
)


def current() -> ReadLimits:
    """The limits in force: :data:`DEFAULT` unless a caller chose others with :func:`using`."""
    return _current.get()


@contextlib.contextmanager
def using(limits: ReadLimits | None) -> Iterator[ReadLimits]:
    """Make ``limits`` (None: the ones in force) the default of every read in this block.

    The CLI sets the limits of its options once, around the command, rather than
    threading them through every Store method between it and the readers.
    """
    chosen = limits if limits is not None else current()
    token = _current.set(chosen)
    try:
        yield chosen
    finally:
        _current.reset(token)


def lift(**changes: int) -> contextvars.Token[ReadLimits]:
    """Change some limits in force until ``reset(token)`` (the CLI's options do)."""
    return _current.set(dataclasses.replace(_current.get(), **changes))


def reset(token: contextvars.Token[ReadLimits]) -> None:
    _current.reset(token)


def resolve(limits: ReadLimits | None) -> ReadLimits:
    """``limits`` or, for None, the ones in force."""
    return limits if limits is not None else _current.get()


class Budget:
    """Records and cells counted across all of one file's tables, against its limits."""

    __slots__ = ("cells", "limits", "path", "records")

    def __init__(self, limits: ReadLimits, path: PathArg) -> None:
        self.limits = limits
        self.path = path
        self.records = 0
        self.cells = 0

    def take(self, records: int, fields: int, table: str | None = None) -> None:
        """Count ``records`` records of ``fields`` fields; refuse the file past a limit."""
        self.records += records
        self.cells += records * fields
        lim = self.limits
        if self.records > lim.max_records:
            what = f"{self.records:,} records"
            raise lim.exceeded(self.path, what, "max_records", table)
        if self.cells > lim.max_cells:
            what = f"{self.cells:,} cells"
            raise lim.exceeded(self.path, what, "max_cells", table)

    def value(self, size: int, table: str | None = None) -> None:
        """Refuse a value, field name or table name of ``size`` bytes past ``max_value``."""
        if size > self.limits.max_value:
            what = f"a value of {size:,} bytes"
            raise self.limits.exceeded(self.path, what, "max_value", table)
