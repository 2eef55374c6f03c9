"""The editor's robot page and its forms: parameters, settings, sensors, devices, manage."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore.db.timeline import Expect
from rpdstore.errors import NotFoundError, RpdstoreError, StaleError
from rpdstore.server import svg
from rpdstore.server.editor.confirm import to_removal_page
from rpdstore.server.editor.forms import (
    FormError,
    Pending,
    line_ends,
    params_of,
    sensor_device,
    settings_text,
)
from rpdstore.server.editor.pages import Editor, robot_url
from rpdstore.server.writes import exactly
from rpdstore.store import Edited
from rpdstore.view import RobotView


def add_routes(app: FastAPI, ed: Editor) -> None:
    @app.get("/robots/{robot:rpath}", include_in_schema=False)
    async def robot_page(request: Request, robot: str) -> Response:
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        return ed.robot_page(request, view)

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
            view = ed.store.robot_view(robot)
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
            edited = await ed.write(todo)
        except StaleError as e:
            try:
                now = ed.store.robot_view(robot)
            except NotFoundError:
                return ed.error_page(
                    request, 409, f"robot {robot!r} was removed while you were editing it"
                )
            return ed.robot_page(
                request,
                now,
                status=409,
                pending=pending_of(form),
                conflict=ed.conflict_of(robot, e),
            )
        except (RpdstoreError, FormError) as e:
            pending = pending_of(form)
            pending.rev = started
            return ed.robot_page(request, view, status=400, pending=pending, error=str(e))
        url = after(form) if after is not None else robot_url(robot)
        return ed.done(url, message(form) if message is not None else "saved", edited.changeset)

    @app.post("/robots/{robot:rpath}/params", include_in_schema=False)
    async def save_params(request: Request, robot: str) -> Response:
        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            new = params_of(form)
            if form.get("action") == "preview":
                return ed.robot_page(
                    request, view, pending=Pending(params=new, rev=int(form["rev"]))
                )
            return lambda: ed.store.replace_params(
                robot, new, actor=ed.actor(request), message=ed.reason(form), expect=ex
            )

        return await robot_post(
            request,
            robot,
            act,
            lambda form: Pending(params=params_of(form)),
            message=lambda form: "parameters saved",
        )

    @app.post("/robots/{robot:rpath}/settings", include_in_schema=False)
    async def save_settings(request: Request, robot: str) -> Response:
        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            module, alias = form.get("module", ""), form.get("alias", "")
            if form.get("action") == "remove":  # a button of an old page: confirm first
                return to_removal_page(robot, form)
            text = settings_text(form)
            if form.get("action") == "preview":
                return ed.robot_page(
                    request,
                    view,
                    pending=Pending(settings={(module, alias): text}, rev=int(form["rev"])),
                )
            return lambda: ed.store.set_settings(
                module,
                alias,
                text,
                robots=[exactly(robot)],
                allow_named_alias=form.get("named") == "1",
                actor=ed.actor(request),
                message=ed.reason(form),
                expect=ex,
            )

        def pending(form: dict[str, str]) -> Pending:
            key = (form.get("module", ""), form.get("alias", ""))
            return Pending(settings={key: settings_text(form, strict=False)}, new_table=form)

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
            return lambda: ed.store.add_device(
                robot,
                device,
                settings=settings if module else None,
                actor=ed.actor(request),
                message=ed.reason(form),
                expect=ex,
            )

        return await robot_post(
            request,
            robot,
            act,
            lambda form: Pending(sensor=form),
            message=lambda f: f"sensor {f.get('type', '')} added",
        )

    @app.post("/robots/{robot:rpath}/manage", include_in_schema=False)
    async def manage(request: Request, robot: str) -> Response:
        """Select, copy or rename the robot (``action``; removing it: ``confirm.py``)."""

        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            action, name = form.get("action"), form.get("name", "").strip()
            if action == "select":
                return lambda: ed.store.select(
                    robot, actor=ed.actor(request), message=ed.reason(form), expect=ex
                )
            if action == "copy":
                return lambda: ed.store.copy_robot(
                    robot, name, actor=ed.actor(request), message=ed.reason(form)
                )
            if action == "rename":
                return lambda: ed.store.rename_robot(
                    robot, name, actor=ed.actor(request), message=ed.reason(form), expect=ex
                )
            if action == "remove":  # a button of an old page: confirm first
                return to_removal_page(robot, {})
            raise FormError(f"unknown action {action!r}")

        def after(form: dict[str, str]) -> str:
            action = form.get("action")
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
