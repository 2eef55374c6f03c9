"""The editor's profiles: the profile pages, and a robot's layers on its page.

``/profiles`` lists the profiles (what each holds, how many robots inherit it);
``/profiles/NAME`` (NAME may hold ``/``) shows one: its parameters, tables, key
settings and robots.  A robot that inherits profiles shows them on its page,
and for each parameter and settings table the layer it comes from, with two
actions: *override here* goes to the existing form (a save there becomes the
robot's own value), and *reset to profile* drops the robot's own value so its
profiles' shows (:meth:`rpdstore.Store.reset_to_profile`).  A reset goes through
a confirm page that shows its diff first, like every removal (``confirm.py``),
and is one changeset guarded by the robot's revision the page showed.
"""

from __future__ import annotations

from typing import Any
from urllib.parse import quote, urlencode

from fastapi import FastAPI, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response

from rpdstore import ini, layers
from rpdstore.db.timeline import Expect
from rpdstore.diff import diff_fleets
from rpdstore.errors import NotFoundError, RpdstoreError, StaleError
from rpdstore.layers import Layer
from rpdstore.model import Fleet
from rpdstore.server.editor.confirm import STEP, effect_lines, revision_of
from rpdstore.server.editor.pages import Editor, robot_url
from rpdstore.store import ProfileEdit
from rpdstore.view import RobotView


def profile_url(name: str) -> str:
    """A profile's page: its ``/`` kept as the path's (the page's name takes the rest)."""
    return "/profiles/" + quote(name, safe="/")


def layers_view(chain: list[Layer], view: RobotView) -> dict[str, Any] | None:
    """What the robot page shows of ``view``'s layers (``chain``: least specific first,
    the robot's own last; empty: it inherits no profile, None is shown)."""
    if not chain:
        return None
    own, inherited = chain[-1], chain[:-1]
    in_profiles = {ini.fold(p.name) for d in inherited for p in d.params}
    own_params = {ini.fold(p.name) for p in own.params} | {ini.fold(n) for n in own.unset_params}
    params = []
    seen: set[str] = set()
    for p in view.params:
        f = ini.fold(p.name)
        if f in seen:  # getParam reads the first of a name
            continue
        seen.add(f)
        e = layers.explain_param(chain, p.name)
        source = e.setters[0].layer if e.setters else own.name
        params.append(
            {
                "name": p.name,
                "value": p.value,
                "source": source,
                "own": source == own.name,
                "resettable": f in own_params and f in in_profiles,
                "overrides": [s.layer for s in e.setters[1:] if s.how == "param"],
            }
        )
    tables = []
    for s in view.settings:
        key = (s.module, s.alias)
        whole, keys = table_source(chain, key)
        profiled = any(key in {(t.module, t.alias) for t in d.tables} for d in inherited) or any(
            (k.module, k.alias) == key for d in inherited for k in d.keys
        )
        owned = (
            any((t.module, t.alias) == key for t in own.tables)
            or any((k.module, k.alias) == key for k in own.keys)
            or key in own.unset_tables
        )
        tables.append(
            {
                "module": s.module,
                "alias": s.alias,
                "source": whole,
                "keys_from": keys,
                "own": whole == own.name or (whole is None and keys == [own.name]),
                "resettable": owned and profiled,
            }
        )
    return {
        "profiles": [d.name for d in inherited],
        "own": own.name,
        "params": params,
        "tables": tables,
        "removed_params": [n for n in own.unset_params if ini.fold(n) in in_profiles],
        "removed_tables": [
            t
            for t in own.unset_tables
            if any(t in {(x.module, x.alias) for x in d.tables} for d in inherited)
            or any((k.module, k.alias) == t for d in inherited for k in d.keys)
        ],
    }


def table_source(chain: list[Layer], key: tuple[str, str]) -> tuple[str | None, list[str]]:
    """The most specific layer defining the whole table ``key`` (None: only key settings
    make it), and the layers whose key settings apply on it (as :func:`layers.merge`)."""
    whole: str | None = None
    keys: list[str] = []
    for layer in chain:
        if key in layer.unset_tables:
            whole, keys = None, []
        if any((t.module, t.alias) == key for t in layer.tables):
            whole, keys = layer.name, []  # the keys of less specific layers are shadowed
        if any((k.module, k.alias) == key for k in layer.keys) and layer.name not in keys:
            keys.append(layer.name)
    return whole, keys


