"""``RemoteStore``: the store's services, history and edits over ``rpdstore serve``.

A module written against :class:`rpdstore.store.Store` runs unchanged against
a server: the same method names, arguments, return types and errors
(``NotFoundError`` for a 404, ``StaleError`` for a 412...), each one line.

    with RemoteStore("http://127.0.0.1:8642") as store:
        store.settings_for_module("HAD_GPS", "0")
        for revision in store.watch("Sancho"):   # a robot's module, refreshing
            ...

Names travel exactly (``rpdstore.server.names``): every path segment and query
value is percent-encoded here, as UTF-8 with a legacy name's ``\\udcXX`` bytes
as themselves; httpx would encode query values as strict UTF-8, and drop a
``.`` or ``..`` segment.  Answers are remembered with their ``ETag`` and
revalidated with ``If-None-Match``: a 304 reuses the parsed answer.
"""

from __future__ import annotations

import json
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from email.utils import parsedate_to_datetime
from glob import has_magic
from threading import Lock
from types import TracebackType
from typing import TYPE_CHECKING, Any

import httpx

from rpdstore import ini
from rpdstore.devices import LogicalDevice
from rpdstore.errors import (
    ConflictError,
    EditError,
    NotFoundError,
    RpdstoreError,
    ShapeError,
    StaleError,
    StoreError,
    TokenError,
    UsageError,
)
from rpdstore.model import Shape2D
from rpdstore.pose import Pose3D
from rpdstore.query import (
    NUM_ALIAS,
    ROBOT_NAME,
    DevicePose,
    has_surrogates,
    normal_alias,
    printable,
)
from rpdstore.store_edits import Edited
from rpdstore.suggest import did_you_mean
from rpdstore.urlnames import quote_name

if TYPE_CHECKING:
    from rpdstore.db.timeline import ChangesetInfo, Expect
    from rpdstore.edit import NewDevice
    from rpdstore.history import Reverted

__all__ = ["RemoteStore", "ShownLines", "quote_name"]

API = "/api/v1"
#: The longest a ``/changes`` long-poll may wait (the server's limit), seconds.
MAX_WAIT = 60.0
#: The most changesets ``GET /history`` answers at once.
HISTORY_LIMIT = 10000
#: Statuses a proxy or a restarting server answers for a while: wait and ask again.
_TRANSIENT = frozenset({502, 503, 504})
_ERRORS: dict[int, type[RpdstoreError]] = {
    400: UsageError,
    401: TokenError,
    403: StoreError,  # a read-only server, as a store opened read_only=True
    404: NotFoundError,
    409: ConflictError,
    412: StaleError,
    422: ShapeError,
    428: UsageError,
    503: StoreError,
}


def _query(params: Mapping[str, Any]) -> str:
    """``?k=v&...`` for the values that are not None (a list repeats its key)."""
    parts = []
    for key, value in params.items():
        for v in value if isinstance(value, list) else [value]:
            if v is not None:
                parts.append(f"{key}={quote_name(v) if isinstance(v, str) else v}")
    return "?" + "&".join(parts) if parts else ""


def _device(d: Mapping[str, Any]) -> LogicalDevice:
    return LogicalDevice(
        id=d["id"],
        type=d["type"],
        pose=Pose3D(**d["pose"]),
        base=d["base"],
        chaining=d["chaining"],
        joint=d["joint"],
        module=d["module"],
        alias=d["alias"],
        params=tuple(d["params"].items()),
        inferred=d["inferred"],
    )


def _changeset(c: Mapping[str, Any]) -> ChangesetInfo:
    from rpdstore.db.timeline import ChangesetInfo  # SQLAlchemy: only when asked

    return ChangesetInfo(
        id=c["id"],
        created_at=datetime.fromisoformat(c["time"]),
        actor=c["actor"],
        message=c["message"],
        command=c["command"],
        source=c["source"],
        reverts=c["reverts"],
        robots=c["robots"],
        tables=c["tables"],
        selection=c["selection"],
    )


