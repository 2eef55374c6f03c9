"""The editor's destructive actions, each behind a page that shows its effect first.

Revert a changeset, remove a robot, a settings table or a device: a GET shows
exactly what will go (the revert's diff and a summary in words; the robot's
tables, devices and parameters; the table's text; the device and what sits on
it), and its confirm form POSTs back to the same address.  The form carries
the revision the page was computed at (the store's for a revert, the robot's
for a removal): when the store moved meanwhile the POST writes nothing and
shows the page again, as it is now.  A POST that did not come from the confirm
form (an old page's button) is sent to the confirm page.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any
from urllib.parse import unquote, urlencode

from fastapi import FastAPI, Request
from fastapi.responses import RedirectResponse, Response

from rpdstore.changes_summary import summarize
from rpdstore.db.timeline import Expect
from rpdstore.diff import Change, FleetDiff
from rpdstore.errors import ConflictError, NotFoundError, RpdstoreError, StaleError
from rpdstore.history import Reverted, describe
from rpdstore.server.editor.forms import diff_classes, form_number
from rpdstore.server.editor.pages import Editor, robot_url
from rpdstore.server.editor.people import local_path
from rpdstore.server.writes import exactly, reverted
from rpdstore.store import Edited
from rpdstore.view import RobotView

#: Lines of a diff a confirm page shows (the rest are counted).
MAX_LINES = 200
#: Conflicts and later changesets a revert's page names (the rest are counted).
MAX_NAMED = 20
#: What a confirm form says it is (a POST without it did not come from one).
STEP = "confirm"


def local(url: str, default: str) -> str:
    """``url`` if it is a path on this server, else ``default``: never off-site (no blank
    or control character either: browsers drop tabs and line ends from a link, so
    ``/<TAB>/evil.example`` would be ``//evil.example``), and with no query (the
    banner's text is the server's, not one a link carried in)."""
    if not url or "?" in url or "#" in url or local_path(url, "") != url:
        return default
    return url


def revision_of(form: dict[str, str]) -> int | None:
    return form_number(form.get("rev", ""))


def effect_lines(diff: FleetDiff, limit: int = MAX_LINES) -> tuple[list[tuple[str, str]], int]:
    """The diff's lines with the text of what is added or removed, cut at ``limit``
    (and how many lines were left out)."""
    out: list[str] = []
    mark = {"added": "+", "removed": "-", "changed": "~"}
    more = 0

    def put(lines: list[str]) -> None:
        nonlocal more
        room = limit - len(out)
        out.extend(lines[: max(room, 0)])
        more += max(len(lines) - max(room, 0), 0)

    for r in diff.robots:
        lines = [f"{mark[r.kind]} robot {r.robot!r} {r.kind}"]
        for c in r.changes:
            lines += _change(c, mark, "    ")
        put(lines)
    for c in diff.tables:
        put(_change(c, mark, "  "))
    if diff.selected is not None:
        put([f"~ selected: {diff.selected[0]!r} -> {diff.selected[1]!r}"])
    return diff_classes(out), more


def _change(c: Change, mark: dict[str, str], indent: str) -> list[str]:
    head = f"{indent}{mark[c.kind]} {c.item}"
    if c.kind == "changed" and not c.patch:
        return [f"{head}: {c.before!r} -> {c.after!r}"]
    if c.kind == "changed":
        return [head, *(indent + "    " + x for x in c.patch.splitlines())]
    text = c.after if c.kind == "added" else c.before
    if isinstance(text, str) and "\n" not in text.rstrip("\n"):
        return [f"{head} = {text!r}"]
    if isinstance(text, str):  # a settings table's text, line by line
        sign = mark[c.kind]
        return [head, *(f"{indent}    {sign}{x}" for x in text.splitlines())]
    return [head]


def add_routes(app: FastAPI, ed: Editor) -> None:
    # -- revert ------------------------------------------------------------------------

    def revert_page(
        request: Request, cs: int, back: str, *, status: int = 200, notice: str | None = None
    ) -> Response:
        try:
            # Forced, the plan is the plain one where nothing clashes, and what "revert
            # anyway" does where something does; its conflicts are the plain revert's.
            plan = ed.store.preview_revert(cs, force=True)
        except RpdstoreError as e:
            return ed.error_page(request, 404, str(e))
        lines, more = effect_lines(plan.diff())
        clashes = describe(list(plan.conflicts), ("after it", "now", "before it"))
        return ed.page(
            request,
            "confirm_revert.html",
            status=status,
            info=plan.info,
            plan=plan,
            summary=summarize(*plan.fleets()).words(revert=True),
            lines=lines,
            more=more,
            conflicts=clashes[:MAX_NAMED],
            more_conflicts=max(0, len(clashes) - MAX_NAMED),
            later=plan.later_info,
            more_later=len(plan.later) - len(plan.later_info),
            back=back,
            notice=notice,
        )

    @app.get("/changesets/{cs}/revert", include_in_schema=False)
    async def revert_confirm(request: Request, cs: int, back: str = "") -> Response:
        return revert_page(request, cs, local(back, f"/changesets/{cs}"))

    @app.post("/changesets/{cs}/revert", include_in_schema=False)
    async def revert(request: Request, cs: int) -> Response:
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        back = local(form.get("back", ""), f"/changesets/{cs}")
        rev = revision_of(form)
        if rev is None or form.get("step") != STEP:
            return revert_page(request, cs, back, status=409, notice="Confirm on this page.")
        force = form.get("force") == "1"
        done: list[Reverted] = []

        def run() -> Edited:
            done.append(
                ed.store.revert(
                    cs,
                    force=force,
                    actor=ed.actor(request),
                    message=ed.reason(form),
                    expect=Expect(store=rev),  # the store as the page showed it, or nothing
                )
            )
            return reverted(done[0])

        try:
            r = await ed.write(run)
        except StaleError as e:
            notice = (
                f"The store changed since you looked (revision {rev}, now {e.current}): "
                "nothing was reverted; this is what the revert does now."
            )
            return revert_page(request, cs, back, status=409, notice=notice)
        except ConflictError:  # the store's message names the CLI's --force: say it here
            notice = (
                f"Changeset {cs} cannot be reverted as it is: later changesets touched the "
                "same things (below)."
            )
            return revert_page(request, cs, back, status=409, notice=notice)
        except RpdstoreError as e:
            return revert_page(request, cs, back, status=409, notice=str(e))
        plan = done[0].plan
        if r.changeset is None or plan is None:
            return ed.done(back, f"changeset {cs}: nothing left to revert")
        words = summarize(*plan.fleets()).words(past=True, revert=True)
        return ed.done(gone_to_fleet(back), f"changeset {cs} reverted: {words}", r.changeset)

    def gone_to_fleet(back: str) -> str:
        """``back``, or the fleet when it is the page of a robot the revert removed."""
        if back.startswith("/robots/"):
            name = unquote(back[len("/robots/") :], errors="surrogateescape")
            if not ed.store.has_robot(name):
                return "/"
        return back

    # -- removals ----------------------------------------------------------------------

    def remove_page(
        request: Request,
        view: RobotView,
        what: str,
        action: str,
        *,
        status: int = 200,
        notice: str | None = None,
        **context: Any,
    ) -> Response:
        return ed.page(
            request,
            "confirm_remove.html",
            status=status,
            view=view,
            what=what,
            action=action,
            rev=view.revision,
            notice=notice,
            **context,
        )

    async def confirmed(
        request: Request,
        robot: str,
        page: Callable[..., Response],
        run: Callable[[dict[str, str], Expect], Callable[[], Edited]],
        after: str,
        message: str,
    ) -> Response:
        """The confirm form's POST: write under the robot's revision the page showed."""
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        rev = revision_of(form)
        if rev is None or form.get("step") != STEP:
            return page(view, status=409, notice="Confirm on this page: nothing was removed yet.")
        try:
            edited = await ed.write(run(form, Expect({robot: rev})))
        except StaleError:
            try:
                now = ed.store.robot_view(robot)
            except NotFoundError:
                return ed.error_page(request, 409, f"robot {robot!r} was removed meanwhile")
            return page(
                now,
                status=409,
                notice=f"{now.name} changed since you looked (revision {rev}, now "
                f"{now.revision}): nothing was removed; this is what it holds now.",
            )
        except RpdstoreError as e:
            return page(view, status=400, notice=str(e))
        return ed.done(after, message, edited.changeset)

    def settings_page(module: str, alias: str) -> Callable[..., Response]:
        def page(request: Request, view: RobotView, **kw: Any) -> Response:
            found = next((s for s in view.settings if (s.module, s.alias) == (module, alias)), None)
            if found is None:
                return ed.error_page(
                    request, 404, f"robot {view.name!r} has no settings {module}:{alias}"
                )
            inferred = [
                d for d in view.devices if d.inferred and (d.module, d.alias) == (module, alias)
            ]
            query = urlencode({"module": module, "alias": alias})
            return remove_page(
                request,
                view,
                "settings",
                f"{robot_url(view.name)}/settings/remove?{query}",
                table=found,
                inferred=inferred,
                **kw,
            )

        return page

    @app.get("/robots/{robot:rpath}/settings/remove", include_in_schema=False)
    async def remove_settings_confirm(
        request: Request, robot: str, module: str = "", alias: str = ""
    ) -> Response:
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        return settings_page(module, alias)(request, view)

    @app.post("/robots/{robot:rpath}/settings/remove", include_in_schema=False)
    async def remove_settings(
        request: Request, robot: str, module: str = "", alias: str = ""
    ) -> Response:
        page = settings_page(module, alias)
        return await confirmed(
            request,
            robot,
            lambda view, **kw: page(request, view, **kw),
            lambda form, ex: (
                lambda: ed.store.remove_settings(
                    module,
                    alias,
                    robots=[exactly(robot)],
                    actor=ed.actor(request),
                    message=ed.reason(form),
                    expect=ex,
                )
            ),
            robot_url(robot),
            f"{module}:{alias} removed",
        )

    def device_page(device_id: int) -> Callable[..., Response]:
        def page(request: Request, view: RobotView, **kw: Any) -> Response:
            found = next((d for d in view.devices if d.id == device_id), None)
            if found is None:
                return ed.error_page(request, 404, f"robot {view.name!r} has no device {device_id}")
            mounted = [d for d in view.devices if d.base == device_id]
            return remove_page(
                request,
                view,
                "device",
                f"{robot_url(view.name)}/devices/{device_id}/remove",
                device=found,
                mounted=mounted,
                **kw,
            )

        return page

    @app.get("/robots/{robot:rpath}/devices/{device_id}/remove", include_in_schema=False)
    async def remove_device_confirm(request: Request, robot: str, device_id: int) -> Response:
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        return device_page(device_id)(request, view)

    @app.post("/robots/{robot:rpath}/devices/{device_id}/remove", include_in_schema=False)
    async def remove_device(request: Request, robot: str, device_id: int) -> Response:
        page = device_page(device_id)
        try:
            kind = next(d.type for d in ed.store.robot_view(robot).devices if d.id == device_id)
        except (NotFoundError, StopIteration):
            kind = "device"
        return await confirmed(
            request,
            robot,
            lambda view, **kw: page(request, view, **kw),
            lambda form, ex: (
                lambda: ed.store.remove_device(
                    robot, device_id, actor=ed.actor(request), message=ed.reason(form), expect=ex
                )
            ),
            robot_url(robot),
            f"device {device_id} ({kind}) removed",
        )

    def robot_remove_page(request: Request, view: RobotView, **kw: Any) -> Response:
        return remove_page(
            request,
            view,
            "robot",
            f"{robot_url(view.name)}/remove",
            **kw,
        )

    @app.get("/robots/{robot:rpath}/remove", include_in_schema=False)
    async def remove_robot_confirm(request: Request, robot: str) -> Response:
        try:
            view = ed.store.robot_view(robot)
        except NotFoundError as e:
            return ed.error_page(request, 404, str(e))
        return robot_remove_page(request, view)

    @app.post("/robots/{robot:rpath}/remove", include_in_schema=False)
    async def remove_robot(request: Request, robot: str) -> Response:
        return await confirmed(
            request,
            robot,
            lambda view, **kw: robot_remove_page(request, view, **kw),
            lambda form, ex: (
                lambda: ed.store.remove_robots(
                    [exactly(robot)], actor=ed.actor(request), message=ed.reason(form), expect=ex
                )
            ),
            "/",
            f"removed robot {robot}",
        )


def to_removal_page(robot: str, form: dict[str, str]) -> RedirectResponse:
    """Where an old page's remove button (``action=remove``) is sent: the confirm page."""
    if "module" in form:
        query = urlencode({"module": form.get("module", ""), "alias": form.get("alias", "")})
        return RedirectResponse(f"{robot_url(robot)}/settings/remove?{query}", status_code=303)
    return RedirectResponse(f"{robot_url(robot)}/remove", status_code=303)
