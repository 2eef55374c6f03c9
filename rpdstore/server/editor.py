"""The visual RPD editor at ``/``: server-rendered pages that work with plain forms.

Pages: the fleet (filter, counts by model and device type, add a robot), a
robot (parameters, settings by module and alias, a top view with its
devices, add a sensor, copy/rename/remove, its history with revert), a
changeset, and the login.  Every change goes through a preview of its diff
first, then saves as one changeset guarded by the robot's revision: an
editor whose robot was saved meanwhile by somebody else gets a conflict
banner with their change and keeps everything typed.  A small script
(``static/editor.js``) only moves the device preview while a sensor form is
filled in; without it the Preview button draws the same.

Every POST passes :meth:`Editor.guard`: a same-origin request (``Sec-Fetch-Site``
and ``Origin``), a live session (cookie ``SameSite=Strict``, ``HttpOnly``)
and the session's form token.  Pages carry a Content-Security-Policy that
allows nothing from elsewhere.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib.resources import files
from typing import Any
from urllib.parse import quote, urlencode

import jinja2
from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse, Response

from rpdstore import devices, ini
from rpdstore.db.timeline import Expect
from rpdstore.edit import NewDevice
from rpdstore.errors import NotFoundError, RpdstoreError, StaleError
from rpdstore.ini_edit import set_ini_value
from rpdstore.server import svg
from rpdstore.server.auth import COOKIE, Auth, same
from rpdstore.server.writes import exactly, reverted
from rpdstore.store import Edited, Store
from rpdstore.view import RobotView

ACTOR = "editor"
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
_STATIC = files("rpdstore.server").joinpath("static")
_NUMBER = re.compile(r"-?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][-+]?\d+)?")
_BOOLS = {"true": "false", "false": "true", "yes": "no", "no": "yes", "on": "off", "off": "on"}


def robot_url(name: str) -> str:
    return "/robots/" + quote(name, safe="")


@dataclass(frozen=True, slots=True)
class Field:
    """One key of a settings table as a typed form field."""

    name: str  # form field name: f<line>
    section: str
    key: str
    value: str
    kind: str  # number, bool or text
    choices: tuple[str, ...] = ()


def fields_of(config: str) -> list[Field]:
    out = []
    for e in ini.entries(config):
        value = e.value
        kind, choices = "text", ()  # type: tuple[str, tuple[str, ...]]
        if e.number is not None and _NUMBER.fullmatch(value.strip()):
            kind = "number"
        elif value.strip().lower() in _BOOLS:
            other = _BOOLS[value.strip().lower()]
            other = (
                other.upper() if value.isupper() else other.title() if value.istitle() else other
            )
            kind, choices = "bool", (value, other)
        out.append(Field(f"f{e.line}", e.section, e.key, value, kind, choices))
    return out


def apply_fields(shown: str, raw: str, form: Mapping[str, str]) -> str:
    """The text to save: the raw text as submitted, with every typed field that
    differs from the text the fields were drawn from set on top of it."""
    text = raw
    for f in fields_of(shown):
        value = form.get(f.name)
        if value is not None and value != f.value:
            text = set_ini_value(text, f.section, f.key, value)
    return text


def line_ends(text: str, crlf: bool) -> str:
    """A text from a form with the line ends it had: browsers send every line break
    of a form as CRLF (HTML's form encoding), so LF texts would turn CRLF on save.
    ``crlf``: the stored text had CRLF (a hidden flag, which no browser rewrites)."""
    lf = text.replace("\r\n", "\n")
    return lf.replace("\n", "\r\n") if crlf else lf


def diff_lines(a: str, b: str, a_name: str, b_name: str) -> list[tuple[str, str]]:
    """A unified diff as (css class, line) pairs; empty when equal."""
    out = []
    for line in difflib.unified_diff(
        a.splitlines(), b.splitlines(), a_name, b_name, lineterm="", n=2
    ):
        cls = "hunk" if line.startswith("@@") else "meta" if line[:3] in ("---", "+++") else ""
        if not cls:
            cls = "add" if line.startswith("+") else "del" if line.startswith("-") else "ctx"
        out.append((cls, line))
    return out


def diff_classes(lines: Sequence[str]) -> list[tuple[str, str]]:
    """Lines of a store diff (``rpdstore diff``), each with its css class."""
    return [(_sign(x.lstrip()), x) for x in lines]


def _sign(x: str) -> str:
    if x.startswith(("+++", "---")):
        return "meta"
    return "add" if x.startswith("+") else "del" if x.startswith("-") else "ctx"


def params_text(params: Sequence[tuple[str, str]]) -> str:
    return "".join(f"{n} = {v}\n" for n, v in params)


@dataclass
class Pending:
    """What a robot page shows in place of the stored values: a preview or a conflict."""

    params: list[tuple[str, str]] | None = None
    settings: dict[tuple[str, str], str] = field(default_factory=dict)
    sensor: dict[str, str] | None = None
    new_table: dict[str, str] | None = None  # the "add a settings table" form, as typed
    #: The revision the forms carry: the one the editor started from, until a save
    #: succeeds or a conflict was shown (None: the robot's current one).
    rev: int | None = None


def _float(form: Mapping[str, str], key: str) -> float:
    text = form.get(key, "").strip()
    if not text:
        return 0.0
    try:
        x = float(text)
    except ValueError:
        raise _FormError(f"{key} {text!r} is not a number") from None
    if not math.isfinite(x):
        raise _FormError(f"{key} {text!r} is not a finite number")
    return x


def _int(form: Mapping[str, str], key: str) -> int | None:
    text = form.get(key, "").strip()
    if not text:
        return None
    if not (text.isascii() and text.isdigit()) or int(text) > devices.MAX_ID:
        raise _FormError(f"{key} {text!r} is not a device id")
    return int(text)


class _FormError(Exception):
    """A form value that cannot be read: one line."""


def sensor_device(form: Mapping[str, str]) -> NewDevice:
    return NewDevice(
        type=form.get("type", "").strip(),
        x=_float(form, "x"),
        y=_float(form, "y"),
        z=_float(form, "z"),
        yaw=_float(form, "yaw"),
        pitch=_float(form, "pitch"),
        roll=_float(form, "roll"),
        base=_int(form, "base"),
        chaining=form.get("chaining") == "1",
        joint=form.get("joint") or None,
        module=form.get("module", "").strip() or None,
        alias=(form.get("alias", "").strip() or "0") if form.get("module", "").strip() else None,
        id=_int(form, "id"),
    )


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


def add_editor_routes(app: FastAPI, store: Store, auth: Auth | None) -> None:
    ed = Editor(store, auth)

    def done(url: str, msg: str) -> RedirectResponse:
        return RedirectResponse(f"{url}?{urlencode({'msg': msg})}", status_code=303)

    def conflict_of(robot: str, e: StaleError) -> dict[str, Any]:
        by = store.history(robot)[:1]
        lines = store.show(e.current).diff.lines() if e.current else []
        return {
            "expected": e.expected,
            "current": e.current,
            "by": by[0] if by and by[0].id == e.current else None,
            "diff": diff_classes(lines[:60]),
            "more": max(0, len(lines) - 60),
        }

    @app.get("/", include_in_schema=False)
    async def fleet(request: Request, q: str = "") -> Response:
        view = store.fleet_view(q)
        return ed.page(request, "fleet.html", fleet=view, q=q, add={})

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
        if token and auth is not None:
            session = auth.login(token)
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
        if auth is None:
            return ed.error_page(request, 403, "this server is read-only")
        form = await request.form()
        session = auth.login(str(form.get("token", "")))
        if session is None:
            return ed.page(request, "login.html", status=403, error="wrong token")
        return _logged_in(session)

    @app.post("/logout", include_in_schema=False)
    async def logout(request: Request) -> Response:
        _form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        if auth is not None:
            auth.logout(request.cookies.get(COOKIE))
        r = RedirectResponse("/?msg=logged+out", status_code=303)
        r.delete_cookie(COOKIE, path="/")
        return r

    @app.get("/robots/{robot:rpath}", include_in_schema=False)
    async def robot_page(request: Request, robot: str) -> Response:
        try:
            view = store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        return ed.robot_page(request, view)

    @app.get("/changesets/{cs}", include_in_schema=False)
    async def changeset_page(request: Request, cs: int) -> Response:
        try:
            shown = store.show(cs)
        except RpdstoreError as e:
            return ed.error_page(request, 404, str(e))
        lines = diff_classes(shown.diff.lines())
        return ed.page(request, "changeset.html", info=shown.info, lines=lines)

    @app.post("/robots", include_in_schema=False)
    async def add_robot(request: Request) -> Response:
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        name = form.get("name", "").strip()
        source = form.get("copy_of", "").strip()
        try:
            if source:
                await ed.write(lambda: store.copy_robot(source, name, actor=ACTOR))
            else:
                await ed.write(lambda: store.add_robot(name, actor=ACTOR))
        except RpdstoreError as e:
            return ed.page(
                request,
                "fleet.html",
                status=400,
                fleet=store.fleet_view(),
                q="",
                error=str(e),
                add={"name": name, "copy_of": source},
            )
        return done(robot_url(name), f"robot {name} added")

    async def robot_post(
        request: Request,
        robot: str,
        act: Callable[[dict[str, str], RobotView, Expect], Response | Callable[[], Edited]],
        pending_of: Callable[[dict[str, str]], Pending],
        after: Callable[[dict[str, str]], str] | None = None,
        message: Callable[[dict[str, str]], str] | None = None,
    ) -> Response:
        """A form on a robot's page: read, then preview or save under the robot's revision."""
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        try:
            view = store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        rev = form.get("rev", "")
        if not (rev.isascii() and rev.isdigit()) or len(rev) > 19:
            return ed.error_page(request, 400, "the form has no robot revision")
        started = int(rev)
        try:
            todo = act(form, view, Expect({robot: started}))
            if isinstance(todo, Response):
                return todo
            await ed.write(todo)
        except StaleError as e:
            try:
                now = store.robot_view(robot)
            except NotFoundError:
                return ed.error_page(
                    request, 409, f"robot {robot!r} was removed while you were editing it"
                )
            return ed.robot_page(
                request, now, status=409, pending=pending_of(form), conflict=conflict_of(robot, e)
            )
        except (RpdstoreError, _FormError) as e:
            pending = pending_of(form)
            pending.rev = started
            return ed.robot_page(request, view, status=400, pending=pending, error=str(e))
        url = after(form) if after is not None else robot_url(robot)
        return done(url, message(form) if message is not None else "saved")

    def _params_of(form: Mapping[str, str]) -> list[tuple[str, str]]:
        out = []
        i = 0
        while f"name{i}" in form:
            name, value = form[f"name{i}"].strip(), form.get(f"value{i}", "")
            if name and form.get(f"drop{i}") != "1":
                out.append((name, value))
            i += 1
        return out

    @app.post("/robots/{robot:rpath}/params", include_in_schema=False)
    async def save_params(request: Request, robot: str) -> Response:
        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            new = _params_of(form)
            if form.get("action") == "preview":
                return ed.robot_page(
                    request, view, pending=Pending(params=new, rev=int(form["rev"]))
                )
            return lambda: store.replace_params(robot, new, actor=ACTOR, expect=ex)

        return await robot_post(
            request,
            robot,
            act,
            lambda form: Pending(params=_params_of(form)),
            message=lambda form: "parameters saved",
        )

    def _settings_text(form: Mapping[str, str], *, strict: bool = True) -> str:
        """The text to save; ``strict=False``: the raw text when a field cannot be set
        (to show the form again as typed, with the error)."""
        crlf = form.get("crlf") == "1"
        shown = line_ends(form.get("shown", ""), crlf)
        raw = line_ends(form.get("config", ""), crlf)
        try:
            return apply_fields(shown, raw, form)
        except RpdstoreError:
            if strict:
                raise
            return raw

    @app.post("/robots/{robot:rpath}/settings", include_in_schema=False)
    async def save_settings(request: Request, robot: str) -> Response:
        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            module, alias = form.get("module", ""), form.get("alias", "")
            if form.get("action") == "remove":
                return lambda: store.remove_settings(
                    module, alias, robots=[exactly(robot)], actor=ACTOR, expect=ex
                )
            text = _settings_text(form)
            if form.get("action") == "preview":
                return ed.robot_page(
                    request,
                    view,
                    pending=Pending(settings={(module, alias): text}, rev=int(form["rev"])),
                )
            return lambda: store.set_settings(
                module,
                alias,
                text,
                robots=[exactly(robot)],
                allow_named_alias=form.get("named") == "1",
                actor=ACTOR,
                expect=ex,
            )

        def pending(form: dict[str, str]) -> Pending:
            key = (form.get("module", ""), form.get("alias", ""))
            return Pending(settings={key: _settings_text(form, strict=False)}, new_table=form)

        return await robot_post(
            request,
            robot,
            act,
            pending,
            message=lambda f: f"{f.get('module')}:{f.get('alias')} saved",
        )

    @app.post("/robots/{robot:rpath}/sensors", include_in_schema=False)
    async def add_sensor(request: Request, robot: str) -> Response:
        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            device = sensor_device(form)
            module = form.get("module", "").strip()
            config = line_ends(form.get("config", ""), crlf=False)
            settings = (module, form.get("alias", "").strip() or "0", config)
            if form.get("action") == "preview":
                rel = (device.x, device.y, device.z, device.yaw, device.pitch, device.roll)
                marker = svg.preview_marker(view, device.base, rel, device.type)
                return ed.robot_page(
                    request,
                    view,
                    pending=Pending(sensor=form, rev=int(form["rev"])),
                    preview=marker,
                )
            return lambda: store.add_device(
                robot,
                device,
                settings=settings if module else None,
                actor=ACTOR,
                expect=ex,
            )

        return await robot_post(
            request,
            robot,
            act,
            lambda form: Pending(sensor=form),
            message=lambda f: f"sensor {f.get('type', '')} added",
        )

    @app.post("/robots/{robot:rpath}/devices/{device_id}/remove", include_in_schema=False)
    async def remove_device(request: Request, robot: str, device_id: int) -> Response:
        return await robot_post(
            request,
            robot,
            lambda form, view, ex: (
                lambda: store.remove_device(robot, device_id, actor=ACTOR, expect=ex)
            ),
            lambda form: Pending(),
            message=lambda f: f"device {device_id} removed",
        )

    @app.post("/robots/{robot:rpath}/manage", include_in_schema=False)
    async def manage(request: Request, robot: str) -> Response:
        """Select, copy, rename or remove the robot (``action``)."""

        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            action, name = form.get("action"), form.get("name", "").strip()
            if action == "select":
                return lambda: store.select(robot, actor=ACTOR, expect=ex)
            if action == "copy":
                return lambda: store.copy_robot(robot, name, actor=ACTOR)
            if action == "rename":
                return lambda: store.rename_robot(robot, name, actor=ACTOR, expect=ex)
            if action == "remove":
                if form.get("confirm") != "1":
                    raise _FormError("tick 'yes, remove it' to remove the robot")
                return lambda: store.remove_robots([exactly(robot)], actor=ACTOR, expect=ex)
            raise _FormError(f"unknown action {action!r}")

        def after(form: dict[str, str]) -> str:
            action = form.get("action")
            if action == "remove":
                return "/"
            if action in ("copy", "rename"):
                return robot_url(form.get("name", "").strip())
            return robot_url(robot)

        return await robot_post(
            request,
            robot,
            act,
            lambda form: Pending(),
            after=after,
            message=lambda f: f"{f.get('action')}: done",
        )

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
                lambda: reverted(store.revert(cs, force=form.get("force") == "1", actor=ACTOR))
            )
        except RpdstoreError as e:
            return ed.error_page(request, 409, str(e))
        return done(back, f"changeset {cs} reverted" if r.changeset else "nothing to revert")
