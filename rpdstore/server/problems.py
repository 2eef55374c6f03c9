"""How the server answers an error: its status, and one shape for every error body.

Every error is ``{"error": "<one line>"}``: rpdstore's own errors (:func:`status_of`),
and what FastAPI and Starlette answer themselves (:func:`install`): a request that
fails validation (422, naming the parameter), an unknown route (404), a method
the route lacks (405, with ``Allow``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException

from rpdstore.errors import (
    ConflictError,
    NotFoundError,
    RpdstoreError,
    ShapeError,
    StaleError,
    StoreError,
)
from rpdstore.server.names import JSON


class Problem(BaseModel):
    """Every error body (some carry more: a 412 the current state)."""

    error: str = Field(description="What went wrong, in one line.")


def problem(description: str) -> dict[str, Any]:
    """An OpenAPI response whose body is a :class:`Problem`."""
    return {"model": Problem, "description": description}


#: What any operation may answer before its route runs: every route documents them.
EVERY_ROUTE: dict[int | str, dict[str, Any]] = {
    405: problem("The path does not take this method (Allow lists those it takes)."),
    422: problem("A malformed request: the line names the parameter and the problem."),
}


def status_of(e: RpdstoreError) -> int:
    """The HTTP status of an error rpdstore raised on purpose."""
    if isinstance(e, StaleError):
        return 412
    if isinstance(e, NotFoundError):
        return 404
    if isinstance(e, ConflictError):
        return 409
    if isinstance(e, ShapeError):
        return 422
    if isinstance(e, StoreError):
        return 503
    return 400  # UsageError, EditError, InputError...


def _where(loc: Sequence[int | str]) -> str:
    """``('query', 'wait')`` as ``query parameter 'wait'``; body fields as a dotted path."""
    if not loc:
        return "request"
    kind, rest = str(loc[0]), loc[1:]
    path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in rest).lstrip(".")
    if kind == "body":
        return f"body field {path!r}" if path else "body"
    if kind in ("query", "path", "header", "cookie"):
        noun = "header" if kind == "header" else f"{kind} parameter"
        return f"{noun} {path!r}" if path else noun
    return f"{kind} {path!r}" if path else kind


def validation_line(errors: Sequence[Any]) -> str:
    """A validation failure's one line: the first problem, and how many more there are."""
    if not errors:
        return "malformed request"
    first = errors[0]
    message = " ".join(str(first.get("msg", "invalid")).split())
    line = f"{_where(first.get('loc', ()))}: {message}"
    if len(errors) > 1:
        line += f" (and {len(errors) - 1} more)"
    return line


async def _invalid(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)
    return JSON({"error": validation_line(exc.errors())}, status_code=422)


async def _http_error(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, HTTPException)
    if exc.status_code == 404:
        line = f"no such route: {request.method} {request.url.path}"
    elif exc.status_code == 405:
        allowed = _allowed(request, (exc.headers or {}).get("Allow", ""))
        line = f"{request.url.path} does not take {request.method}; it takes {allowed}"
        return JSON(
            {"error": line}, status_code=405, headers={**(exc.headers or {}), "Allow": allowed}
        )
    else:
        line = " ".join(str(exc.detail).split())
    return JSON({"error": line}, status_code=exc.status_code, headers=exc.headers)


#: The methods the routes take, in the order Allow lists them.
_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")


def _allowed(request: Request, routed: str) -> str:
    """The methods the path takes, as the spec documents them (``routed``: Starlette's
    Allow, for a path the spec does not hold).

    Starlette names only the first matching route's methods: ``/robots`` takes GET
    from the reads and POST from the writes, and ``/robots/{robot}``'s robot takes
    the rest of the path, so a write's path would get the robot resource's GET.
    """
    path = request.scope.get("path", "")
    taken: set[str] = set()
    for pattern, methods in _spec_paths(request.app).items():
        if pattern.fullmatch(path):
            taken |= methods
    if not taken:
        taken = {m.strip() for m in routed.split(",") if m.strip()}
    if "GET" in taken:
        taken.add("HEAD")  # rpdstore.server.transfer answers it
    return ", ".join(m for m in _METHODS if m in taken)


def _pattern(template: str) -> re.Pattern[str]:
    """``/robots/{robot}`` as a pattern of paths: a ``{parameter}`` is one segment."""
    parts = template.split("/")
    return re.compile("/".join("[^/]+" if p.startswith("{") else re.escape(p) for p in parts))


def _spec_paths(app: FastAPI) -> dict[re.Pattern[str], set[str]]:
    """Each path of the app's spec as a pattern (a parameter is one segment), with its
    methods; made once per app."""
    made: dict[re.Pattern[str], set[str]] | None = getattr(app.state, "spec_paths", None)
    if made is None:
        made = {
            _pattern(path): {m.upper() for m in item if m.upper() in _METHODS}
            for path, item in app.openapi().get("paths", {}).items()
        }
        app.state.spec_paths = made
    return made


def install(app: FastAPI) -> None:
    """Make FastAPI's and Starlette's own errors answer the one error shape."""
    app.add_exception_handler(RequestValidationError, _invalid)
    app.add_exception_handler(HTTPException, _http_error)
    app.add_exception_handler(RpdstoreError, _ours)


async def _ours(request: Request, exc: Exception) -> Response:
    """One of our errors that no route turned into an answer itself (from a dependency)."""
    assert isinstance(exc, RpdstoreError)
    return JSON({"error": str(exc)}, status_code=status_of(exc))
