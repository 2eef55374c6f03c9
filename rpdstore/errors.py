"""The errors rpdstore raises on purpose.

Every error a user can cause derives from :class:`RpdstoreError`; ``str()`` of
one is the single line the CLI prints.  Anything else escaping the library is a
bug and keeps its traceback.
"""

from __future__ import annotations

import os
from collections.abc import Sequence


class RpdstoreError(Exception):
    """Root of every error rpdstore raises for bad input or a bad request."""


class InputError(RpdstoreError):
    """A legacy file (or a value headed for one) that cannot be read or written.

    ``str()`` gives ``path:line: table 'name': problem``, leaving out the parts
    that are not known.
    """

    def __init__(
        self,
        path: str | os.PathLike[str] | None,
        problem: str,
        *,
        table: str | None = None,
        line: int | None = None,
    ) -> None:
        self.path = os.fspath(path) if path is not None else None
        self.problem = problem
        self.table = table
        self.line = line
        super().__init__(self._format())

    def _format(self) -> str:
        where = self.path or "<input>"
        if self.line is not None:
            where += f":{self.line}"
        parts = [where]
        if self.table is not None:
            parts.append(f"table {self.table!r}")
        parts.append(self.problem)
        return ": ".join(parts)

    def with_path(self, path: str | os.PathLike[str]) -> InputError:
        """The same error, naming ``path`` (codecs that only see bytes leave it unset)."""
        return InputError(path, self.problem, table=self.table, line=self.line)


class StoreError(RpdstoreError):
    """The store cannot be opened or used as asked (missing, behind head, busy...)."""


class StoreVersionError(StoreError):
    """The store's schema revision is not the one this code expects."""

    def __init__(self, url: str, current: str | None, head: str) -> None:
        self.url = url
        self.current = current
        self.head = head
        have = current or "no revision (empty)"
        super().__init__(
            f"store {url} is at {have}, code expects {head}: run 'rpdstore db upgrade'"
        )


class NotFoundError(RpdstoreError):
    """A robot, module, alias or parameter that the store does not have."""


class ConflictError(RpdstoreError):
    """An import would overwrite something already in the store."""


class ExportError(RpdstoreError):
    """The store's content cannot be written as asked."""


class OutputError(RpdstoreError):
    """An output file that cannot be written."""


class ShapeError(RpdstoreError):
    """A ``shape_2D`` parameter that is not a 2xN matrix."""


class EditError(RpdstoreError):
    """An edit the legacy format (or the store) cannot take: nothing was changed."""


class TokenError(RpdstoreError):
    """The server's write-token file cannot be used (unsafe, unreadable, malformed)."""


class ListenError(RpdstoreError):
    """``rpdstore serve`` cannot listen on ``host``:``port`` (in use, not allowed, no such host).

    ``reason`` is the system's, lower-cased (``address already in use``);
    ``fix``, when there is one, says what to do.
    """

    def __init__(self, host: str, port: int, reason: str, fix: str | None = None) -> None:
        self.host = host
        self.port = port
        self.reason = reason
        self.fix = fix
        shown = f"[{host}]" if ":" in host else host
        super().__init__(f"cannot listen on {shown}:{port}: {reason}" + (f"; {fix}" if fix else ""))


class UsageError(RpdstoreError):
    """A request that cannot be answered as asked (an ambiguous key, a bad joint...)."""


class StaleError(ConflictError):
    """A write based on an older revision than the store's: somebody else saved first.

    ``robot`` names the robot whose revision moved (None: the store's own);
    ``expected`` is the revision the writer had seen, ``current`` the one now.
    """

    def __init__(self, robot: str | None, expected: int, current: int) -> None:
        self.robot = robot
        self.expected = expected
        self.current = current
        what = f"robot {robot!r}" if robot is not None else "the store"
        super().__init__(
            f"{what} changed since revision {expected} (now {current}): "
            "reload it and apply your change again"
        )


class SectionNeededError(EditError):
    """A key to set that the settings text lacks, with no section saying where it goes.

    Added before the first ``[section]``, MRPT would read it as a key of no
    section, which is seldom where the module looks.  ``table`` names the
    settings table (None: a bare text), ``sections`` the sections the text has.
    """

    def __init__(self, table: str | None, key: str, sections: Sequence[str]) -> None:
        self.table = table
        self.key = key
        self.sections = tuple(sections)
        where = f"settings table {table!r}" if table is not None else "the settings text"
        shown = ", ".join(repr(s) for s in self.sections[:10])
        more = f" and {len(self.sections) - 10} more" if len(self.sections) > 10 else ""
        super().__init__(
            f"{where} has no key {key!r}: say where to add it with --section NAME "
            f"(its sections: {shown}{more}) or --section '' (before any section)"
        )


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM stopped a command; the message says what was kept.

    Raised by calls that commit in steps (a bulk import or a sync: one
    transaction per file), so the user learns which steps are in the store.
    A KeyboardInterrupt, not an RpdstoreError: code that handles rpdstore's
    errors must not swallow a Ctrl-C.  Exit 130 (143 after SIGTERM) in the CLI.
    """


def _names(what: str, names: Sequence[str], limit: int = 5) -> str:
    """``robots 'A', 'B' and 3 more`` (``what`` plural), for one-line messages."""
    if not names:
        return f"no {what}"
    shown = ", ".join(repr(n) for n in names[:limit])
    more = f" and {len(names) - limit} more" if len(names) > limit else ""
    return f"{what} {shown}{more}"


class EditedLinkedFileError(ConflictError):
    """``export --per-robot`` over deployment files edited since their last sync."""

    def __init__(self, paths: Sequence[str]) -> None:
        self.paths = tuple(paths)
        super().__init__(
            f"{_names('files', self.paths)} linked for sync changed since the last sync: "
            "exporting would lose those edits; run 'rpdstore sync' on them first, or pass "
            "--force to overwrite them"
        )


class LinkedFileError(ConflictError):
    """An export over a legacy file the store is linked to for sync, without ``force``.

    Sync would read the exported content as the file's own edits (robots left
    out of the export as removed from the file), so it takes ``--force``, after
    which the link follows what was exported.
    """

    def __init__(self, path: str, robots: Sequence[str], changeset: int) -> None:
        self.path = path
        self.robots = tuple(robots)
        self.changeset = changeset
        super().__init__(
            f"{path} is linked to the store for sync ({_names('robots', self.robots)}, "
            f"synced at changeset {changeset}): pass --force to overwrite it, and the "
            "link then follows the exported file"
        )


class RemovalError(ConflictError):
    """A sync that would remove robots from the store or from a file, without ``force``.

    ``from_store``: robots gone from the file that the store would lose;
    ``from_file``: robots gone from the store that the file would lose.
    """

    def __init__(self, path: str, from_store: Sequence[str], from_file: Sequence[str]) -> None:
        self.path = path
        self.from_store = tuple(from_store)
        self.from_file = tuple(from_file)
        super().__init__(
            f"{path}: {self.plan(self.from_store, self.from_file)}: nothing changed; "
            "see the plan with --dry-run, and pass --force to remove them"
        )

    @staticmethod
    def plan(from_store: Sequence[str], from_file: Sequence[str]) -> str:
        """``would remove 1 robot from the store ('B', gone from the file) and ...``."""
        parts = []
        for names, where, gone in (
            (from_store, "the store", "the file"),
            (from_file, "the file", "the store"),
        ):
            if names:
                n = len(names)
                shown = _names("", names).strip()
                parts.append(
                    f"{n} robot{'s' if n != 1 else ''} from {where} ({shown}, gone from {gone})"
                )
        return "would remove " + " and ".join(parts)
