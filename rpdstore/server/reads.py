"""The run-time read routes: one per RPD_Server service, plus robots, history, changesets.

Every run-time route takes ``?robot=NAME`` and answers for the selected robot
without it.  Its ETag is the validator of what the answer depends on
(:mod:`rpdstore.server.caching`): the robot's revision, not the store's, so
an edit of one robot leaves the other robots' cached answers valid.  The
validator is read before the content: a commit in between can only make it
older than the content (the next request fetches again), never newer.  A 304
reads nothing but the validator and builds no JSON.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import FastAPI, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel
from starlette.routing import Route

from rpdstore.errors import RpdstoreError, UsageError
from rpdstore.query import ROBOT_NAME, normal_alias
from rpdstore.server import answers
from rpdstore.server.caching import NO_CACHE, none_match, validator
from rpdstore.server.names import JSON, Text, query_arg
from rpdstore.server.problems import problem, status_of
from rpdstore.server.writes import CHANGESET, robot_etag, store_etag
from rpdstore.store import Store

API = "/api/v1"
#: What a run-time answer's representation depends on besides its URL.
VARY = "Accept-Encoding"
#: ... and the settings', which have a text/plain variant.
VARY_TEXT = "Accept, Accept-Encoding"

_IF_NONE_MATCH = {
    "parameters": [
        {
            "name": "If-None-Match",
            "in": "header",
            "required": False,
            "description": "ETags the client holds (W/ too, a list, or *): 304 if one is current.",
            "schema": {"type": "string"},
        }
    ]
}
_HEADERS = {
    "ETag": {
        "description": '"cN" (?robot=), "sN" (the selected robot), "rN" (the store);'
        " -text for text/plain; W/ when gzip-compressed.",
        "schema": {"type": "string"},
    },
    "Cache-Control": {"description": "no-cache: revalidate first.", "schema": {"type": "string"}},
}
_READ: dict[int | str, dict[str, Any]] = {
    200: {"description": "The answer.", "headers": _HEADERS},
    304: {
        "description": "Not modified: If-None-Match holds the current ETag.",
        "headers": _HEADERS,
    },
    400: problem("A request that cannot be answered as asked (one line says why)."),
    404: problem("No such robot (or none selected), module, alias, parameter or device."),
    422: problem(
        "A malformed request, or a value JSON cannot carry (a malformed or infinite shape_2D)."
    ),
    503: problem("The store cannot be used (missing, behind head, busy)."),
}
_SETTINGS_READ = {
    **_READ,
    200: {**_READ[200], "content": {"text/plain": {"schema": {"type": "string"}}}},
}
_URDF_READ = {
    **_READ,
    200: {
        "description": "The robot's URDF, as export-ros writes it.",
        "headers": _HEADERS,
        "content": {"application/xml": {"schema": {"type": "string"}}},
    },
}


class XML(Text):
    """An XML document (a URDF), its text as :class:`Text` sends it."""

    media_type = "application/xml"


def _joints(values: list[str]) -> dict[int, float]:
    out: dict[int, float] = {}
    for v in values:
        dev, eq, value = v.partition("=")
        try:
            if not eq:
                raise ValueError
            out[int(dev)] = float(value)
        except ValueError:
            raise UsageError(f"joint {v!r}: expected DEVICE_ID=VALUE, e.g. joint=3=45") from None
    return out


def _not_modified(etag: str, vary: str | None = None) -> Response:
    """A 304 with the headers its 200 would have had (RFC 9110 §15.4.5)."""
    headers = {"ETag": etag, "Cache-Control": NO_CACHE}
    if vary is not None:
        headers["Vary"] = vary
    return Response(status_code=304, headers=headers)


def answer(
    request: Request,
    etag: str | None,
    make: Callable[[], Any],
    *,
    text: bool = False,
    vary: str = VARY,
    kind: type[Text] = Text,
) -> Response:
    """``make()``'s answer with its ``etag``, or 304 if If-None-Match holds it.

    ``etag`` None: no validator (the robot is unknown or none is selected, so
    ``make`` raises, or it appeared since the validator was read).
    """
    matched = None if etag is None else none_match(request.headers.get("if-none-match"), etag)
    if matched is not None and matched != "*":
        return _not_modified(matched, vary)
    try:
        body = make()
    except RpdstoreError as e:
        return JSON(
            {"error": str(e)}, status_code=status_of(e), headers={"Cache-Control": NO_CACHE}
        )
    if matched == "*" and etag is not None:  # a current representation exists
        return _not_modified(etag, vary)
    headers = {"Cache-Control": NO_CACHE, "Vary": vary}
    if etag is not None:
        headers["ETag"] = etag
    # JSON refuses inf and nan: no answer holds one (parse_shape and the pose refuse them).
    return kind(body, headers=headers) if text else JSON(body, headers=headers)


def add_read_routes(app: FastAPI, store: Store) -> None:
    """Mount the read routes on ``app``."""

    def about(robot: str | None, *, text: bool = False) -> str | None:
        """The validator of an answer about ``robot`` (None: the selected one)."""
        revision = store.answer_revision(robot)
        return None if revision is None else validator(revision, robot, text=text)

    def whole_store() -> str:
        return store_etag(store.revision())

    def read(
        path: str,
        summary: str,
        model: type[BaseModel],
        responses: dict[int | str, Any] = _READ,
        *,
        plain: bool = False,
    ) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        documented = app.get(
            f"{API}{path}",
            summary=summary,
            response_model=model,
            responses=responses,
            openapi_extra=_IF_NONE_MATCH,
        )

        def register(endpoint: Callable[..., Any]) -> Callable[..., Any]:
            if plain:
                # A RPD_Server service takes names in its path and ?robot=, nothing
                # FastAPI must validate, and its per-request machinery (parameter
                # solving, validation) was a fifth of a settings read's CPU: Starlette
                # serves it, in front of the FastAPI route, which only the spec sees.
                async def served(request: Request) -> Response:
                    robot = request.query_params.get("robot")
                    return await endpoint(request, **request.path_params, robot=robot)  # type: ignore[no-any-return]

                app.router.routes.insert(0, Route(f"{API}{path}", served, methods=["GET"]))
            return documented(endpoint)

        return register

    Robot = Query(default=None, description="The robot; without it, the selected one.")

    @read(
        "/robot-name",
        "The selected robot (getRobotName), or the named one",
        answers.RobotName,
        plain=True,
    )
    async def robot_name(request: Request, robot: str | None = Robot) -> Response:
        robot = query_arg(request, "robot", robot)
        return answer(request, about(robot), lambda: {"robot": store.get_param(ROBOT_NAME, robot)})

    @read("/robots", "The robots, in RPD_list order", answers.Robots)
    async def robots(request: Request) -> Response:
        return answer(request, whole_store(), lambda: {"robots": store.robots()})

    @read(
        "/params/{name:name}",
        "A global parameter or meta-parameter (getParam)",
        answers.Param,
        plain=True,
    )
    async def param(request: Request, name: str, robot: str | None = Robot) -> Response:
        robot = query_arg(request, "robot", robot)
        return answer(
            request,
            about(robot),
            lambda: {
                "robot": robot or store.robot_name(),
                "name": name,
                "value": store.get_param(name, robot),
            },
        )

    @read(
        "/settings/{module:name}/{alias:name}",
        "A module's settings block (getSettingsForModule); text/plain gives the .ini",
        answers.Settings,
        _SETTINGS_READ,
        plain=True,
    )
    async def settings(
        request: Request, module: str, alias: str, robot: str | None = Robot
    ) -> Response:
        robot = query_arg(request, "robot", robot)
        if "text/plain" in request.headers.get("accept", ""):
            return answer(
                request,
                about(robot, text=True),
                lambda: store.settings_for_module(module, alias, robot),
                text=True,
                vary=VARY_TEXT,
            )
        return answer(
            request,
            about(robot),
            lambda: {
                "robot": robot or store.robot_name(),
                "module": module,
                "alias": normal_alias(alias),
                "config": store.settings_for_module(module, alias, robot),
            },
            vary=VARY_TEXT,
        )

    @read(
        "/aliases/{module:name}",
        "A module's aliases (<module>:num_alias)",
        answers.Aliases,
        plain=True,
    )
    async def aliases(request: Request, module: str, robot: str | None = Robot) -> Response:
        robot = query_arg(request, "robot", robot)

        def make() -> dict[str, Any]:
            names = store.aliases(module, robot)
            return {
                "robot": robot or store.robot_name(),
                "module": module,
                "num_alias": len(names),
                "aliases": names,
            }

        return answer(request, about(robot), make)

    @read("/shape", "The robot's 2D footprint (shape_2D)", answers.Shape, plain=True)
    async def shape(request: Request, robot: str | None = Robot) -> Response:
        robot = query_arg(request, "robot", robot)

        def make() -> dict[str, Any]:
            s = store.shape_2d(robot)
            return {"robot": robot or store.robot_name(), "x": list(s.x), "y": list(s.y)}

        return answer(request, about(robot), make)

    @read("/devices", "The robot's logical devices (all, or of one type)", answers.Devices)
    async def devices(
        request: Request,
        robot: str | None = Robot,
        type: str | None = Query(default=None, description="Only devices of this type."),
    ) -> Response:
        robot = query_arg(request, "robot", robot)
        type = query_arg(request, "type", type)

        def make() -> dict[str, Any]:
            found = (
                store.all_logical_devices(robot)
                if type is None
                else store.find_logical_devices_by_type(type, robot)
            )
            return {"robot": robot or store.robot_name(), "devices": [d.to_json() for d in found]}

        return answer(request, about(robot), make)

    @read(
        "/devices/{device_id}/pose",
        "A device's pose in the robot frame, for joint values (joint=ID=VALUE)",
        answers.DevicePose,
    )
    async def pose(
        request: Request,
        device_id: int,
        robot: str | None = Robot,
        joint: list[str] = Query(default=[], description="ID=VALUE, repeatable."),  # noqa: B008
    ) -> Response:
        robot = query_arg(request, "robot", robot)

        def make() -> dict[str, Any]:
            found = store.logical_device_pose(device_id, _joints(joint), robot)
            return {"robot": robot or store.robot_name(), **found.to_json()}

        return answer(request, about(robot), make)

    # Before the robot resource, whose name takes the rest of the path.
    @app.get(
        f"{API}/robots/{{robot:rpath}}/urdf",
        summary="The robot's URDF: robot_state_publisher's robot_description",
        responses=_URDF_READ,
        openapi_extra=_IF_NONE_MATCH,
    )
    async def urdf(request: Request, robot: str) -> Response:
        return answer(request, about(robot), lambda: store.urdf(robot), text=True, kind=XML)

    @read(
        "/robots/{robot:rpath}",
        "Everything about one robot; its ETag is the robot's revision (for If-Match)",
        answers.RobotResource,
    )
    async def robot(request: Request, robot: str) -> Response:
        try:
            view = store.robot_view(robot)
        except RpdstoreError as e:
            return JSON({"error": str(e)}, status_code=status_of(e))
        # The robot's own snapshot, not a validator read before it: If-Match compares it.
        etag = robot_etag(view.revision)
        matched = none_match(request.headers.get("if-none-match"), etag)
        if matched is not None:
            return _not_modified(etag if matched == "*" else matched)
        return JSON(view.to_json(), headers={"ETag": etag, "Cache-Control": NO_CACHE})

    @read("/history", "Changesets, newest first (of one robot, if given)", answers.History)
    async def history(
        request: Request,
        robot: str | None = Query(default=None, description="Only changesets touching it."),
        limit: int = Query(default=100, ge=1, le=10000),
    ) -> Response:
        robot = query_arg(request, "robot", robot)
        return answer(
            request,
            whole_store(),
            lambda: {"changesets": [c.to_json() for c in store.history(robot)[:limit]]},
        )

    @read("/changesets/{changeset}", "A changeset and what it changed", answers.ChangesetDiff)
    async def changeset(request: Request, changeset: int = CHANGESET) -> Response:
        def make() -> dict[str, Any]:
            shown = store.show(changeset)
            return {**shown.info.to_json(), "diff": shown.diff.lines()}

        return answer(request, whole_store(), make)
