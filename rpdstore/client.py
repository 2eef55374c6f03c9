"""``RemoteStore``: the store's read methods over ``rpdstore serve``.

A module written against :class:`rpdstore.store.Store` runs unchanged against
a server: the same method names, arguments, return types and errors
(``NotFoundError`` for a 404, ``UsageError`` for a 400...), each one line.

    with RemoteStore("http://127.0.0.1:8642") as store:
        store.settings_for_module("HAD_GPS", "0")
"""

from __future__ import annotations

from collections.abc import Mapping
from types import TracebackType
from typing import Any
from urllib.parse import quote

import httpx

from rpdstore.devices import LogicalDevice
from rpdstore.errors import NotFoundError, RpdstoreError, ShapeError, StoreError, UsageError
from rpdstore.model import Shape2D
from rpdstore.pose import Pose3D
from rpdstore.query import DevicePose

API = "/api/v1"
_ERRORS: dict[int, type[RpdstoreError]] = {
    400: UsageError,
    404: NotFoundError,
    422: ShapeError,
    503: StoreError,
}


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


class RemoteStore:
    """The RPD_Server read services of a store served at ``base_url``.

    ``http`` may be any ``httpx.Client`` (the tests pass FastAPI's TestClient).
    """

    def __init__(
        self, base_url: str = "http://127.0.0.1:8642", *, http: httpx.Client | None = None
    ) -> None:
        self.http = http if http is not None else httpx.Client(base_url=base_url, timeout=10.0)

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
        self.http.close()

    def _get(self, path: str, *, timeout: float | None = None, **params: Any) -> Any:
        query = {k: v for k, v in params.items() if v is not None}
        try:
            extra: dict[str, Any] = {} if timeout is None else {"timeout": timeout}
            r = self.http.get(f"{API}{path}", params=query, **extra)
        except httpx.HTTPError as e:
            raise StoreError(f"cannot reach the rpdstore server: {e}") from None
        if r.status_code != 200:
            try:
                message = str(r.json()["error"])
            except (ValueError, KeyError, TypeError):
                message = f"HTTP {r.status_code} from {r.url}"
            raise _ERRORS.get(r.status_code, StoreError)(message)
        return r.json()

    # -- the services, as on Store ----------------------------------------------------

    def robot_name(self) -> str:
        return str(self._get("/robot-name")["robot"])

    def robots(self) -> list[str]:
        return list(self._get("/robots")["robots"])

    def get_param(self, name: str, robot: str | None = None) -> str:
        return str(self._get(f"/params/{name}", robot=robot)["value"])

    def settings_for_module(self, module: str, alias: str = "", robot: str | None = None) -> str:
        return str(self._get(f"/settings/{module}/{alias or '0'}", robot=robot)["config"])

    def aliases(self, module: str, robot: str | None = None) -> list[str]:
        return list(self._get(f"/aliases/{module}", robot=robot)["aliases"])

    def alias_count(self, module: str, robot: str | None = None) -> int:
        return int(self._get(f"/aliases/{module}", robot=robot)["num_alias"])

    def shape_2d(self, robot: str | None = None) -> Shape2D:
        s = self._get("/shape", robot=robot)
        return Shape2D(tuple(s["x"]), tuple(s["y"]))

    def all_logical_devices(self, robot: str | None = None) -> list[LogicalDevice]:
        return [_device(d) for d in self._get("/devices", robot=robot)["devices"]]

    def find_logical_devices_by_type(
        self, type: str, robot: str | None = None
    ) -> list[LogicalDevice]:
        return [_device(d) for d in self._get("/devices", robot=robot, type=type)["devices"]]

    def logical_device_pose(
        self,
        device_id: int,
        joints: Mapping[int, float] | None = None,
        robot: str | None = None,
    ) -> DevicePose:
        joint = [f"{k}={v!r}" for k, v in (joints or {}).items()]
        p = self._get(f"/devices/{device_id}/pose", robot=robot, joint=joint or None)
        return DevicePose(
            device=p["device"],
            pose=Pose3D(**p["pose"]),
            static=p["static"],
            chain=tuple(p["chain"]),
            joints={int(k): float(v) for k, v in p["joints"].items()},
        )

    def revision(self) -> int:
        return int(self._get("/changes")["revision"])

    def wait_for_change(self, since: int, wait: float = 30.0) -> int:
        """Block until the store moves past revision ``since`` (or ``wait`` s); the revision."""
        return int(self._get("/changes", since=since, wait=wait, timeout=wait + 10.0)["revision"])

    def robot_revision(self, robot: str) -> int:
        """``robot``'s revision (what ``If-Match: "cN"`` writes are checked against)."""
        return int(self._get(f"/robots/{quote(robot, safe='')}")["revision"])

    def history(self, robot: str | None = None) -> list[dict[str, Any]]:
        """Changesets, newest first, as JSON (``Store.history`` gives ChangesetInfo)."""
        return list(self._get("/history", robot=robot, limit=10000)["changesets"])
