"""The editor's pages: rendering (templates, security headers, the banner), who is editing,
the checks every POST passes (and the login that replays a POST whose session had ended)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any
from urllib.parse import quote, unquote, urlencode

import jinja2
from fastapi import Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from rpdstore import devices
from rpdstore.errors import StaleError
from rpdstore.server import svg
from rpdstore.server.auth import COOKIE, FLASH_COOKIE, Auth, same
from rpdstore.server.editor import people
from rpdstore.server.editor.forms import (
    FieldError,
    FormError,
    Pending,
    diff_classes,
    diff_lines,
    field_error,
    fields_of,
    form_number,
    params_text,
)
from rpdstore.server.sessions import FLASH_LIFETIME, LIFETIME, Flash, Session
from rpdstore.store import Edited, Store
from rpdstore.view import RobotView

#: The fields of a login sent together with a form to replay (named apart from any form's).
LOGIN_TOKEN, LOGIN_NAME = "login_token", "login_name"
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


class _Compiled(jinja2.BytecodeCache):
    """The templates compiled once per process, not once per app (tests build many)."""

    def __init__(self) -> None:
        self._code: dict[str, bytes] = {}

    def load_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
        code = self._code.get(bucket.key)
        if code is not None:
            bucket.bytecode_from_string(code)

    def dump_bytecode(self, bucket: jinja2.bccache.Bucket) -> None:
        self._code[bucket.key] = bucket.bytecode_to_string()


_COMPILED = _Compiled()


def robot_url(name: str) -> str:
    return "/robots/" + quote(name, safe="")


def set_session(request: Request, response: Response, cookie: str) -> None:
    """Give the browser the session ``cookie``: script-proof, never sent by other sites."""
    response.set_cookie(
        COOKIE,
        cookie,
        max_age=LIFETIME,
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
        path="/",
    )


def _here(request: Request) -> str:
    """This page's address without its banner: where a login returns to."""
    query = [(k, v) for k, v in request.query_params.multi_items() if k not in ("msg", "cs")]
    path = people.target_of(request).partition("?")[0]
    if path == "/login":
        return "/"
    return path + ("?" + urlencode(query) if query else "")


