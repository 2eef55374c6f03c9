"""How a bulk import reports: a rich progress bar on a terminal, plain lines otherwise."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    DownloadColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeRemainingColumn,
    TransferSpeedColumn,
)
from rich.table import Table

if TYPE_CHECKING:
    from rpdstore.bulk import BulkResult, Failure
    from rpdstore.pipeline import ImportSummary


class ImportReporter:
    """Progress of a bulk import: files, bytes, robots, rate and ETA on a terminal.

    Errors always go to stderr, one line per file; with ``quiet`` nothing else
    is printed.  Off a terminal (a pipe, a log) each file gets its summary line.
    """

    def __init__(self, paths: Sequence[Path], pattern: str, *, quiet: bool) -> None:
        self.quiet = quiet
        self.robots = 0
        self._bar: Progress | None = None
        self._task: TaskID | None = None
        if not quiet and sys.stderr.isatty():
            from rpdstore.bulk import total_bytes

            files, size = total_bytes(paths, pattern)
            self._bar = Progress(
                TextColumn("[bold]{task.fields[robots]:,} robots"),
                BarColumn(),
                TextColumn("{task.fields[done]}/{task.fields[files]} files"),
                DownloadColumn(),
                TransferSpeedColumn(),
                TimeRemainingColumn(),
                console=Console(stderr=True, soft_wrap=True),
                transient=True,
            )
            self._task = self._bar.add_task(
                "import", total=size or 1, robots=0, files=files, done=0
            )
        self._done = 0

    def __enter__(self) -> ImportReporter:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(
        self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._bar is not None:
            self._bar.stop()

    def file_done(self, outcome: ImportSummary | Failure) -> None:
        from rpdstore.bulk import Failure

        if isinstance(outcome, Failure):
            self._echo(f"error: {outcome.error}", err=True)
        else:
            self.robots += outcome.robots
            if not self.quiet and self._bar is None:
                typer.echo(str(outcome))
            for w in outcome.warnings:
                if not self.quiet:
                    self._echo(f"warning: {outcome.path}: {w}", err=True)
        self._done += 1
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, advance=outcome.size, robots=self.robots, done=self._done)

    def _echo(self, line: str, *, err: bool) -> None:
        if self._bar is not None:
            # soft_wrap: an error stays one line, however wide the terminal.
            self._bar.console.print(line, markup=False, highlight=False, soft_wrap=True)
        else:
            typer.echo(line, err=err)

    def summary(self, result: BulkResult) -> None:
        table = Table("files", "count", "robots", "tables", title="import summary")
        for status, (files, robots, tables) in result.totals().items():
            table.add_row(status, str(files), f"{robots:,}", f"{tables:,}")
        Console(soft_wrap=True, width=None if sys.stdout.isatty() else 80).print(table)