@dataclass(frozen=True, slots=True)
class ShownLines:
    """:meth:`RemoteStore.show`: a changeset and its diff's lines (``Shown.diff.lines()``)."""

    info: ChangesetInfo
    lines: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class _Answer:
    """A remembered answer: its ETag, status, and parsed body (an error's message)."""

    etag: str
    status: int
    value: Any


class _Cache:
    """The last ``size`` answers by URL, least recently used dropped first."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._answers: OrderedDict[str, _Answer] = OrderedDict()
        self._lock = Lock()

    def get(self, url: str) -> _Answer | None:
        with self._lock:
            found = self._answers.get(url)
            if found is not None:
                self._answers.move_to_end(url)
            return found

    def put(self, url: str, answer: _Answer | None) -> None:
        with self._lock:
            if answer is None or self.size <= 0:
                self._answers.pop(url, None)
                return
            self._answers[url] = answer
            self._answers.move_to_end(url)
            while len(self._answers) > self.size:
                self._answers.popitem(last=False)

    def __len__(self) -> int:
        return len(self._answers)


def _reason(e: httpx.TransportError, timeout: float | None) -> str:
    """Why a request got no answer, in a few lower-case words."""
    if isinstance(e, httpx.TimeoutException) and timeout is not None:
        return f"no answer within {timeout:g} s"
    text = (str(e).strip().splitlines() or [type(e).__name__])[0]
    if text.startswith("[Errno") and "]" in text:
        text = text.split("]", 1)[1].strip()
    return text[:1].lower() + text[1:]


def _retry_after(value: str | None) -> float | None:
    """A ``Retry-After`` header's wait in seconds (seconds or an HTTP date), None if unreadable."""
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        return max(0.0, parsedate_to_datetime(value).timestamp() - time.time())
    except (TypeError, ValueError):
        return None


def _revision_of(etag: str | None) -> int | None:
    """N of an rpdstore ETag ``"cN"``/``"rN"`` (a 412's current revision), else None."""
    body = (etag or "").removeprefix("W/").strip('"')
    return int(body[1:]) if body[1:].isascii() and body[1:].isdigit() else None


