"""The editor's changeset pages and revert."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore.errors import RpdstoreError
from rpdstore.server.editor.forms import diff_classes
from rpdstore.server.editor.pages import Editor
from rpdstore.server.writes import reverted


def add_routes(app: FastAPI, ed: Editor) -> None:
    @app.get("/changesets/{cs}", include_in_schema=False)
    async def changeset_page(request: Request, cs: int) -> Response:
        try:
            shown = ed.store.show(cs)
        except RpdstoreError as e:
            return ed.error_page(request, 404, str(e))
        lines = diff_classes(shown.diff.lines())
        return ed.page(request, "changeset.html", info=shown.info, lines=lines)

    @app.post("/changesets/{cs}/revert", include_in_schema=False)
    async def revert(request: Request, cs: int) -> Response:
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        back = form.get("back", "/")
        if not back.startswith("/") or back.startswith("//"):
            back = "/"
        try:
            r = await ed.write(
                lambda: reverted(
                    ed.store.revert(
                        cs,
                        force=form.get("force") == "1",
                        actor=ed.actor(request),
                        message=ed.reason(form),
                    )
                )
            )
        except RpdstoreError as e:
            return ed.error_page(request, 409, str(e))
        return ed.done(back, f"changeset {cs} reverted" if r.changeset else "nothing to revert")
