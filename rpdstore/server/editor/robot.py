"""The editor's robot page and its forms: parameters, settings, sensors, devices, manage."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore import devices
from rpdstore.db.timeline import Expect, Part
from rpdstore.errors import NotFoundError, RpdstoreError, StaleError
from rpdstore.merge_fields import merge_params, merge_settings
from rpdstore.server import svg
from rpdstore.server.editor.confirm import to_removal_page
from rpdstore.server.editor.forms import (
    FormError,
    MergeState,
    Pending,
    form_number,
    line_ends,
    merge_state,
    merge_view,
    params_of,
    resolved_params,
    resolved_text,
    sensor_device,
    settings_table,
    settings_text,
    unchosen,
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
        *,
        parts: Callable[[dict[str, str], RobotView], Sequence[Part] | None] | None = None,
        merge: Callable[[dict[str, str], RobotView, StaleError], Response | None] | None = None,
    ) -> Response:
        """A form on a robot's page: read, then preview or save under the robot's revision.

        ``parts``: the tables of the robot the form was drawn from (None: all of it);
        the save is guarded by those alone, so a save to another table meanwhile is
        no conflict.  ``merge``: the page to answer a conflict with (None: the form
        as typed, under the conflict banner).
        """
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        started = form_number(form.get("rev", ""))
        if started is None:
            return ed.error_page(request, 400, "the form has no robot revision")
        based_on = parts(form, view) if parts is not None else None
        expect = (
            Expect({robot: started})
            if based_on is None
            else Expect(parts={view.name: (started, tuple(based_on))})
        )
        try:
            todo = act(form, view, expect)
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
            answer = merge(form, now, e) if merge is not None else None
            if answer is not None:
                return answer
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
            return ed.robot_page(request, view, status=400, pending=pending, error=e, form=form)
        url = after(form) if after is not None else robot_url(robot)
        return ed.done(url, message(form) if message is not None else "saved", edited.changeset)

    def merged_page(
        request: Request,
        view: RobotView,
        state: MergeState,
        pending: Pending,
        form: dict[str, str] | None = None,
        *,
        status: int = 409,
        error: str | None = None,
    ) -> Response:
        """The robot page with a merged form: the banner says what merged by itself,
        the form asks a choice for each field both sides changed.  The forms carry
        ``pending.rev`` (None: the revision merged against), so saving it again can
        only overwrite what was shown."""
        try:
            conflict = ed.conflict_of(
                view.name, StaleError(view.name, state.expected, state.current)
            )
        except RpdstoreError:  # a changeset the form names that is no more
            conflict = {"expected": state.expected, "current": state.current, "diff": []}
        conflict["merge"] = merge_view(state, form)
        return ed.robot_page(
            request, view, status=status, pending=pending, conflict=conflict, error=error
        )

    def still_open(
        request: Request,
        form: dict[str, str],
        view: RobotView,
        state: MergeState | None,
        pending: Pending,
    ) -> Response | None:
        """The merged form again if it is a preview, or has conflicts left unchosen."""
        if state is None:
            return None
        pending.rev = int(form["rev"])
        if form.get("action") == "preview":
            return merged_page(request, view, state, pending, form, status=200)
        missing = unchosen(form, state)
        if not missing:
            return None
        why = f"choose theirs or yours for {', '.join(missing)}"
        return merged_page(request, view, state, pending, form, status=400, error=why)

    @app.post("/robots/{robot:rpath}/params", include_in_schema=False)
    async def save_params(request: Request, robot: str) -> Response:
        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            state = merge_state(form, ("params",))
            kept = still_open(request, form, view, state, Pending(params=params_of(form)))
            if kept is not None:
                return kept
            new = resolved_params(form)
            if form.get("action") == "preview":
                return ed.robot_page(
                    request, view, pending=Pending(params=new, rev=int(form["rev"]))
                )
            return lambda: ed.store.replace_params(
                robot, new, actor=ed.actor(request), message=ed.reason(form), expect=ex
            )

        def merge(form: dict[str, str], now: RobotView, e: StaleError) -> Response:
            was = ed.store.robot_at(now.name, e.expected)
            base = [(p.name, p.value) for p in was.params] if was is not None else []
            theirs = [(p.name, p.value) for p in now.params]
            m = merge_params(base, theirs, resolved_params(form))
            state = MergeState(("params",), e.expected, now.revision, m.theirs, m.mine, m.conflicts)
            return merged_page(request, now, state, Pending(params=m.value))

        return await robot_post(
            request,
            robot,
            act,
            lambda form: Pending(params=params_of(form)),
            message=lambda form: "parameters saved",
            parts=lambda form, view: [("params",)],
            merge=merge,
        )

    @app.post("/robots/{robot:rpath}/settings", include_in_schema=False)
    async def save_settings(request: Request, robot: str) -> Response:
        def act(form: dict[str, str], view: RobotView, ex: Expect) -> Any:
            module, alias = form.get("module", ""), form.get("alias", "")
            if form.get("action") == "remove":  # a button of an old page: confirm first
                return to_removal_page(robot, form)
            state = merge_state(form, settings_table(form))
            typed = Pending(settings={(module, alias): settings_text(form, strict=False)})
            kept = still_open(request, form, view, state, typed)
            if kept is not None:
                return kept
            try:
                text = resolved_text(form)
            except RpdstoreError as e:  # "yours" cannot be set on the text: say so, keep the merge
                if state is None:
                    raise
                typed.rev = int(form["rev"])
                return merged_page(request, view, state, typed, form, status=400, error=str(e))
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

        def merge(form: dict[str, str], now: RobotView, e: StaleError) -> Response | None:
            key = (form.get("module", ""), form.get("alias", ""))
            if form.get("action") == "remove":  # shown as it is now, to remove again or not
                return ed.robot_page(request, now, status=409, conflict=ed.conflict_of(robot, e))
            theirs = next((s.config for s in now.settings if (s.module, s.alias) == key), None)
            if theirs is None:  # they removed it: the form comes back as a new table
                return None
            was = ed.store.robot_at(now.name, e.expected)
            then = [s.config for s in (was.settings if was else ()) if (s.module, s.alias) == key]
            m = merge_settings(then[0] if then else "", theirs, resolved_text(form, strict=False))
            state = MergeState(
                settings_table(form), e.expected, now.revision, m.theirs, m.mine, m.conflicts
            )
            return merged_page(request, now, state, Pending(settings={key: m.value}))

        return await robot_post(
            request,
            robot,
            act,
            pending,
            message=lambda f: f"{f.get('module')}:{f.get('alias')} saved",
            parts=lambda form, view: [settings_table(form)],
            merge=merge,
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

        def parts(form: dict[str, str], view: RobotView) -> list[Part] | None:
            if not view.device_table:  # devices inferred from every module: all of it
                return None
            out: list[Part] = [("table", devices.table_name(view.name))]
            module = form.get("module", "").strip()
            if module:
                out.append(("settings", module, form.get("alias", "").strip() or "0"))
            return out

        return await robot_post(
            request,
            robot,
            act,
            lambda form: Pending(sensor=form),
            message=lambda f: f"sensor {f.get('type', '')} added",
            parts=parts,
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
