"""Profiles over HTTP: read them, edit them, set what a robot inherits, explain a value.

A profile's name may hold ``/`` (``model/PatrolBot``): in a path it is sent as
it is, or with ``/`` as ``%2F``; the name takes every segment up to the route's
own suffix (``/params/NAME``, ``/settings/MODULE/ALIAS``).  So a profile whose
name ends in such a suffix cannot be edited over HTTP (rename it in the CLI).
The robot routes (``/robots/{robot}/profiles``, ``/robots/{robot}/explain``)
take the robot's name the same way.

Every write needs the bearer token, like the other write routes, and is one
changeset.  Profile edits span every robot inheriting the profile, so they take
no ``If-Match``: they are not conditional.  A write answers the changeset
(none: nothing changed), the robots whose effective RPD changed and how many
inherit the profile; ``?dry_run=true`` writes nothing and answers each robot's
change as diff lines instead.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from fastapi import APIRouter, Depends, FastAPI, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from pydantic import BaseModel, Field

from rpdstore.db.layering import layer_json
from rpdstore.diff import diff_fleets
from rpdstore.errors import RpdstoreError
from rpdstore.model import Fleet
from rpdstore.server.auth import Auth
from rpdstore.server.bodies import KeyBody, ParamBody
from rpdstore.server.names import JSON, query_arg
from rpdstore.server.problems import problem, status_of
from rpdstore.server.writes import _bearer
from rpdstore.store import ProfileEdit, Store

API = "/api/v1"

# -- what the routes take and answer ----------------------------------------------------


class NewProfileBody(BaseModel):
    name: str = Field(description="The profile's name, e.g. model/PatrolBot.")
    message: str | None = None


class TableBody(BaseModel):
    config: str = Field(description="The whole .ini text of the settings table.")


class RobotProfilesBody(BaseModel):
    profiles: list[str] = Field(description="Least specific first; empty: inherit none.")
    adopt: bool = Field(
        default=False,
        description="Take the values the added profiles define from them (drop the robot's own).",
    )


class ProfileSummary(BaseModel):
    name: str
    robots: int = Field(description="How many robots inherit it.")
    params: int
    tables: int
    keys: int


class ProfileList(BaseModel):
    profiles: list[ProfileSummary] = Field(description="By name.")


class ProfileLayer(BaseModel):
    name: str
    params: list[list[str]] = Field(description="[name, value] each.")
    tables: list[list[str]] = Field(description="[module, alias, config] each.")
    keys: list[list[str | None]] = Field(description="[module, alias, section, key, value].")
    unset_params: list[str]
    unset_tables: list[list[str]] = Field(description="[module, alias] each.")
    robots: list[str] = Field(description="The robots inheriting it.")


class RobotProfiles(BaseModel):
    robot: str
    profiles: list[str] = Field(description="Least specific first.")


class Setter(BaseModel):
    layer: str
    value: str | None
    how: str = Field(description="param, key, table, unset or shadowed.")
    line: int | None
    table: str | None


class ExplanationBody(BaseModel):
    robot: str
    what: str
    value: str | None = Field(description="The effective value; none: not set.")
    layers: list[Setter] = Field(description="Most specific first: the first gave the value.")


class RobotChange(BaseModel):
    robot: str
    diff: list[str]


class ProfileWritten(BaseModel):
    changeset: int | None = Field(description="The new changeset; none: nothing written.")
    dry_run: bool
    users: int = Field(description="How many robots inherit the profile (1 for a robot edit).")
    changed: int = Field(description="How many robots' effective RPD changed.")
    robots: list[str] = Field(description="Those robots.")
    changes: list[RobotChange] = Field(description="Each robot's change (a dry run only).")


def _responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    text = {
        400: "The edit cannot be made (one line says why).",
        401: "No or a wrong bearer token.",
        403: "The server runs without a write token (read-only).",
        404: "No such profile, robot, parameter, table or key.",
        409: "The profile exists already, or robots inherit it.",
        503: "The store cannot be used (missing, read-only, busy, behind head).",
    }
    return {c: problem(text[c]) for c in codes}


READ = _responses(400, 404, 503)
WRITE = _responses(400, 401, 403, 404, 409, 503)
DRY_RUN = Query(default=False, description="Answer each robot's change; write nothing.")


def written(done: ProfileEdit) -> dict[str, Any]:
    """A profile edit's answer: per-robot diff lines only for a dry run (a real edit of a
    fleet-wide profile would otherwise answer the whole fleet)."""
    d = done.done
    changes = []
    if done.dry_run:
        for before, after in d.changed:
            lines = diff_fleets(Fleet((before,)), Fleet((after,)), "now", "after").lines()
            changes.append({"robot": after.name, "diff": lines})
    return {
        "changeset": done.changeset,
        "dry_run": done.dry_run,
        "users": d.users,
        "changed": len(d.changed),
        "robots": list(d.robots),
        "changes": changes,
    }


def add_profile_routes(app: FastAPI, store: Store, auth: Auth | None) -> None:
    """Mount the profile routes on ``app`` (``auth`` None: every write answers 403).

    Mount them before the robot resource ``/robots/{robot}``, whose name takes the
    rest of the path: ``/robots/Scout/profiles`` must reach these routes first.
    """
    router = APIRouter(prefix=API)
    writes = APIRouter(prefix=API, dependencies=[Depends(_bearer)])

    def failed(e: RpdstoreError) -> JSON:
        return JSON({"error": str(e)}, status_code=status_of(e))

    async def read(make: Callable[[], Any]) -> Response:
        try:
            return JSON(await run_in_threadpool(make))
        except RpdstoreError as e:
            return failed(e)

    def refused(request: Request) -> JSON | None:
        if auth is None:
            return JSON(
                {"error": "this server is read-only (started without a write token)"},
                status_code=403,
            )
        if not auth.bearer(request.headers.get("authorization")):
            return JSON(
                {
                    "error": "writes need 'Authorization: Bearer TOKEN' "
                    "(rpdstore serve prints which file holds it)"
                },
                status_code=401,
                headers={"WWW-Authenticate": "Bearer"},
            )
        return None

    def actor(request: Request) -> str:
        return request.headers.get("x-rpdstore-actor") or "http"

    async def write(
        request: Request, edit: Callable[[str], ProfileEdit], status: int = 200
    ) -> Response:
        denied = refused(request)
        if denied is not None:
            return denied
        store.engine(write=True)  # open for writing on the event loop, not in a thread
        try:
            done = await run_in_threadpool(edit, actor(request))
        except RpdstoreError as e:
            return failed(e)
        return JSON(written(done), status_code=status)

    # -- reads ---------------------------------------------------------------------------

    @router.get(
        "/profiles", summary="Every profile, with what it holds", response_model=ProfileList
    )
    async def profiles(request: Request) -> Response:
        def make() -> dict[str, Any]:
            return {
                "profiles": [
                    {
                        "name": n,
                        "robots": k,
                        "params": len(la.params),
                        "tables": len(la.tables),
                        "keys": len(la.keys),
                    }
                    for n, la, k in store.profiles()
                ]
            }

        return await read(make)

    @router.get(
        "/robots/{robot:rpath}/profiles",
        summary="The profiles a robot inherits",
        response_model=RobotProfiles,
        responses=READ,
    )
    async def robot_profiles(request: Request, robot: str) -> Response:
        robot = store.queries.stored_robot(robot)
        return await read(lambda: {"robot": robot, "profiles": list(store.robot_profiles(robot))})

    @router.get(
        "/robots/{robot:rpath}/explain",
        summary="Where a robot's parameter (?param=) or key (?module=&alias=&key=) comes from",
        response_model=ExplanationBody,
        responses=READ,
    )
    async def explain(
        request: Request,
        robot: str,
        param: str | None = Query(default=None, description="A global parameter."),
        module: str | None = Query(default=None, description="A key's module."),
        alias: str | None = Query(default=None, description="A key's alias."),
        key: str | None = Query(default=None, description="The key."),
        section: str | None = Query(default=None, description="The key's [section]."),
    ) -> Response:
        robot = store.queries.stored_robot(robot)
        args = {
            n: query_arg(request, n, v)
            for n, v in (
                ("param", param),
                ("module", module),
                ("alias", alias),
                ("key", key),
                ("section", section),
            )
        }
        return await read(lambda: store.explain(robot, **args).to_json(robot))

    # -- writes --------------------------------------------------------------------------
    # The routes with a suffix come before those the bare name ends: the name takes
    # the rest of the path.

    @writes.put(
        "/profiles/{profile:rpath}/params/{name:name}",
        summary="Set a profile's global parameter",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def put_param(
        request: Request, profile: str, name: str, body: ParamBody, dry_run: bool = DRY_RUN
    ) -> Response:
        return await write(
            request,
            lambda who: store.profile_set_param(
                profile, name, body.value, dry_run=dry_run, actor=who
            ),
        )

    @writes.delete(
        "/profiles/{profile:rpath}/params/{name:name}",
        summary="Remove a profile's global parameter",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def delete_param(
        request: Request, profile: str, name: str, dry_run: bool = DRY_RUN
    ) -> Response:
        return await write(
            request,
            lambda who: store.profile_unset_param(profile, name, dry_run=dry_run, actor=who),
        )

    @writes.put(
        "/profiles/{profile:rpath}/settings/{module:name}/{alias:name}",
        summary="Set a profile's whole settings table",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def put_table(
        request: Request,
        profile: str,
        module: str,
        alias: str,
        body: TableBody,
        dry_run: bool = DRY_RUN,
    ) -> Response:
        return await write(
            request,
            lambda who: store.profile_set_settings(
                profile, module, alias, body.config, dry_run=dry_run, actor=who
            ),
        )

    @writes.patch(
        "/profiles/{profile:rpath}/settings/{module:name}/{alias:name}",
        summary="Set one key of a profile's settings table",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def patch_key(
        request: Request,
        profile: str,
        module: str,
        alias: str,
        body: KeyBody,
        dry_run: bool = DRY_RUN,
    ) -> Response:
        return await write(
            request,
            lambda who: store.profile_set_key(
                profile,
                module,
                alias,
                body.key,
                body.value,
                section=body.section,
                dry_run=dry_run,
                actor=who,
            ),
        )

    @writes.delete(
        "/profiles/{profile:rpath}/settings/{module:name}/{alias:name}/keys/{key:name}",
        summary="Remove one key setting of a profile",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def delete_key(
        request: Request,
        profile: str,
        module: str,
        alias: str,
        key: str,
        section: str | None = Query(default=None, description="The key's [section]."),
        dry_run: bool = DRY_RUN,
    ) -> Response:
        section = query_arg(request, "section", section)
        return await write(
            request,
            lambda who: store.profile_unset_key(
                profile, module, alias, key, section=section, dry_run=dry_run, actor=who
            ),
        )

    @writes.delete(
        "/profiles/{profile:rpath}/settings/{module:name}/{alias:name}",
        summary="Remove a profile's whole settings table",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def delete_table(
        request: Request, profile: str, module: str, alias: str, dry_run: bool = DRY_RUN
    ) -> Response:
        return await write(
            request,
            lambda who: store.profile_remove_settings(
                profile, module, alias, dry_run=dry_run, actor=who
            ),
        )

    @writes.put(
        "/robots/{robot:rpath}/profiles",
        summary="Set the profiles a robot inherits (its RPD stays, unless adopt)",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def put_robot_profiles(
        request: Request, robot: str, body: RobotProfilesBody, dry_run: bool = DRY_RUN
    ) -> Response:
        robot = store.queries.stored_robot(robot)
        return await write(
            request,
            lambda who: store.set_robot_profiles(
                robot, body.profiles, adopt=body.adopt, dry_run=dry_run, actor=who
            ),
        )

    @writes.post(
        "/profiles",
        summary="Create an empty profile",
        status_code=201,
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def post_profile(request: Request, body: NewProfileBody) -> Response:
        return await write(
            request,
            lambda who: store.create_profile(body.name, actor=who, message=body.message),
            status=201,
        )

    @writes.delete(
        "/profiles/{profile:rpath}",
        summary="Remove a profile no robot inherits",
        response_model=ProfileWritten,
        responses=WRITE,
    )
    async def delete_profile(request: Request, profile: str) -> Response:
        return await write(request, lambda who: store.remove_profile(profile, actor=who))

    # The bare profile read last of the /profiles/... GETs (there are none other).
    @router.get(
        "/profiles/{profile:rpath}",
        summary="A profile's layer, and the robots inheriting it",
        response_model=ProfileLayer,
        responses=READ,
    )
    async def profile(request: Request, profile: str) -> Response:
        def make() -> dict[str, Any]:
            info = store.profile(profile)
            return {"name": info.name, **layer_json(info.layer), "robots": list(info.robots)}

        return await read(make)

    app.include_router(writes)
    app.include_router(router)
