"""The editor's fleet page: a table that filters, sorts and pages in the store, counts by
model and device type that filter, a bulk edit over the filtered robots, add a robot."""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any
from urllib.parse import urlencode

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore.db.timeline import Expect
from rpdstore.errors import NotFoundError, RpdstoreError, StaleError
from rpdstore.fleet_edit import OPS, BulkChange, parse_change
from rpdstore.fleet_table import SORTS, FleetFilter, FleetQuery, FleetTable, parse_query
from rpdstore.server.bodies import BulkBody
from rpdstore.server.editor.forms import FieldError, diff_classes
from rpdstore.server.editor.pages import Editor, robot_url
from rpdstore.server.writes import bulk_edit, exactly

#: Robots a bulk edit's preview names (the rest are counted).
NAMED = 50
#: The bulk edit form's fields, kept from the preview to the save (and on an error).
FIELDS: tuple[str, ...] = (
    "op", "name", "value", "module", "alias", "key", "section", "config", "message"
)  # fmt: skip


def _state(f: FleetFilter, sort: str = "", desc: bool = False, page: int = 1) -> dict[str, str]:
    """The page's address as query parameters (a model "" is kept: robots without one)."""
    out = {"q": f.text, "model": f.model, "type": f.type, "sort": sort}
    state = {k: v for k, v in out.items() if v is not None and (v or k == "model")}
    if desc:
        state["desc"] = "1"
    if page > 1:
        state["page"] = str(page)
    return state


def fleet_url(state: dict[str, str]) -> str:
    return "/?" + urlencode(state) if state else "/"


def linker(table: FleetTable) -> Callable[..., str]:
    """``href(page=3)``, ``href(model="SENA")``: this page's address with some parts changed
    (None drops one; a new filter or sort goes back to page 1)."""
    q = table.query
    base: dict[str, Any] = {
        "q": q.filter.text,
        "model": q.filter.model,
        "type": q.filter.type,
        "sort": q.sort,
        "desc": q.desc,
        "page": table.page,
    }

    def href(**changes: Any) -> str:
        now = {**base, **changes}
        if "page" not in changes:
            now["page"] = 1
        f = FleetFilter(now["q"], now["model"], now["type"])
        return fleet_url(_state(f, now["sort"], bool(now["desc"]), int(now["page"])))

    return href


def page_numbers(page: int, pages: int) -> list[int | None]:
    """The pages to link: the first, the last, a few around ``page`` (None: a gap)."""
    wanted = sorted({1, pages, *range(max(1, page - 2), min(pages, page + 2) + 1)})
    out: list[int | None] = []
    for n in wanted:
        if out and out[-1] is not None and n - out[-1] > 1:
            out.append(None)
        out.append(n)
    return out


def _int(text: str, default: int) -> int:
    return int(text) if text.isascii() and text.isdigit() and len(text) < 10 else default


def filter_of(form: dict[str, str]) -> FleetFilter:
    """The filter a bulk edit's form carries (as the page's address does)."""
    return parse_query(form.get("q", ""), form.get("model"), form.get("type")).filter


def add_error(source: str, error: RpdstoreError) -> FieldError:
    """Where the add-a-robot form's ``error`` goes: the robot to copy when that is the one
    not found, else the new name (empty, taken, a character refused)."""
    text = str(error)
    about = "copy_of" if isinstance(error, NotFoundError) and repr(source) in text else "name"
    return FieldError(f"add-{about}", text)


def bulk_error(form: dict[str, str], error: RpdstoreError) -> FieldError | None:
    """Where the bulk edit form's ``error`` goes (ids ``bulk-<field>``); None: the form as
    a whole (no robot matches, a robot's own state refuses the edit)."""
    text = str(error)
    given = re.search(r": give the (\w+)$", text)
    if given:
        name: str | None = given.group(1)
    elif text.startswith("unknown bulk edit"):
        name = "op"
    elif text.startswith(("alias", "module name")):
        name = "alias" if text.startswith("alias") else "module"
    else:  # the store quotes the value it refuses: ``shape_2D 'x' is not a matrix``
        name = next(
            (k for k in ("value", "key", "name") if form.get(k) and repr(form[k]) in text), None
        )
    if name is None and form.get("op") == "set_settings":
        name = "config"  # the table text that cannot be read
    return None if name is None else FieldError(f"bulk-{name}", text)


