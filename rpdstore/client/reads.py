"""The read methods: the RPD_Server services, logical devices, history, as on Store.

Each has :class:`rpdstore.store.Store`'s name, arguments, return type and
errors.  A name no URL can carry (the empty one) is looked up in the robot's
whole view instead, with the messages ``Queries`` gives.  A robot named with
legacy ``\\udcXX`` bytes is asked of the services, which find it, for the name
the store holds (:meth:`ReadMethods._as_stored`): history, revisions, writes
and watch take that one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import TYPE_CHECKING, Any

from rpdstore import ini
from rpdstore.client.transport import Transport, query
from rpdstore.devices import LogicalDevice
from rpdstore.errors import NotFoundError, UsageError
from rpdstore.legacy_names import has_surrogates, printable
from rpdstore.model import Shape2D
from rpdstore.pose import Pose3D
from rpdstore.query import NUM_ALIAS, ROBOT_NAME, DevicePose, normal_alias
from rpdstore.suggest import did_you_mean
from rpdstore.urlnames import quote_name

if TYPE_CHECKING:
    from rpdstore.db.timeline import ChangesetInfo

__all__ = ["HISTORY_LIMIT", "ReadMethods", "ShownLines"]

#: The most changesets ``GET /history`` answers at once.
HISTORY_LIMIT = 10000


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


class ReadMethods(Transport):
    """The store's reads over HTTP (:class:`RemoteStore`)."""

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
        q = query({"robot": robot})
        return str(self._get(f"/params/{quote_name(name)}{q}")["value"])

    def settings_for_module(self, module: str, alias: str = "", robot: str | None = None) -> str:
        if not module:
            raise self._no_module(robot)
        path = f"/settings/{quote_name(module)}/{quote_name(alias or '0')}"
        return str(self._get(path + query({"robot": robot}))["config"])

    def aliases(self, module: str, robot: str | None = None) -> list[str]:
        return list(self._aliases(module, robot)["aliases"])

    def alias_count(self, module: str, robot: str | None = None) -> int:
        return int(self._aliases(module, robot)["num_alias"])

    def _aliases(self, module: str, robot: str | None) -> Any:
        if not module:
            raise self._no_module(robot)
        return self._get(f"/aliases/{quote_name(module)}{query({'robot': robot})}")

    def shape_2d(self, robot: str | None = None) -> Shape2D:
        s = self._get("/shape" + query({"robot": robot}))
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
        return [_device(d) for d in self._get("/devices" + query({"robot": robot}))["devices"]]

    def find_logical_devices_by_type(
        self, type: str, robot: str | None = None
    ) -> list[LogicalDevice]:
        found = self._get("/devices" + query({"robot": robot, "type": type}))
        return [_device(d) for d in found["devices"]]

    def logical_device_pose(
        self,
        device_id: int,
        joints: Mapping[int, float] | None = None,
        robot: str | None = None,
    ) -> DevicePose:
        joint = [f"{k}={v!r}" for k, v in (joints or {}).items()]
        p = self._get(f"/devices/{device_id}/pose" + query({"robot": robot, "joint": joint}))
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
        found = self._get("/history" + query({"robot": who, "limit": HISTORY_LIMIT}))
        return [_changeset(c) for c in found["changesets"]]

    def show(self, changeset: int) -> ShownLines:
        """A changeset and what it changed, as the lines of ``Store.show(cs).diff.lines()``."""
        c = self._get(f"/changesets/{int(changeset)}")
        return ShownLines(_changeset(c), tuple(c["diff"]))
