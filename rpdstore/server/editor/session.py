"""The editor's login and logout, and its static files."""

from __future__ import annotations

from importlib.resources import files

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, Response

from rpdstore.errors import TokenError
from rpdstore.server.auth import COOKIE
from rpdstore.server.editor import people
from rpdstore.server.editor.forms import FieldError, FormError
from rpdstore.server.editor.pages import Editor, set_session

#: The login error about the token (any other is about the name).
WRONG = "wrong token"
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

    def login_form(
        request: Request, status: int = 200, error: str | None = None, **fields: str
    ) -> Response:
        """The login page: a name and the token, then back to ``next`` (a page of this site);
        ``error`` is about the field ``login-name`` or ``login-token`` (wrong token)."""
        about = None if error is None else "token" if error == WRONG else "name"
        ended = ed.auth.sessions.read(request.cookies.get(COOKIE)) if ed.auth else None
        return ed.page(
            request,
            "login.html",
            status=status,
            error=error,
            invalid=None if about is None else FieldError(f"login-{about}", error or ""),
            action="/login",
            replay=[],
            back=None,
            name=fields.get("name", ended.name if ended is not None else ""),
            token=fields.get("token", ""),
            next=people.local_path(fields.get("next"), ""),
        )

    def log_in(request: Request, token: str, name: str, next_page: str | None) -> Response:
        """The session for ``token`` and ``name``, and back to ``next_page``; or the login
        page again, saying why, with what was typed."""
        assert ed.auth is not None
        try:
            clean = people.clean_name(name)
        except FormError as e:
            return login_form(request, 400, str(e), name=name, token=token, next=next_page or "")
        cookie = ed.auth.login(token, clean)
        if cookie is None:
            return login_form(request, 403, WRONG, name=name, next=next_page or "")
        r = ed.done(people.local_path(next_page), "logged in")
        set_session(request, r, cookie)
        return r

    @app.get("/login", include_in_schema=False)
    async def login_page(
        request: Request, token: str = "", name: str | None = None, next: str = ""
    ) -> Response:
        if token and ed.auth is not None:
            if name is not None:  # the whole login in the link
                return log_in(request, token, name, next)
            if ed.auth.login(token, people.ANONYMOUS) is None:
                return login_form(request, 403, WRONG, next=next)
            # The link serve prints holds the token: ask the name, the token kept.
            return login_form(request, token=token, next=next)
        return login_form(request, next=next)

    @app.post("/login", include_in_schema=False)
    async def login(request: Request) -> Response:
        why = ed.foreign(request)
        if why is not None:
            return ed.error_page(request, 403, why)
        if ed.auth is None:
            return ed.error_page(request, 403, "this server is read-only")
        form = await request.form()
        fields = {k: v for k, v in form.items() if isinstance(v, str)}
        return log_in(request, fields.get("token", ""), fields.get("name", ""), fields.get("next"))

    @app.post("/logout", include_in_schema=False)
    async def logout(request: Request) -> Response:
        user = ed.user(request)
        if user is not None:  # no session: nothing to end, no form token to check
            _form, refused = await ed.guard(request)
            if refused is not None:
                return refused
        elif (why := ed.foreign(request)) is not None:
            return ed.error_page(request, 403, why)
        if user is not None and ed.auth is not None:
            try:
                ed.auth.sessions.revoke(user)
            except TokenError as e:
                return ed.error_page(request, 500, f"not logged out: {e}")
        r = ed.done("/", "logged out")
        r.delete_cookie(COOKIE, path="/")
        return r
