"""The write API: edits, bulk edits and reverts over HTTP, each one changeset.

Every write needs ``Authorization: Bearer TOKEN`` (401 without).  Concurrency
is optimistic: a robot's ``ETag`` is ``"cN"``, N the newest changeset that
touched it (``GET /api/v1/robots/{robot}``).  A write to one robot must send
it back as ``If-Match`` (428 without); if the robot moved on meanwhile the
answer is 412 with the robot as it is now, and nothing is written.  Bulk
edits and reverts span robots, so they match the store's ETag ``"rN"`` (that
of ``/robots``, ``/history`` and ``/changesets/N``) instead.  ``If-Match: *``
writes whatever the revision.  A success answers the new ETag.

The checks run inside the write's own transaction, after its lock: of two
writers based on the same revision exactly one succeeds.
"""

from __future__ import annotations

import glob
from collections.abc import Callable
from typing import Any, Literal
from urllib.parse import unquote

from fastapi import APIRouter, Depends, Path, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from fastapi.security import HTTPBearer

from rpdstore.db.timeline import Expect
from rpdstore.edit import NewDevice
from rpdstore.errors import NotFoundError, RpdstoreError, StaleError, UsageError
from rpdstore.history import Reverted
from rpdstore.legacy_names import as_imported, has_surrogates
from rpdstore.server.auth import Auth
from rpdstore.server.bodies import (
    BulkBody,
    DeviceBody,
    KeyBody,
    NewRobotBody,
    ParamBody,
    RenameBody,
    RevertBody,
    SettingsBody,
    Written,
)
from rpdstore.server.names import JSON
from rpdstore.server.problems import problem, status_of
from rpdstore.store import Edited, Store

API = "/api/v1"
ACTOR_HEADER = "x-rpdstore-actor"


def robot_etag(revision: int) -> str:
    return f'"c{revision}"'


def store_etag(revision: int) -> str:
    return f'"r{revision}"'


def exactly(name: str) -> str:
    """``name`` as a pattern matching only itself: the store's edits take globs."""
    return glob.escape(name)


def reverted(r: Reverted) -> Edited:
    """A revert's outcome as the other writes report theirs."""
    return Edited(r.changeset, r.robots)


def _error(status: int, message: str, **extra: Any) -> JSON:
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else None
    return JSON({"error": message, **extra}, status_code=status, headers=headers)


def parse_if_match(header: str | None, prefix: str) -> int | Literal["*"] | None:
    """The revision an ``If-Match`` names (``"cN"``/``"rN"``), ``*``, or None when absent.

    A value that names no revision of the kind (``"x"``, a store ETag sent to a
    robot write) can match nothing: it raises :class:`NoMatch`, answered 412.
    """
    if header is None:
        return None
    value = header.strip()
    if value == "*":
        return "*"
    # A weak tag (W/"...") never matches: If-Match compares strongly (RFC 9110 13.1.1).
    body = value[1:-1] if len(value) >= 2 and value[0] == value[-1] == '"' else ""
    if body.startswith(prefix) and body[1:].isascii() and body[1:].isdigit():
        return int(body[1:])
    raise NoMatch(f"If-Match {header!r} is not an ETag of this resource ('\"{prefix}N\"')")


class NoMatch(Exception):
    """An If-Match that cannot match: its one-line reason."""


def _responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    text = {
        400: "The edit cannot be made (one line says why).",
        401: "No or a wrong bearer token.",
        403: "The server runs without a write token (read-only).",
        404: "No such robot, table, device or changeset.",
        409: "The edit conflicts with the store (a name taken, a revert over later changes).",
        412: "The robot (or store) moved past the If-Match revision: the current state comes back.",
        428: "If-Match is required.",
        503: "The store cannot be written (read-only, busy, behind head).",
    }
    return {c: problem(text[c]) for c in codes}


ROBOT_WRITE = _responses(400, 401, 403, 404, 409, 412, 428, 503)
STORE_WRITE = _responses(400, 401, 403, 404, 409, 412, 428, 503)
CREATE = _responses(400, 401, 403, 404, 409, 503)


