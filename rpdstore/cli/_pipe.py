"""A reader that stops early (``rpdstore robots | head -1``) costs only the rest of the output.

Python ignores SIGPIPE, so writing to a pipe whose reader has gone raises
BrokenPipeError: Typer turned that into exit 1 in the middle of the command, and
Python's last flush at exit into a message on stderr.  Instead, at the first
broken write standard output is pointed at the null device (Python's own advice,
"Note on SIGPIPE" in the signal module's documentation): what is left of the
output goes nowhere, and the command ends as it would have with the reader still
there: its work done, its exit code its own.
"""

from __future__ import annotations

import os
from typing import Any, TextIO


class ReaderMayLeave:
    """``sys.stdout`` for the CLI: once its reader is gone, output is discarded."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._discard()
            return len(text)

    def writelines(self, lines: Any) -> None:
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._discard()

    def _discard(self) -> None:
        # The descriptor, not the object: what the stream still buffers is flushed
        # later (here, or by Python at exit) into the null device, not the pipe.
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, self._stream.fileno())
        finally:
            os.close(devnull)

    def __getattr__(self, name: str) -> Any:  # isatty, encoding, buffer, fileno...
        return getattr(self._stream, name)
