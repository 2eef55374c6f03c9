"""The editor's changeset pages (reverting one: ``confirm.py``)."""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore.diff import Change
from rpdstore.errors import RpdstoreError
from rpdstore.server.editor.fleet_history import filtering
from rpdstore.server.editor.forms import diff_classes
from rpdstore.server.editor.pages import Editor
from rpdstore.table_diff import TableDiff

#: Robots of a changeset shown per page of it (an import may touch 20,000).
ROBOTS_PER_PART = 25
#: Records of one table shown at most.
MAX_ROWS = 500


@dataclass(frozen=True, slots=True)
class Entry:
    """One change as the changeset page draws it."""

    change: Change
    text: str | None  # a settings text added or removed: its content
    patch: list[tuple[str, str]]  # a text changed: its diff lines with their css classes
    table: TableDiff | None  # a table: record by record


def entry(c: Change) -> Entry:
    text = None
    if c.what == "settings" and c.kind != "changed":
        value = c.after if c.kind == "added" else c.before
        text = value if isinstance(value, str) else None
    return Entry(c, text, diff_classes(c.patch.splitlines()), c.table)


def _part(text: str | None) -> int:
    return int(text) if text and text.isascii() and text.isdigit() and len(text) < 9 else 1


def add_routes(app: FastAPI, ed: Editor) -> None:
    @app.get("/changesets/{cs}", include_in_schema=False)
    async def changeset_page(request: Request, cs: int) -> Response:
        params = request.query_params
        f = filtering(params)
        part = max(_part(params.get("part")), 1)
        # ?robot= shows that robot's part of the changeset (&all=1: every robot's)
        everything = params.get("all") == "1"
        try:
            view = ed.store.changeset_view(
                cs,
                f.where,
                offset=(part - 1) * ROBOTS_PER_PART,
                limit=ROBOTS_PER_PART,
                only=None if everything else f.where.robot,
            )
        except RpdstoreError as e:
            return ed.error_page(request, 404, str(e))
        diff = view.shown.diff
        return ed.page(
            request,
            "changeset.html",
            info=view.shown.info,
            view=view,
            f=f,
            part=part,
            everything=everything or f.where.robot is None,
            parts=-(-view.robots // ROBOTS_PER_PART),
            robots=[(r, [entry(c) for c in r.changes]) for r in diff.robots],
            tables=[entry(c) for c in diff.tables],
            selected=diff.selected,
            max_rows=MAX_ROWS,
        )