def _target(form_or_query: dict[str, str]) -> tuple[str | None, tuple[str, str] | None, str]:
    """The parameter or the table a reset names, and how it is shown."""
    param = form_or_query.get("param")
    if param:
        return param, None, f"parameter {param}"
    module, alias = form_or_query.get("module", ""), form_or_query.get("alias", "")
    return None, (module, alias), f"settings table {module}:{alias}"


def add_routes(app: FastAPI, ed: Editor) -> None:
    ed.env.globals["profile_url"] = profile_url
    # robot_layers.html asks for the robot's layers: none for a flat robot (its view
    # read its profile list, empty), so a flat robot's page costs what it did before
    # profiles; a layered robot's layers are read once more.
    ed.env.globals["robot_layers"] = lambda view: (
        layers_view(ed.store.robot_layers(view.name), view) if view.profiles else None
    )

    @app.get("/profiles", include_in_schema=False)
    async def profiles_page(request: Request) -> Response:
        rows = await run_in_threadpool(ed.store.profiles)
        return ed.page(request, "profiles.html", profiles=rows)

    @app.get("/profiles/{name:rpath}", include_in_schema=False)
    async def profile_page(request: Request, name: str) -> Response:
        try:
            info = await run_in_threadpool(ed.store.profile, name)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        return ed.page(request, "profile.html", info=info)

    def reset_page(
        request: Request,
        view: RobotView,
        query: dict[str, str],
        *,
        status: int = 200,
        notice: str | None = None,
    ) -> Response:
        param, table, what = _target(query)
        try:
            plan = ed.store.reset_to_profile(view.name, param=param, table=table, dry_run=True)
        except RpdstoreError as e:
            return ed.error_page(request, 404 if isinstance(e, NotFoundError) else 400, str(e))
        changed = plan.done.changed
        diff = diff_fleets(
            Fleet(tuple(b for b, _a in changed)),
            Fleet(tuple(a for _b, a in changed)),
            "now",
            "after",
        )
        lines, more = effect_lines(diff)
        return ed.page(
            request,
            "confirm_reset.html",
            status=status,
            view=view,
            what=what,
            fields={"param": param}
            if param
            else {"module": query.get("module", ""), "alias": query.get("alias", "")},
            action=f"{robot_url(view.name)}/reset",
            rev=view.revision,
            lines=lines,
            more=more,
            notice=notice,
        )

    @app.get("/robots/{robot:rpath}/reset", include_in_schema=False)
    async def reset_confirm(request: Request, robot: str) -> Response:
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        return reset_page(request, view, dict(request.query_params))

    @app.post("/robots/{robot:rpath}/reset", include_in_schema=False)
    async def reset(request: Request, robot: str) -> Response:
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        rev = revision_of(form)
        if rev is None or form.get("step") != STEP:
            query: dict[str, str] = {k: form[k] for k in ("param", "module", "alias") if k in form}
            return RedirectResponse(f"{robot_url(robot)}/reset?{urlencode(query)}", status_code=303)
        param, table, what = _target(form)

        def run() -> ProfileEdit:
            return ed.store.reset_to_profile(
                view.name,
                param=param,
                table=table,
                actor=ed.actor(request),
                message=ed.reason(form),
                expect=Expect({view.name: rev}),
            )

        ed.store.engine(write=True)  # switch engines on the event loop, not in a thread
        try:
            done = await run_in_threadpool(run)
        except StaleError:
            try:
                now = ed.store.robot_view(robot)
            except NotFoundError:
                return ed.error_page(request, 409, f"robot {robot!r} was removed meanwhile")
            return reset_page(
                request,
                now,
                form,
                status=409,
                notice=f"{now.name} changed since you looked (revision {rev}, now "
                f"{now.revision}): nothing was reset; this is what a reset does now.",
            )
        except RpdstoreError as e:
            return ed.error_page(request, 400, str(e))
        return ed.done(robot_url(robot), f"{what} reset to profile", done.changeset)