class Editor:
    def __init__(self, store: Store, auth: Auth | None) -> None:
        self.store = store
        self.auth = auth
        self.env = jinja2.Environment(
            loader=jinja2.PackageLoader("rpdstore.server", "templates"),
            autoescape=jinja2.select_autoescape(default=True),
            trim_blocks=True,
            lstrip_blocks=True,
            bytecode_cache=_COMPILED,
        )
        self.env.globals["robot_url"] = robot_url
        self.env.filters["urlq"] = lambda s: quote(str(s), safe="")

    # -- rendering -----------------------------------------------------------------------

    def user(self, request: Request) -> Session | None:
        """The request's live session (None: not logged in, ended or logged out)."""
        if self.auth is None:
            return None
        try:  # checked once per request (the revoked list may be a file)
            user: Session | None = request.state.editor_session
        except AttributeError:
            user = self.auth.sessions.live(request.cookies.get(COOKIE))
            request.state.editor_session = user
        return user

    def session(self, request: Request) -> str | None:
        """The form token of the request's session (None: not logged in)."""
        user = self.user(request)
        return None if user is None or self.auth is None else self.auth.sessions.csrf(user)

    def page(
        self, request: Request, template: str, status: int = 200, **context: Any
    ) -> HTMLResponse:
        user = self.user(request)
        csrf = self.session(request)
        message, changeset, flash = self._banner(request)
        html = self.env.get_template(template).render(
            csrf=csrf or "",
            logged_in=csrf is not None,
            user_name=user.name if user is not None else "",
            writable=self.auth is not None,
            here=_here(request),
            message=message,
            message_changeset=changeset,
            **context,
        )
        r = HTMLResponse(html, status_code=status, headers=HEADERS)
        if flash:
            r.delete_cookie(FLASH_COOKIE, path="/")  # shown once
        if user is not None and self.auth is not None:
            renewed = self.auth.sessions.refreshed(user)
            if renewed is not None:  # seen now: the idle time starts again
                set_session(request, r, renewed)
        return r

    def _banner(self, request: Request) -> tuple[str, int | None, bool]:
        """The banner's text and changeset, if the server chose them for this very page,
        and whether there was one: ``?msg=`` and ``&cs=`` alone show nothing."""
        if self.auth is None:
            return "", None, False
        flash = self.auth.sessions.flash_of(request.cookies.get(FLASH_COOKIE))
        if flash is None or unquote(flash.path) != request.url.path:
            return "", None, False
        msg = request.query_params.get("msg", "")
        cs = form_number(request.query_params.get("cs", ""))
        if (msg, cs) != (flash.message, flash.changeset):
            return "", None, False
        return flash.message, flash.changeset, True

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
        error: str | Exception | None = None,
        form: Mapping[str, str] | None = None,
        preview: svg.Marker | None = None,
    ) -> HTMLResponse:
        """``error``: why the ``form`` posted was refused, shown as a banner and, where
        it is about one field, next to that field too."""
        pending = pending or Pending()
        invalid = None
        if isinstance(error, Exception) and form is not None:
            kind = request.url.path.rsplit("/", 1)[-1]
            tables = {(s.module, s.alias) for s in view.settings}
            invalid = field_error(kind, form, error, tables)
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
            **self.top_view(request, view, preview),
            history=self.store.history(view.name)[:50],
            bases=[d for d in view.devices if d.chaining],
            joints=devices.JOINTS,
            sensor=pending.sensor or {},
            new_table=new_table,
            rev=view.revision if pending.rev is None else pending.rev,
            conflict=conflict,
            error=None if error is None else str(error),
            invalid=invalid,
        )

    @staticmethod
    def top_view(request: Request, view: RobotView, preview: svg.Marker | None) -> dict[str, Any]:
        """The top view (``?zoom=&cx=&cy=`` picks its window) and its zoom links."""
        url = robot_url(view.name)
        scene = svg.scene_of(view, preview, svg.window_of(request.query_params))
        return {"svg": svg.render(scene, url), "zoom_links": svg.zoom_links(scene, url)}

    # -- who and why ---------------------------------------------------------------------

    def actor(self, request: Request) -> str:
        """Who saves: the changesets' ``actor``, the name given at this session's login."""
        user = self.user(request)
        return user.name if user is not None else people.ANONYMOUS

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

    def same_origin(self, request: Request) -> bool:
        """Whether the browser vouches that a POST comes from this server's pages.

        :meth:`foreign` lets a request with neither header through (old browsers,
        clients that are not browsers); that is enough where a session's form token
        is also checked, not to keep a form for replay after a login."""
        if request.headers.get("sec-fetch-site") == "same-origin":
            return True
        origin = request.headers.get("origin")
        return (
            origin is not None
            and origin == f"{request.url.scheme}://{request.headers.get('host', '')}"
        )

    async def guard(self, request: Request) -> tuple[dict[str, str], Response | None]:
        """The form, or a refusal: foreign origin 403, bad form token 403, and for no live
        session the login page holding the form, which it sends again (:meth:`relogin`)."""
        why = self.foreign(request)
        if why is not None:
            return {}, self.error_page(request, 403, why)
        if self.auth is None:
            return {}, self.error_page(request, 403, "this server is read-only")
        items = [(k, v) for k, v in (await request.form()).multi_items() if isinstance(v, str)]
        form = {k: v for k, v in items if k not in (LOGIN_TOKEN, LOGIN_NAME)}
        csrf = self.session(request)
        if csrf is None:
            return {}, self.relogin(request, items)
        # A form sent again with the token after a login (see relogin): the token
        # proves more than a form token does, and the old form token is stale.
        again = dict(items).get(LOGIN_TOKEN, "")
        if not (same(form.get("csrf", ""), csrf) or same(again, self.auth.token)):
            return {}, self.error_page(request, 403, "the form token is missing or wrong")
        return form, None

    def relogin(self, request: Request, items: list[tuple[str, str]]) -> Response:
        """A POST without a live session: nothing is lost.

        Without the token: the login page, holding every field sent (hidden,
        escaped) and sending them back to the same address with the token and
        a name.  With the right token: a new session, and a 307 to the same
        address, which makes the browser send the same form again, now with the
        session; the route then saves it (under the form's revision, so a
        robot saved meanwhile gives the conflict page with everything typed)."""
        assert self.auth is not None
        given = dict(items)
        token = given.get(LOGIN_TOKEN)
        ended = self.auth.sessions.read(request.cookies.get(COOKIE))
        name = given.get(LOGIN_NAME, ended.name if ended is not None else "")
        error = about = None  # about: the field the error is about
        if token is not None:
            try:
                clean = people.clean_name(name)
            except FormError as e:
                error, about = str(e), "login-name"
            else:
                cookie = self.auth.login(token, clean)
                if cookie is not None:
                    again = RedirectResponse(people.target_of(request), status_code=307)
                    set_session(request, again, cookie)
                    return again
                error, about = "wrong token", "login-token"
        elif ended is not None:
            error = "your session has ended: log in again to save"
        # Kept for replay only when the browser says the form is this site's own: a
        # page elsewhere must not be able to fill the login page with its edit (an
        # old browser that sends neither header gets the plain login page).
        kept = (
            [(k, v) for k, v in items if k not in ("csrf", LOGIN_TOKEN, LOGIN_NAME)]
            if self.same_origin(request)
            else []
        )
        page = self.page(
            request,
            "login.html",
            status=401,
            error=error or "log in to save",
            invalid=None if about is None else FieldError(about, error or ""),
            action=people.target_of(request),
            replay=kept,
            name=name,
            token="",
            back=people.referer_path(request),
            next="",
        )
        page.headers["WWW-Authenticate"] = 'Bearer realm="rpdstore editor"'
        return page

    # -- writing ---------------------------------------------------------------------------

    async def write(self, run: Callable[[], Edited]) -> Edited:
        self.store.engine(write=True)  # switch engines on the event loop, not in a thread
        return await run_in_threadpool(run)

    # -- answers ---------------------------------------------------------------------------

    def done(self, url: str, msg: str, changeset: int | None = None) -> RedirectResponse:
        """303 to ``url`` with a banner; ``changeset``: what the action wrote (the banner
        links it, and offers its undo: a revert).  The address carries the text and a
        signed cookie vouches for it: the page shows it only if both agree."""
        query = {"msg": msg} if changeset is None else {"msg": msg, "cs": str(changeset)}
        r = RedirectResponse(
            f"{url}{'&' if '?' in url else '?'}{urlencode(query)}", status_code=303
        )
        if self.auth is not None:
            flash = self.auth.sessions.flash(Flash(url.partition("?")[0], msg, changeset))
            r.set_cookie(
                FLASH_COOKIE,
                flash,
                max_age=FLASH_LIFETIME,
                httponly=True,
                samesite="strict",
                path="/",
            )
        return r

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