class RemoteStore:
    """The store served at ``base_url``: its services, history and edits.

    ``http``: any ``httpx.Client`` (the tests pass FastAPI's TestClient; it is
    not closed here, and keeps its own timeout); ``token``: the server's write
    token; ``timeout``: seconds per request (a long-poll gets its wait on top,
    whatever the client); ``retries``: how often a GET
    is sent again after a connection error, waiting ``backoff`` seconds, then
    twice as long each time, at most ``max_backoff``; ``cache``: how many answers
    to remember (0: none); ``actor``: who the server records for the writes;
    ``sleep``: how to wait (a test passes one that records instead).
    """

    def __init__(
        self,
        base_url: str = "http://127.0.0.1:8642",
        *,
        http: httpx.Client | None = None,
        token: str | None = None,
        timeout: float = 10.0,
        retries: int = 2,
        backoff: float = 0.25,
        max_backoff: float = 30.0,
        cache: int = 4096,
        actor: str | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._owned = http is None
        self.http = http if http is not None else httpx.Client(base_url=base_url, timeout=timeout)
        self.base_url = str(self.http.base_url).rstrip("/")
        self.token = token
        self.timeout = timeout
        self.retries = retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.actor = actor
        self.sleep = sleep
        self.cache = _Cache(cache)

    def __enter__(self) -> RemoteStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._owned:
            self.http.close()

    # -- HTTP ----------------------------------------------------------------------------

    def _send(
        self,
        method: str,
        url: str,
        *,
        headers: Mapping[str, str] | None = None,
        body: Mapping[str, Any] | None = None,
        timeout: float | None = None,
        retries: int = 0,
    ) -> httpx.Response:
        """One request; a connection error is sent again ``retries`` times, then one line.

        ``timeout``: this request's, when it is not the client's (a long-poll's).
        """
        wait = timeout if timeout is not None else self.timeout
        extra: dict[str, Any] = {} if timeout is None else {"timeout": timeout}
        sent = dict(headers or {})
        content = None
        if body is not None:  # JSON in ASCII: a name's \udcXX escapes travel as escapes
            content = json.dumps(body).encode("ascii")
            sent["Content-Type"] = "application/json"
        delay = self.backoff
        for attempt in range(retries + 1):
            try:
                return self.http.request(method, url, content=content, headers=sent, **extra)
            except httpx.TransportError as e:
                if attempt == retries:
                    raise StoreError(
                        f"cannot reach the rpdstore server at {self.base_url}: {_reason(e, wait)}"
                    ) from None
                self.sleep(delay)
                delay = min(delay * 2, self.max_backoff)
        raise AssertionError("unreachable")  # pragma: no cover

    def _error(
        self, status: int, message: str | None, url: str, bad_request: type[RpdstoreError]
    ) -> RpdstoreError:
        text = message or f"HTTP {status} from {self.base_url}{url}"
        cls = bad_request if status == 400 else _ERRORS.get(status, StoreError)
        # A 412 whose revisions cannot be read is still a conflict, if not a StaleError.
        return ConflictError(text) if cls is StaleError else cls(text)

    def _json(self, r: httpx.Response, url: str) -> Any:
        try:
            return r.json()
        except ValueError:  # a proxy's page, say: not the rpdstore server's answer
            raise StoreError(
                f"HTTP {r.status_code} from {self.base_url}{url}: the answer is not JSON"
            ) from None

    @staticmethod
    def _message(r: httpx.Response) -> str | None:
        try:
            return str(r.json()["error"])
        except (ValueError, KeyError, TypeError):
            return None

    def _get(self, path: str, *, cache: bool = True, timeout: float | None = None) -> Any:
        """The JSON answer to ``GET /api/v1{path}`` (remembered, revalidated by ETag)."""
        url = f"{API}{path}"
        known = self.cache.get(url) if cache else None
        headers = {"If-None-Match": known.etag} if known is not None else {}
        r = self._send("GET", url, headers=headers, timeout=timeout, retries=self.retries)
        if r.status_code == 304 and known is not None:
            answer = known
        else:
            value = self._json(r, url) if r.status_code == 200 else self._message(r)
            etag = r.headers.get("etag")
            answer = _Answer(etag or "", r.status_code, value)
            if cache:
                self.cache.put(url, answer if etag else None)
        if answer.status != 200:
            raise self._error(answer.status, answer.value, url, UsageError)
        return answer.value

    # -- the services, as on Store -------------------------------------------------------

    def robot_name(self) -> str:
        return str(self._get("/robot-name")["robot"])

    def robots(self) -> list[str]:
        return list(self._get("/robots")["robots"])

    def revision(self) -> int:
        """The store's revision: its newest changeset (0 before any)."""
        return int(self._get("/changes", cache=False)["revision"])

    def get_param(self, name: str, robot: str | None = None) -> str:
        if not name:  # no path segment can be empty: read the robot whole
            return self._empty_param(robot)
        q = _query({"robot": robot})
        return str(self._get(f"/params/{quote_name(name)}{q}")["value"])

    def settings_for_module(self, module: str, alias: str = "", robot: str | None = None) -> str:
        if not module:
            raise self._no_module(robot)
        path = f"/settings/{quote_name(module)}/{quote_name(alias or '0')}"
        return str(self._get(path + _query({"robot": robot}))["config"])

    def aliases(self, module: str, robot: str | None = None) -> list[str]:
        return list(self._aliases(module, robot)["aliases"])

    def alias_count(self, module: str, robot: str | None = None) -> int:
        return int(self._aliases(module, robot)["num_alias"])

    def _aliases(self, module: str, robot: str | None) -> Any:
        if not module:
            raise self._no_module(robot)
        return self._get(f"/aliases/{quote_name(module)}{_query({'robot': robot})}")

    def shape_2d(self, robot: str | None = None) -> Shape2D:
        s = self._get("/shape" + _query({"robot": robot}))
        return Shape2D(tuple(s["x"]), tuple(s["y"]))

    def setting(
        self,
        module: str,
        alias: str,
        key: str,
        section: str | None = None,
        robot: str | None = None,
    ) -> ini.Entry:
        """One key of a module's settings, as MRPT's CConfigFile reads it.

        Read here from the settings text, as ``Queries.setting`` reads it.
        """
        config = self.settings_for_module(module, alias, robot)
        found = ini.lookup(config, key, section)
        if len(found) == 1:
            return found[0]
        where = printable(f"{self.get_param(ROBOT_NAME, robot)}:{module}:{normal_alias(alias)}")
        if not found:
            keys = sorted({e.key for e in ini.entries(config)}, key=ini.fold)
            in_section = "" if section is None else f" in section [{section}]"
            raise NotFoundError(
                f"settings {where} have no key {key!r}{in_section}; "
                + (f"its keys: {', '.join(keys)}" if keys else "they hold no keys")
                + did_you_mean(key, keys)
            )
        sections = ", ".join(f"[{e.section}]" for e in found)
        raise UsageError(
            f"settings {where}: key {key!r} is in sections {sections}; pass --section to pick one"
        )

    # What an empty name (no URL can carry it) finds, from the robot's whole view,
    # with the messages Queries gives.

    def _view(self, robot: str | None) -> tuple[str, Any]:
        who = self.get_param(ROBOT_NAME, robot)  # the robot's own errors first
        return who, self._get(f"/robots/{quote_name(who)}")

    def _empty_param(self, robot: str | None) -> str:
        who, view = self._view(robot)
        params = [(p["name"], p["value"]) for p in view["params"]]
        for name, value in params:
            if not name:  # the first record, as MRPT's query()
                return str(value)
        known = list(dict.fromkeys(k for k, _ in params))
        raise NotFoundError(
            f"robot {who!r} has no parameter ''; its parameters: {', '.join(known) or 'none'} "
            f"(and the computed {ROBOT_NAME}, <module>{NUM_ALIAS})"
            + did_you_mean("", [*known, ROBOT_NAME])
        )

    def _no_module(self, robot: str | None) -> NotFoundError:
        who, view = self._view(robot)
        modules = sorted({s["module"] for s in view["settings"]})
        return NotFoundError(
            f"robot {who!r} has no module ''; "
            + (f"its modules: {', '.join(modules)}" if modules else "it has no modules")
            + did_you_mean("", modules)
        )

    # -- logical devices -----------------------------------------------------------------

    def all_logical_devices(self, robot: str | None = None) -> list[LogicalDevice]:
        return [_device(d) for d in self._get("/devices" + _query({"robot": robot}))["devices"]]

    def find_logical_devices_by_type(
        self, type: str, robot: str | None = None
    ) -> list[LogicalDevice]:
        found = self._get("/devices" + _query({"robot": robot, "type": type}))
        return [_device(d) for d in found["devices"]]

    def logical_device_pose(
        self,
        device_id: int,
        joints: Mapping[int, float] | None = None,
        robot: str | None = None,
    ) -> DevicePose:
        joint = [f"{k}={v!r}" for k, v in (joints or {}).items()]
        p = self._get(f"/devices/{device_id}/pose" + _query({"robot": robot, "joint": joint}))
        return DevicePose(
            device=p["device"],
            pose=Pose3D(**p["pose"]),
            static=p["static"],
            chain=tuple(p["chain"]),
            joints={int(k): float(v) for k, v in p["joints"].items()},
        )

    # -- history and revisions -----------------------------------------------------------

    def _as_stored(self, robot: str) -> str:
        """``robot`` as the store names it: a legacy name's ``\\udcXX`` bytes as the
        importer decoded them (the services find such a name; the other routes do not)."""
        return self.get_param(ROBOT_NAME, robot) if has_surrogates(robot) else robot

    def robot_revision(self, robot: str) -> int:
        """``robot``'s revision: the newest changeset that touched it (``expect=`` takes it)."""
        return int(self._get(f"/robots/{quote_name(self._as_stored(robot))}")["revision"])

    def history(self, robot: str | None = None) -> list[ChangesetInfo]:
        """Changesets, newest first (only those touching ``robot``, if given).

        At most the newest 10,000: the most the server answers at once.
        """
        who = None if robot is None else self._as_stored(robot)
        found = self._get("/history" + _query({"robot": who, "limit": HISTORY_LIMIT}))
        return [_changeset(c) for c in found["changesets"]]

    def show(self, changeset: int) -> ShownLines:
        """A changeset and what it changed, as the lines of ``Store.show(cs).diff.lines()``."""
        c = self._get(f"/changesets/{int(changeset)}")
        return ShownLines(_changeset(c), tuple(c["diff"]))

    def wait_for_change(self, since: int, wait: float = 30.0) -> int:
        """Block until the store moves past revision ``since`` (or ``wait`` s); the revision."""
        return int(self._changes(since, min(wait, MAX_WAIT), None)["revision"])

    def _changes(self, since: int, wait: float, robot: str | None) -> Any:
        path = "/changes" + _query({"since": since, "wait": wait, "robot": robot})
        return self._get(path, cache=False, timeout=self._poll_timeout(wait))

    def _poll_timeout(self, wait: float) -> float | None:
        """A long-poll's timeout: its wait on top of the usual one (None: the usual)."""
        return wait + self.timeout if wait > 0 else None

    def watch(
        self, robot: str | None = None, *, since: int | None = None, wait: float = 30.0
    ) -> Iterator[int]:
        """Each new revision of ``robot`` (of the store, without one) as it commits.

        Long-polls ``/changes`` (``wait`` seconds a request, at most 60); from
        ``since``, else from the revision now (read here, before the first
        ``next()``).  A busy server's 503 waits its ``Retry-After``; a server
        that cannot be reached (restarting) is asked again after ``backoff``
        seconds, doubling up to ``max_backoff``: a module keeps watching.
        """
        if since is not None and since < 0:
            raise UsageError(f"since {since}: a revision is 0 or more")
        wait = max(0.0, min(wait, MAX_WAIT))
        robot = None if robot is None else self._as_stored(robot)  # the name /changes knows
        start = since if since is not None else int(self._changes(0, 0.0, robot)["revision"])
        return self._watching(robot, start, wait)

    def _watching(self, robot: str | None, since: int, wait: float) -> Iterator[int]:
        delay = self.backoff
        while True:
            url = f"{API}/changes" + _query({"since": since, "wait": wait, "robot": robot})
            try:
                r = self._send("GET", url, timeout=self._poll_timeout(wait))
            except StoreError:  # no connection: the server may be restarting
                self.sleep(delay)
                delay = min(delay * 2, self.max_backoff)
                continue
            if r.status_code in _TRANSIENT:
                after = _retry_after(r.headers.get("retry-after"))
                self.sleep(delay if after is None else after)
                if after is None:
                    delay = min(delay * 2, self.max_backoff)
                continue
            if r.status_code != 200:
                raise self._error(r.status_code, self._message(r), url, UsageError)
            delay = self.backoff
            revision = int(self._json(r, url)["revision"])
            if revision != since:  # past it, or behind it: a store put back from a backup
                since = revision
                yield revision

    # -- edits, as on Store ----------------------------------------------------------------

    def _write(
        self,
        method: str,
        path: str,
        body: Mapping[str, Any] | None,
        if_match: str | None,
        guarded: str | None,
        actor: str | None,
    ) -> Edited:
        """One write; ``guarded``: the robot whose revision ``if_match`` names (412's robot)."""
        headers: dict[str, str] = {}
        if self.token is not None:
            headers["Authorization"] = f"Bearer {self.token}"
        if if_match is not None:
            headers["If-Match"] = if_match
        who = actor if actor is not None else self.actor
        if who is not None:
            if not who.isascii():
                raise UsageError(f"actor {who!r}: only ASCII travels in an HTTP header")
            headers["X-Rpdstore-Actor"] = who
        url = f"{API}{path}"
        r = self._send(method, url, headers=headers, body=body)
        if r.status_code in (200, 201):
            done = self._json(r, url)
            return Edited(done["changeset"], tuple(done["robots"]))
        if r.status_code == 412 and if_match is not None:
            # The ETag of a 412 is the revision now: the robot's "cN", the store's "rN".
            expected, current = _revision_of(if_match), _revision_of(r.headers.get("etag"))
            if expected is not None and current is not None:
                raise StaleError(guarded, expected, current)
        raise self._error(r.status_code, self._message(r), url, EditError)

    @staticmethod
    def _robot_tag(robot: str, expect: Expect | int | None) -> str:
        """``If-Match`` for a write to ``robot``: its revision ``"cN"``, or ``*``."""
        if expect is None:
            return "*"
        if isinstance(expect, int):
            return f'"c{expect}"'
        if expect.store is None and list(expect.robots) == [robot]:
            return f'"c{expect.robots[robot]}"'
        raise UsageError(
            f"a write to robot {robot!r} over HTTP is checked against that robot's revision "
            f"alone: pass expect={robot!r}'s revision (robot_revision)"
        )

    def _edit(
        self,
        op: str,
        fields: dict[str, Any],
        route: tuple[str, str, dict[str, Any] | None] | None,
        robots: Sequence[str],
        all_robots: bool,
        with_module: str | None,
        actor: str | None,
        message: str | None,
        expect: Expect | int | None,
        *,
        robot_only: bool = False,
    ) -> Edited:
        """A bulk edit as ``POST /edits`` (the store's answer, globs and all), or, checked
        against one robot's revision, that robot's own ``route`` (method, path, body)."""
        by_robot = isinstance(expect, int) or (expect is not None and bool(expect.robots))
        if not by_robot and not robot_only:
            stored = None if expect is None or isinstance(expect, int) else expect.store
            body = {"op": op, **fields, "robots": list(robots), "all": all_robots}
            body.update(with_module=with_module, message=message)
            tag = "*" if stored is None else f'"r{stored}"'
            return self._write("POST", "/edits", body, tag, None, actor)
        one = robots[0] if len(robots) == 1 and not all_robots else None
        if one is None or has_magic(one) or route is None or with_module is not None or message:
            raise UsageError(
                "over HTTP, this edit goes to one robot named exactly (no glob, with_module "
                "or message); a bulk edit is checked against the store's revision, Expect(store=N)"
            )
        method, path, own = route
        tag, one = self._robot_tag(one, expect), self._as_stored(one)
        return self._write(method, f"/robots/{quote_name(one)}{path}", own, tag, one, actor)

    def set_param(
        self,
        name: str,
        value: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        """Set a global parameter on the robots named (globs allowed) or all.

        ``expect``: ``Expect(store=N)``, or one robot's revision (``Expect({robot: N})``
        or N itself) for a write to that robot only; None writes whatever the revision.
        """
        route = ("PUT", f"/params/{quote_name(name)}", {"value": value})
        return self._edit(
            "set_param", {"name": name, "value": value}, route,
            robots, all_robots, with_module, actor, message, expect,
        )  # fmt: skip

    def unset_param(
        self,
        name: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        route = ("DELETE", f"/params/{quote_name(name)}", None)
        return self._edit(
            "unset_param", {"name": name}, route,
            robots, all_robots, with_module, actor, message, expect,
        )  # fmt: skip

    def set_settings(
        self,
        module: str,
        alias: str,
        config: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        allow_named_alias: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        """Set (or add) the settings table MODULE:ALIAS's text on the robots named."""
        body = {"config": config, "allow_named_alias": allow_named_alias}
        route = ("PUT", f"/settings/{quote_name(module)}/{quote_name(alias)}", body)
        return self._edit(
            "set_settings", {"module": module, "alias": alias, "config": config}, route,
            robots, all_robots, with_module, actor, message, expect,
            robot_only=allow_named_alias,  # the bulk edit takes no allow_named_alias
        )  # fmt: skip

    def remove_settings(
        self,
        module: str,
        alias: str,
        *,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        with_module: str | None = None,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        route = ("DELETE", f"/settings/{quote_name(module)}/{quote_name(alias)}", None)
        return self._edit(
            "remove_settings", {"module": module, "alias": alias}, route,
            robots, all_robots, with_module, actor, message, expect,
        )  # fmt: skip

    def set_key(
        self,
        module: str,
        alias: str,
        key: str,
        value: str,
        *,
        section: str | None = None,
        robots: Sequence[str] = (),
        all_robots: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        """Set one key in the text of MODULE:ALIAS (ALIAS may be a glob) on robots having it."""
        fields = {"module": module, "alias": alias, "key": key, "value": value, "section": section}
        # The robot's own route takes the alias exactly: only an alias that is no glob.
        body = {"key": key, "value": value, "section": section}
        path = f"/settings/{quote_name(module)}/{quote_name(alias)}"
        route = None if has_magic(alias) else ("PATCH", path, body)
        return self._edit(
            "set_key", fields, route, robots, all_robots, None, actor, message, expect
        )

    def _one_robot(
        self,
        robot: str,
        method: str,
        path: str,
        body: Mapping[str, Any] | None,
        actor: str | None,
        message: str | None,
        expect: Expect | int | None,
    ) -> Edited:
        if message:
            raise UsageError("the write API records its own message for this edit")
        tag, robot = self._robot_tag(robot, expect), self._as_stored(robot)
        return self._write(method, f"/robots/{quote_name(robot)}{path}", body, tag, robot, actor)

    def add_device(
        self,
        robot: str,
        device: NewDevice,
        *,
        settings: tuple[str, str, str] | None = None,
        allow_named_alias: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        """Add a logical device to ``robot``, with its module's settings if given: one changeset."""
        from dataclasses import asdict

        if allow_named_alias:
            raise UsageError("the write API adds a device's settings under a numeric alias only")
        body: dict[str, Any] = asdict(device)
        if settings is not None:
            body["settings"] = dict(zip(("module", "alias", "config"), settings, strict=True))
        return self._one_robot(robot, "POST", "/devices", body, actor, message, expect)

    def remove_device(
        self,
        robot: str,
        device_id: int,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        path = f"/devices/{int(device_id)}"
        return self._one_robot(robot, "DELETE", path, None, actor, message, expect)

    def rename_robot(
        self,
        old: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        return self._one_robot(old, "POST", "/rename", {"name": new}, actor, message, expect)

    def remove_robots(
        self,
        robots: Sequence[str],
        *,
        all_robots: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | int | None = None,
    ) -> Edited:
        """Remove one robot (the write API removes one at a time, named exactly)."""
        if all_robots or len(robots) != 1 or has_magic(robots[0]):
            raise UsageError("the write API removes one robot at a time, named without globs")
        return self._one_robot(robots[0], "DELETE", "", None, actor, message, expect)

    def add_robot(
        self,
        name: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        """A new robot with no parameters or settings."""
        return self._new_robot({"name": name}, actor, message, expect)

    def copy_robot(
        self,
        source: str,
        new: str,
        *,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Edited:
        return self._new_robot({"name": new, "copy_of": source}, actor, message, expect)

    def _new_robot(
        self, body: dict[str, Any], actor: str | None, message: str | None, expect: Expect | None
    ) -> Edited:
        if message or expect is not None:
            raise UsageError("the write API adds a robot unguarded, with its own message")
        return self._write("POST", "/robots", body, None, None, actor)

    def revert(
        self,
        changeset: int,
        *,
        force: bool = False,
        actor: str | None = None,
        message: str | None = None,
        expect: Expect | None = None,
    ) -> Reverted:
        """Undo ``changeset`` as a new changeset (refused if later ones touched the same rows)."""
        from rpdstore.history import Reverted

        if expect is not None and (expect.robots or expect.store is None):
            raise UsageError("a revert over HTTP is checked against the store's revision only")
        tag = "*" if expect is None else f'"r{expect.store}"'
        path = f"/changesets/{int(changeset)}/revert"
        done = self._write("POST", path, {"force": force, "message": message}, tag, None, actor)
        return Reverted(done.changeset, int(changeset), done.robots)
