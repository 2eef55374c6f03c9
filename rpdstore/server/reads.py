"""The run-time read routes: one per RPD_Server service, plus robots, history, changesets."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import FastAPI, Query, Request
from fastapi.responses import Response

from rpdstore.errors import (
    RpdstoreError,
    UsageError,
)
from rpdstore.query import normal_alias
from rpdstore.server.names import JSON, Text, query_arg
from rpdstore.server.problems import status_of
from rpdstore.server.writes import robot_etag
from rpdstore.store import Store

API = "/api/v1"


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


def add_read_routes(app: FastAPI, store: Store) -> None:
    """Mount the read routes on ``app``."""

    def tag() -> str:
        return f'"r{store.revision()}"'

    def answer(request: Request, make: Callable[[], Any], *, text: bool = False) -> Response:
        etag = tag()
        if request.headers.get("if-none-match") == etag:
            return Response(status_code=304, headers={"ETag": etag})
        try:
            body = make()
        except RpdstoreError as e:
            return JSON({"error": str(e)}, status_code=status_of(e), headers={"ETag": etag})
        if text:
            return Text(body, headers={"ETag": etag})
        return JSON(body, headers={"ETag": etag})

    Robot = Query(default=None, description="The robot; without it, the selected one.")
    read: dict[int | str, dict[str, Any]] = {
        304: {"description": "Not modified: the If-None-Match ETag is still current."},
        400: {"description": "A request that cannot be answered as asked (one line says why)."},
        404: {"description": "No such robot (or none selected), module, alias or parameter."},
        422: {"description": "A malformed request, or a malformed shape_2D."},
        503: {"description": "The store cannot be used (missing, behind head, busy)."},
    }

    @app.get(f"{API}/robot-name", summary="The selected robot (getRobotName)", responses=read)
    async def robot_name(request: Request) -> Response:
        return answer(request, lambda: {"robot": store.robot_name()})

    @app.get(f"{API}/robots", summary="The robots, in RPD_list order", responses=read)
    async def robots(request: Request) -> Response:
        return answer(request, lambda: {"robots": store.robots()})

    @app.get(
        f"{API}/params/{{name:name}}",
        summary="A global parameter or meta-parameter (getParam)",
        responses=read,
    )
    async def param(request: Request, name: str, robot: str | None = Robot) -> Response:
        robot = query_arg(request, "robot", robot)
        return answer(
            request,
            lambda: {
                "robot": robot or store.robot_name(),
                "name": name,
                "value": store.get_param(name, robot),
            },
        )

    @app.get(
        f"{API}/settings/{{module:name}}/{{alias:name}}",
        summary="A module's settings block (getSettingsForModule); text/plain gives the .ini",
        responses=read,
    )
    async def settings(
        request: Request, module: str, alias: str, robot: str | None = Robot
    ) -> Response:
        robot = query_arg(request, "robot", robot)
        if "text/plain" in request.headers.get("accept", ""):
            return answer(
                request, lambda: store.settings_for_module(module, alias, robot), text=True
            )
        return answer(
            request,
            lambda: {
                "robot": robot or store.robot_name(),
                "module": module,
                "alias": normal_alias(alias),
                "config": store.settings_for_module(module, alias, robot),
            },
        )

    @app.get(
        f"{API}/aliases/{{module:name}}",
        summary="A module's aliases (<module>:num_alias)",
        responses=read,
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

        return answer(request, make)

    @app.get(f"{API}/shape", summary="The robot's 2D footprint (shape_2D)", responses=read)
    async def shape(request: Request, robot: str | None = Robot) -> Response:
        robot = query_arg(request, "robot", robot)

        def make() -> dict[str, Any]:
            s = store.shape_2d(robot)
            return {"robot": robot or store.robot_name(), "x": list(s.x), "y": list(s.y)}

        return answer(request, make)

    @app.get(
        f"{API}/devices",
        summary="The robot's logical devices (all, or of one type)",
        responses=read,
    )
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

        return answer(request, make)

    @app.get(
        f"{API}/devices/{{device_id}}/pose",
        summary="A device's pose in the robot frame, for joint values (joint=ID=VALUE)",
        responses=read,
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

        return answer(request, make)

    @app.get(
        f"{API}/robots/{{robot:rpath}}",
        summary="Everything about one robot; its ETag is the robot's revision (for If-Match)",
        responses=read,
    )
    async def robot(request: Request, robot: str) -> Response:
        try:
            view = store.robot_view(robot)
        except RpdstoreError as e:
            return JSON({"error": str(e)}, status_code=status_of(e))
        etag = robot_etag(view.revision)
        if request.headers.get("if-none-match") == etag:
            return Response(status_code=304, headers={"ETag": etag})
        return JSON(view.to_json(), headers={"ETag": etag})

    @app.get(
        f"{API}/history",
        summary="Changesets, newest first (of one robot, if given)",
        responses=read,
    )
    async def history(
        request: Request,
        robot: str | None = Query(default=None, description="Only changesets touching it."),
        limit: int = Query(default=100, ge=1, le=10000),
    ) -> Response:
        robot = query_arg(request, "robot", robot)
        return answer(
            request,
            lambda: {"changesets": [c.to_json() for c in store.history(robot)[:limit]]},
        )

    @app.get(
        f"{API}/changesets/{{changeset}}", summary="A changeset and what it changed", responses=read
    )
    async def changeset(request: Request, changeset: int) -> Response:
        def make() -> dict[str, Any]:
            shown = store.show(changeset)
            return {**shown.info.to_json(), "diff": shown.diff.lines()}

        return answer(request, make)
