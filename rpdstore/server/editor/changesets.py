"""The editor's changeset pages (reverting one: ``confirm.py``)."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore.errors import RpdstoreError
from rpdstore.server.editor.forms import diff_classes
from rpdstore.server.editor.pages import Editor


def add_routes(app: FastAPI, ed: Editor) -> None:
    @app.get("/changesets/{cs}", include_in_schema=False)
    async def changeset_page(request: Request, cs: int) -> Response:
        try:
            shown = ed.store.show(cs)
        except RpdstoreError as e:
            return ed.error_page(request, 404, str(e))
        lines = diff_classes(shown.diff.lines())
        return ed.page(request, "changeset.html", info=shown.info, lines=lines)
