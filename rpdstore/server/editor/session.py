"""The editor's login and logout, and its static files."""

from __future__ import annotations

from importlib.resources import files

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, RedirectResponse, Response

from rpdstore.server.auth import COOKIE
from rpdstore.server.editor.pages import Editor

_STATIC = files("rpdstore.server").joinpath("static")


def add_routes(app: FastAPI, ed: Editor) -> None:
    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/static/{name}", include_in_schema=False)
    async def static(name: str) -> Response:
        if name not in ("editor.css", "editor.js"):
            return Response(status_code=404)
        kind = "text/css" if name.endswith(".css") else "text/javascript"
        path = str(_STATIC.joinpath(name))
        return FileResponse(path, media_type=kind, headers={"Cache-Control": "max-age=300"})

    @app.get("/login", include_in_schema=False)
    async def login_page(request: Request, token: str = "") -> Response:
        if token and ed.auth is not None:
            session = ed.auth.login(token)
            if session is not None:
                return _logged_in(session)
            return ed.page(request, "login.html", status=403, error="wrong token")
        return ed.page(request, "login.html", error=None)

    def _logged_in(session: str) -> Response:
        r = RedirectResponse("/?msg=logged+in", status_code=303)
        r.set_cookie(COOKIE, session, httponly=True, samesite="strict", path="/")
        return r

    @app.post("/login", include_in_schema=False)
    async def login(request: Request) -> Response:
        why = ed.foreign(request)
        if why is not None:
            return ed.error_page(request, 403, why)
        if ed.auth is None:
            return ed.error_page(request, 403, "this server is read-only")
        form = await request.form()
        session = ed.auth.login(str(form.get("token", "")))
        if session is None:
            return ed.page(request, "login.html", status=403, error="wrong token")
        return _logged_in(session)

    @app.post("/logout", include_in_schema=False)
    async def logout(request: Request) -> Response:
        _form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        if ed.auth is not None:
            ed.auth.logout(request.cookies.get(COOKIE))
        r = RedirectResponse("/?msg=logged+out", status_code=303)
        r.delete_cookie(COOKIE, path="/")
        return r