_bearer = HTTPBearer(auto_error=False, description="The token rpdstore serve keeps in its file.")


#: A changeset id in a path: ids are 32-bit INTEGERs (PostgreSQL refuses a larger one).
CHANGESET = Path(ge=1, le=2**31 - 1, description="The changeset's id.")

#: If-Match as the spec declares it: required (428 without), read by the routes
#: themselves (a missing one is 428, not FastAPI's 422).
IF_MATCH = {
    "parameters": [
        {
            "name": "If-Match",
            "in": "header",
            "required": True,
            "description": 'The ETag the write is based on: "cN" (robot) or "rN" (store); * any.',
            "schema": {"type": "string"},
        }
    ]
}


def add_write_routes(app: Any, store: Store, auth: Auth | None) -> None:
    """Mount the write routes on ``app`` (``auth`` None: every write answers 403)."""

    def stored_names(request: Request) -> None:
        """The path's names as the store holds them, before the route reads them.

        A name holding ``\\udcXX`` escapes (a legacy name's bytes, sent as
        such): the robot is the one the importer decoded from those bytes, and a
        parameter, module or alias name those bytes decoded as the importer
        would.  (From a URL every escape is a byte, which latin-1 always takes.)
        """
        params = request.scope.get("path_params", {})
        if isinstance(params.get("robot"), str):
            params["robot"] = store.queries.stored_robot(params["robot"])
        for key in ("name", "module", "alias"):
            value = params.get(key)
            if isinstance(value, str) and has_surrogates(value):
                params[key] = as_imported({key: value})[0][key]

    # stored_names runs before the routes' path parameters are read.
    router = APIRouter(prefix=API, dependencies=[Depends(_bearer), Depends(stored_names)])

    def refused(request: Request) -> JSON | None:
        if auth is None:
            return _error(403, "this server is read-only (started without a write token)")
        if not auth.bearer(request.headers.get("authorization")):
            return _error(
                401,
                "writes need 'Authorization: Bearer TOKEN' "
                "(rpdstore serve prints which file holds it)",
            )
        return None

    def actor(request: Request) -> str:
        return request.headers.get(ACTOR_HEADER) or "http"

    async def run(
        write: Callable[[], Edited], etag: Callable[[Edited], str], status: int = 200
    ) -> Response:
        store.engine(write=True)  # open for writing here, on the event loop, not in a thread
        done = await run_in_threadpool(write)
        tag = etag(done)
        body = Written(changeset=done.changeset, robots=list(done.robots), etag=tag)
        return JSON(body.model_dump(), status_code=status, headers={"ETag": tag})

    async def robot_write(
        request: Request,
        robot: str,
        write: Callable[[Expect | None], Edited],
        target: str | None = None,
    ) -> Response:
        """A write to one robot (``target``: its name after the write, if it changes)."""
        denied = refused(request)
        if denied is not None:
            return denied
        after = target or robot
        try:
            ambiguous = shadowed(request, robot)
            if ambiguous is not None:
                return _error(409, ambiguous)
            seen = parse_if_match(request.headers.get("if-match"), "c")
            if seen is None:
                return _error(
                    428, f"send If-Match with robot {robot!r}'s ETag (GET {API}/robots/{robot})"
                )
            expect = None if seen == "*" else Expect({robot: seen})

            def etag(done: Edited) -> str:
                # From the write itself, not a read after it: another writer may
                # have committed since, and its revision must not pass as ours.
                if done.changeset is not None and after in done.robots:
                    return robot_etag(done.changeset)
                return robot_etag(seen if isinstance(seen, int) else _robot_rev(after))

            return await run(lambda: write(expect), etag)
        except StaleError as e:
            return _stale(e)
        except NoMatch as e:
            return _stale(StaleError(robot, -1, _robot_rev(robot)), str(e))
        except RpdstoreError as e:
            return _failed(e)

    def shadowed(request: Request, robot: str) -> str | None:
        """Why the path is ambiguous: the whole rest of it names a robot too."""
        rest = unquote(str(request.scope.get("path", ""))[len(f"{API}/robots/") :])
        # ``robot`` is as the store names it (stored_names): so must be the rest.
        rest = store.queries.stored_robot(rest)
        if rest != robot and store.has_robot(rest):
            return (
                f"the path names robot {robot!r} and robot {rest!r} as well; "
                "rename one of them to edit it over HTTP"
            )
        return None

    def _robot_rev(robot: str) -> int:
        try:
            return store.robot_revision(robot)
        except NotFoundError:
            return 0

    def _stale(e: StaleError, message: str | None = None) -> JSON:
        if e.robot is None:
            rev = store.revision()
            return JSON(
                {"error": message or str(e), "revision": rev},
                status_code=412,
                headers={"ETag": store_etag(rev)},
            )
        try:
            current: dict[str, Any] | None = store.robot_view(e.robot).to_json()
        except NotFoundError:
            current = None  # removed meanwhile
        return JSON(
            {"error": message or str(e), "current": current},
            status_code=412,
            headers={"ETag": robot_etag(e.current)},
        )

    @router.put(
        "/robots/{robot:rpath}/params/{name:name}",
        summary="Set a global parameter",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def put_param(request: Request, robot: str, name: str, body: ParamBody) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.set_param(
                name, body.value, robots=[exactly(robot)], actor=actor(request), expect=ex
            ),
        )

    @router.delete(
        "/robots/{robot:rpath}/params/{name:name}",
        summary="Remove a global parameter",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def delete_param(request: Request, robot: str, name: str) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.unset_param(
                name, robots=[exactly(robot)], actor=actor(request), expect=ex
            ),
        )

    @router.put(
        "/robots/{robot:rpath}/settings/{module:name}/{alias:name}",
        summary="Set (or add) a module alias's settings text",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def put_settings(
        request: Request, robot: str, module: str, alias: str, body: SettingsBody
    ) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.set_settings(
                module,
                alias,
                body.config,
                robots=[exactly(robot)],
                allow_named_alias=body.allow_named_alias,
                actor=actor(request),
                expect=ex,
            ),
        )

    @router.patch(
        "/robots/{robot:rpath}/settings/{module:name}/{alias:name}",
        summary="Set one key of a module alias's settings",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def patch_settings(
        request: Request, robot: str, module: str, alias: str, body: KeyBody
    ) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.set_key(
                module,
                exactly(alias),
                body.key,
                body.value,
                section=body.section,
                robots=[exactly(robot)],
                actor=actor(request),
                expect=ex,
            ),
        )

    @router.delete(
        "/robots/{robot:rpath}/settings/{module:name}/{alias:name}",
        summary="Remove a module alias's settings table",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def delete_settings(request: Request, robot: str, module: str, alias: str) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.remove_settings(
                module, alias, robots=[exactly(robot)], actor=actor(request), expect=ex
            ),
        )

    @router.post(
        "/robots/{robot:rpath}/devices",
        summary="Add a logical device (and its module alias's settings): add a sensor",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def post_device(request: Request, robot: str, body: DeviceBody) -> Response:
        s = body.settings
        return await robot_write(
            request,
            robot,
            lambda ex: store.add_device(
                robot,
                new_device(body),
                settings=None if s is None else (s.module, s.alias, s.config),
                actor=actor(request),
                expect=ex,
            ),
        )

    @router.delete(
        "/robots/{robot:rpath}/devices/{device_id}",
        summary="Remove a logical device",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def delete_device(request: Request, robot: str, device_id: int) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.remove_device(robot, device_id, actor=actor(request), expect=ex),
        )

    @router.post(
        "/robots/{robot:rpath}/rename",
        summary="Rename a robot",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def rename(request: Request, robot: str, body: RenameBody) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.rename_robot(robot, body.name, actor=actor(request), expect=ex),
            target=body.name,
        )

    @router.delete(
        "/robots/{robot:rpath}",
        summary="Remove a robot",
        responses=ROBOT_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def delete_robot(request: Request, robot: str) -> Response:
        return await robot_write(
            request,
            robot,
            lambda ex: store.remove_robots([exactly(robot)], actor=actor(request), expect=ex),
        )

    @router.post(
        "/robots",
        summary="Add a robot (empty, or a copy of another)",
        status_code=201,
        responses=CREATE,
        response_model=Written,
    )
    async def post_robot(request: Request, body: NewRobotBody) -> Response:
        denied = refused(request)
        if denied is not None:
            return denied
        src = body.copy_of
        try:
            return await run(
                (lambda: store.add_robot(body.name, actor=actor(request)))
                if src is None
                else (lambda: store.copy_robot(src, body.name, actor=actor(request))),
                lambda done: robot_etag(done.changeset or _robot_rev(body.name)),
                status=201,
            )
        except RpdstoreError as e:
            return _failed(e)

    async def store_write(request: Request, write: Callable[[Expect | None], Any]) -> Response:
        denied = refused(request)
        if denied is not None:
            return denied
        try:
            seen = parse_if_match(request.headers.get("if-match"), "r")
            if seen is None:
                return _error(428, "send If-Match with the store's ETag (GET /api/v1/robots)")
            expect = None if seen == "*" else Expect(store=seen)

            def etag(done: Edited) -> str:
                if done.changeset is not None:
                    return store_etag(done.changeset)
                return store_etag(seen if isinstance(seen, int) else store.revision())

            return await run(lambda: write(expect), etag)
        except StaleError as e:
            return _stale(e)
        except NoMatch as e:
            return _stale(StaleError(None, -1, store.revision()), str(e))
        except RpdstoreError as e:
            return _failed(e)

    @router.post(
        "/edits",
        summary="A bulk edit over robots (names, globs or all): one changeset",
        responses=STORE_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def post_edit(request: Request, body: BulkBody) -> Response:
        return await store_write(request, lambda ex: bulk_edit(store, body, actor(request), ex))

    @router.post(
        "/changesets/{changeset}/revert",
        summary="Undo a changeset as a new changeset",
        responses=STORE_WRITE,
        response_model=Written,
        openapi_extra=IF_MATCH,
    )
    async def revert(
        request: Request, changeset: int = CHANGESET, body: RevertBody | None = None
    ) -> Response:
        def write(ex: Expect | None) -> Edited:
            r = store.revert(
                changeset,
                force=body.force if body else False,
                actor=actor(request),
                message=body.message if body else None,
                expect=ex,
            )
            return reverted(r)

        return await store_write(request, write)

    app.include_router(router)


def _failed(e: RpdstoreError) -> JSON:
    return _error(status_of(e), str(e))


def new_device(body: DeviceBody) -> NewDevice:
    return NewDevice(**body.model_dump(exclude={"settings"}))


def _need(value: str | None, field: str, op: str) -> str:
    if value is None:
        raise UsageError(f"bulk edit {op}: give {field!r}")
    return value


def bulk_edit(store: Store, body: BulkBody, actor: str, expect: Expect | None) -> Edited:
    """A :class:`BulkBody` applied through the store's bulk edits."""
    kw: dict[str, Any] = {
        "robots": body.robots,
        "all_robots": body.all,
        "actor": actor,
        "message": body.message,
        "expect": expect,
    }
    op = body.op
    if op == "set_param":
        return store.set_param(
            _need(body.name, "name", op),
            _need(body.value, "value", op),
            with_module=body.with_module,
            **kw,
        )
    if op == "unset_param":
        return store.unset_param(_need(body.name, "name", op), with_module=body.with_module, **kw)
    if op == "set_settings":
        return store.set_settings(
            _need(body.module, "module", op),
            _need(body.alias, "alias", op),
            _need(body.config, "config", op),
            with_module=body.with_module,
            **kw,
        )
    if op == "remove_settings":
        return store.remove_settings(
            _need(body.module, "module", op),
            _need(body.alias, "alias", op),
            with_module=body.with_module,
            **kw,
        )
    return store.set_key(
        _need(body.module, "module", op),
        _need(body.alias, "alias", op),
        _need(body.key, "key", op),
        _need(body.value, "value", op),
        section=body.section,
        **kw,
    )
