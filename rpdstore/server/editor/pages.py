"""The editor's pages: rendering (templates, security headers), the checks every POST passes."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any
from urllib.parse import quote, urlencode

import jinja2
from fastapi import Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from rpdstore import devices
from rpdstore.errors import StaleError
from rpdstore.server import svg
from rpdstore.server.auth import COOKIE, Auth, same
from rpdstore.server.editor.forms import (
    Pending,
    diff_classes,
    diff_lines,
    fields_of,
    params_text,
)
from rpdstore.store import Edited, Store
from rpdstore.view import RobotView

ACTOR = "editor"
#: The longest message a save keeps (longer ones are cut).
MAX_MESSAGE = 500
HEADERS = {
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        "form-action 'self'; frame-ancestors 'none'; base-uri 'none'"
    ),
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "X-Frame-Options": "DENY",
    "Cache-Control": "no-store",
}


def _changeset_id(text: str) -> int | None:
    return int(text) if text.isascii() and text.isdigit() and len(text) < 19 else None


def robot_url(name: str) -> str:
    return "/robots/" + quote(name, safe="")


class Editor:
    def __init__(self, store: Store, auth: Auth | None) -> None:
        self.store = store
        self.auth = auth
        self.env = jinja2.Environment(
            loader=jinja2.PackageLoader("rpdstore.server", "templates"),
            autoescape=jinja2.select_autoescape(default=True),
            trim_blocks=True,
            lstrip_blocks=True,
        )
        self.env.globals["robot_url"] = robot_url
        self.env.filters["urlq"] = lambda s: quote(str(s), safe="")

    # -- rendering -----------------------------------------------------------------------

    def session(self, request: Request) -> str | None:
        """The form token of the request's session (None: not logged in)."""
        return None if self.auth is None else self.auth.csrf(request.cookies.get(COOKIE))

    def page(
        self, request: Request, template: str, status: int = 200, **context: Any
    ) -> HTMLResponse:
        csrf = self.session(request)
        html = self.env.get_template(template).render(
            csrf=csrf or "",
            logged_in=csrf is not None,
            writable=self.auth is not None,
            message=request.query_params.get("msg", ""),
            message_changeset=_changeset_id(request.query_params.get("cs", "")),
            **context,
        )
        return HTMLResponse(html, status_code=status, headers=HEADERS)

    def error_page(self, request: Request, status: int, message: str) -> HTMLResponse:
        return self.page(request, "error.html", status=status, error=message)

    def robot_page(
        self,
        request: Request,
        view: RobotView,
        *,
        status: int = 200,
        pending: Pending | None = None,
        conflict: dict[str, Any] | None = None,
        error: str | None = None,
        preview: svg.Marker | None = None,
    ) -> HTMLResponse:
        pending = pending or Pending()
        settings: list[dict[str, Any]] = []
        for s in view.settings:
            text = pending.settings.get((s.module, s.alias), s.config)
            settings.append(
                {
                    "module": s.module,
                    "alias": s.alias,
                    "config": text,
                    "fields": fields_of(text),
                    "changed": text != s.config,
                    "diff": diff_lines(s.config, text, "stored", "yours")
                    if text != s.config
                    else [],
                }
            )
        existing = {(s.module, s.alias) for s in view.settings}
        new_table = pending.new_table or {}
        if (new_table.get("module", ""), new_table.get("alias", "")) in existing:
            new_table = {}
        modules: dict[str, list[dict[str, Any]]] = {}
        for item in settings:
            modules.setdefault(item["module"], []).append(item)
        params = (
            pending.params
            if pending.params is not None
            else [(p.name, p.value) for p in view.params]
        )
        stored_params = [(p.name, p.value) for p in view.params]
        return self.page(
            request,
            "robot.html",
            status=status,
            view=view,
            model=next((v for n, v in stored_params if n.lower() == "model"), ""),
            params=params,
            params_diff=diff_lines(
                params_text(stored_params), params_text(params), "stored", "yours"
            )
            if pending.params is not None
            else [],
            modules=modules,
            svg=svg.top_view(view, preview),
            history=self.store.history(view.name)[:50],
            bases=[d for d in view.devices if d.chaining],
            joints=devices.JOINTS,
            sensor=pending.sensor or {},
            new_table=new_table,
            rev=view.revision if pending.rev is None else pending.rev,
            conflict=conflict,
            error=error,
        )

    # -- who and why ---------------------------------------------------------------------

    def actor(self, request: Request) -> str:
        """Who saves: the changesets' ``actor`` for a request of this session."""
        return ACTOR

    @staticmethod
    def reason(form: dict[str, str]) -> str | None:
        """The message typed with a save (None: the store writes what was done)."""
        text = " ".join(form.get("message", "").split())
        return text[:MAX_MESSAGE] or None

    # -- the checks every POST passes ----------------------------------------------------

    def foreign(self, request: Request) -> str | None:
        """Why a POST does not come from this server's own pages (None: it does)."""
        site = request.headers.get("sec-fetch-site")
        if site is not None and site not in ("same-origin", "none"):
            return f"cross-site request refused (Sec-Fetch-Site: {site})"
        origin = request.headers.get("origin")
        own = f"{request.url.scheme}://{request.headers.get('host', '')}"
        if origin is not None and origin != own:
            return f"cross-origin request refused (Origin: {origin})"
        return None

    async def guard(self, request: Request) -> tuple[dict[str, str], Response | None]:
        """The form, or a refusal: foreign origin 403, no session 303 to login, bad token 403."""
        why = self.foreign(request)
        if why is not None:
            return {}, self.error_page(request, 403, why)
        if self.auth is None:
            return {}, self.error_page(request, 403, "this server is read-only")
        csrf = self.session(request)
        if csrf is None:
            return {}, RedirectResponse("/login?msg=log+in+to+edit", status_code=303)
        form = {k: v for k, v in (await request.form()).multi_items() if isinstance(v, str)}
        if not same(form.get("csrf", ""), csrf):
            return {}, self.error_page(request, 403, "the form token is missing or wrong")
        return form, None

    # -- writing ---------------------------------------------------------------------------

    async def write(self, run: Callable[[], Edited]) -> Edited:
        self.store.engine(write=True)  # switch engines on the event loop, not in a thread
        return await run_in_threadpool(run)

    # -- answers ---------------------------------------------------------------------------

    @staticmethod
    def done(url: str, msg: str, changeset: int | None = None) -> RedirectResponse:
        """303 to ``url`` with a banner; ``changeset``: what the action wrote (the banner
        links it, and offers its undo: a revert)."""
        query = {"msg": msg} if changeset is None else {"msg": msg, "cs": str(changeset)}
        sep = "&" if "?" in url else "?"  # a url with a query (the fleet's filter) keeps it
        return RedirectResponse(f"{url}{sep}{urlencode(query)}", status_code=303)

    def conflict_of(self, robot: str, e: StaleError) -> dict[str, Any]:
        """What the conflict banner shows: who saved ``robot`` meanwhile, and what."""
        by = self.store.history(robot)[:1]
        lines = self.store.show(e.current).diff.lines() if e.current else []
        return {
            "expected": e.expected,
            "current": e.current,
            "by": by[0] if by and by[0].id == e.current else None,
            "diff": diff_classes(lines[:60]),
            "more": max(0, len(lines) - 60),
        }
