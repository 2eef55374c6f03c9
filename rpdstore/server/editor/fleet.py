"""The editor's fleet page: the robots, counts by model and device type, add a robot."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore.errors import RpdstoreError
from rpdstore.server.editor.pages import Editor, robot_url


def add_routes(app: FastAPI, ed: Editor) -> None:
    @app.get("/", include_in_schema=False)
    async def fleet(request: Request, q: str = "") -> Response:
        view = ed.store.fleet_view(q)
        return ed.page(request, "fleet.html", fleet=view, q=q, add={})

    @app.post("/robots", include_in_schema=False)
    async def add_robot(request: Request) -> Response:
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        name = form.get("name", "").strip()
        source = form.get("copy_of", "").strip()
        try:
            if source:
                await ed.write(
                    lambda: ed.store.copy_robot(
                        source, name, actor=ed.actor(request), message=ed.reason(form)
                    )
                )
            else:
                await ed.write(
                    lambda: ed.store.add_robot(
                        name, actor=ed.actor(request), message=ed.reason(form)
                    )
                )
        except RpdstoreError as e:
            return ed.page(
                request,
                "fleet.html",
                status=400,
                fleet=ed.store.fleet_view(),
                q="",
                error=str(e),
                add={"name": name, "copy_of": source},
            )
        return ed.done(robot_url(name), f"robot {name} added")