def add_routes(app: FastAPI, ed: Editor) -> None:
    def fleet_page(
        request: Request,
        query: FleetQuery,
        status: int = 200,
        error: str | None = None,
        add: dict[str, str] | None = None,
        bulk: dict[str, str] | None = None,
        invalid: FieldError | None = None,
    ) -> Response:
        table = ed.store.fleet_table(query)
        return ed.page(
            request,
            "fleet.html",
            status=status,
            fleet=table,
            q=query.filter.text,
            href=linker(table),
            state=_state(query.filter),
            sorts=SORTS[1:],
            numbers=page_numbers(table.page, table.pages),
            ops=OPS,
            error=error,
            add=add or {},
            bulk=bulk or {},
            invalid=invalid,
        )

    @app.get("/", include_in_schema=False)
    async def fleet(request: Request, q: str = "") -> Response:
        args = request.query_params
        try:
            query = parse_query(
                q,
                args.get("model"),
                args.get("type"),
                args.get("sort", ""),
                args.get("desc", "") not in ("", "0"),
                _int(args.get("page", ""), 1),
            )
        except RpdstoreError as e:
            return ed.error_page(request, 400, str(e))
        return fleet_page(request, query)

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
            add = {"name": name, "copy_of": source}
            return fleet_page(
                request, FleetQuery(), 400, str(e), add=add, invalid=add_error(source, e)
            )
        return ed.done(robot_url(name), f"robot {name} added")

    @app.post("/fleet/edit", include_in_schema=False)
    async def bulk(request: Request) -> Response:
        """A bulk edit over the robots of the page's filter: preview first, then save
        (only while the filter still gives the robots previewed, none changed since)."""
        form, refused = await ed.guard(request)
        if refused is not None:
            return refused
        kept = {k: form[k] for k in FIELDS if k in form}
        try:
            f = filter_of(form)
        except RpdstoreError as e:
            return ed.error_page(request, 400, str(e))
        back = fleet_url(_state(f))
        try:
            change = parse_change(form)
            chosen = ed.store.fleet_selection(f)
            shown = ed.store.preview_bulk_edit(chosen.names, change) if chosen.names else None
        except RpdstoreError as e:
            invalid = bulk_error(kept, e)
            return fleet_page(request, FleetQuery(f), 400, str(e), bulk=kept, invalid=invalid)
        if shown is None:
            return fleet_page(
                request, FleetQuery(f), 400, "no robot matches this filter", bulk=kept
            )

        def again(status: int = 200, note: str | None = None) -> Response:
            return ed.page(
                request,
                "fleet_edit.html",
                status=status,
                filter=f,
                state=_state(f),
                back=back,
                shown=shown,
                named=shown.changed[:NAMED],
                selected=len(chosen.names),
                digest=chosen.digest,
                diff=diff_classes(shown.diff),
                form=kept,
                note=note,
            )

        if form.get("action") != "save":
            return again()
        if form.get("digest") != chosen.digest:
            return again(409, "the robots of this filter changed since the preview: check again")
        if not shown.changed:
            return ed.done(back, "nothing to change")
        body = _body(change, chosen.names, ed.reason(form))
        try:
            done = await ed.write(
                lambda: bulk_edit(
                    ed.store, body, ed.actor(request), Expect(robots=chosen.revisions)
                )
            )
        except StaleError:
            return again(409, "a robot of this filter was saved meanwhile: check again")
        except RpdstoreError as e:
            return again(400, str(e))
        n = len(done.robots)
        return ed.done(
            back, f"bulk edit: {n} robot{'s' if n != 1 else ''} changed", changeset=done.changeset
        )


def _body(change: BulkChange, names: tuple[str, ...], message: str | None) -> BulkBody:
    """The bulk edit as ``POST /api/v1/edits`` takes it, over exactly ``names``."""
    return BulkBody(
        op=change.op,
        name=change.name,
        value=change.value,
        module=change.module,
        alias=change.alias,
        config=change.config,
        key=change.key,
        section=change.section,
        robots=[exactly(n) for n in names],
        message=message,  # None: the store's own words, as the CLI's
    )
