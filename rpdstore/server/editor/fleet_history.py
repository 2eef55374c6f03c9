"""The editor's fleet-wide history: every changeset, newest first, a page at a time,
filtered by robot, actor and date (``?robot=&actor=&from=&to=``, dates UTC)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import date
from urllib.parse import urlencode

from fastapi import FastAPI, Request
from fastapi.responses import Response

from rpdstore.db.changelog import HistoryFilter
from rpdstore.server.editor.pages import Editor
from rpdstore.suggest import did_you_mean

#: Changesets per page.
PER_PAGE = 50
#: The filter's query parameters, as the forms and links spell them.
FILTER_KEYS = ("robot", "actor", "from", "to")


@dataclass(frozen=True, slots=True)
class Filtering:
    """A history filter as a request gave it: the filter, the parameters links carry
    (the valid ones), the form's values and what was wrong with them."""

    where: HistoryFilter
    carried: dict[str, str]
    values: dict[str, str]
    errors: dict[str, str]

    @property
    def query(self) -> str:
        """The filter as a query string ("": no filter)."""
        return urlencode(self.carried)

    def link(self, path: str, **more: int | str) -> str:
        """``path`` carrying this filter (and ``more`` parameters)."""
        query = urlencode({**self.carried, **more})
        return f"{path}?{query}" if query else path


def _day(text: str) -> date | None:
    try:
        return date.fromisoformat(text) if len(text) == 10 else None
    except ValueError:
        return None


def filtering(params: Mapping[str, str]) -> Filtering:
    """The history filter of a request's query parameters (bad dates: errors, ignored)."""
    values = {k: params.get(k, "").strip() for k in FILTER_KEYS}
    errors: dict[str, str] = {}
    days: dict[str, date | None] = {}
    for k in ("from", "to"):
        days[k] = _day(values[k]) if values[k] else None
        if values[k] and days[k] is None:
            errors[k] = f"{values[k]!r} is not a date (YYYY-MM-DD)"
    since, until = days["from"], days["to"]
    if since is not None and until is not None and since > until:
        errors["to"] = f"{values['to']} is before {values['from']}"
    where = HistoryFilter(
        robot=values["robot"] or None,
        actor=values["actor"] or None,
        since=since,
        until=until,
    )
    good = {k: v for k, v in values.items() if v and k not in errors}
    return Filtering(where, good, values, errors)


def _number(text: str | None) -> int | None:
    """A page boundary (a changeset id) from a link; None when absent or not a number."""
    if text is None or not (text.isascii() and text.isdigit()) or len(text) > 18:
        return None
    return int(text)


def add_routes(app: FastAPI, ed: Editor) -> None:
    @app.get("/history", include_in_schema=False)
    async def history(request: Request) -> Response:
        params = request.query_params
        f = filtering(params)
        page = ed.store.history_page(
            f.where,
            before=_number(params.get("before")),
            after=_number(params.get("after")),
            limit=PER_PAGE,
        )
        robot = f.where.robot
        unknown = None
        if not page.total and robot is not None and not ed.store.has_robot(robot):
            # A removed robot still has its history: only a name never seen gets this.
            unknown = f"no changeset touched a robot named {robot!r}"
            unknown += did_you_mean(robot, ed.store.robots())
        return ed.page(
            request,
            "history_list.html",
            status=400 if f.errors else 200,
            f=f,
            page=page,
            actors=ed.store.actors(),
            unknown=unknown,
        )
