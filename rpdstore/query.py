"""The RPD_Server services (DESIGN.md §4), answered from the store.

Every service takes an optional robot; without one it answers for the selected
robot, as BABEL's RPD_Server did.  The lookups are plain SQL run straight on
the driver's connection (``sqlite3`` or psycopg): a lookup costs about what the
indexed query itself costs (``benchmarks/bench_query.py``), and a read command
on a SQLite store needs neither SQLAlchemy nor Alembic loaded
(``benchmarks/bench_startup.py``).  Errors (unknown robot, module, alias,
parameter) are diagnosed with more queries only after the fast one found nothing.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from rpdstore import ini
from rpdstore import query_sql as stmt
from rpdstore.devices import LogicalDevice
from rpdstore.errors import NotFoundError, ShapeError, UsageError
from rpdstore.legacy_names import as_imported, has_surrogates, printable
from rpdstore.model import Shape2D
from rpdstore.pose import Pose3D, compose_steps, motion_step
from rpdstore.suggest import did_you_mean

#: The meta-parameters RPD_Server computes instead of storing.
ROBOT_NAME = "robot_name"
NUM_ALIAS = ":num_alias"
SHAPE_PARAM = "shape_2D"


@dataclass(frozen=True, slots=True)
class DevicePose:
    """Where a device is in the robot frame, for given joint values."""

    device: int
    pose: Pose3D
    static: bool  # no joint on the chain: the pose never changes
    chain: tuple[int, ...]  # device ids from the robot frame out to the device
    joints: dict[int, float]  # the joint values used (0 where not given)

    def to_json(self) -> dict[str, Any]:
        return {
            "device": self.device,
            # Rounded to a nanometre / nano-degree: 30.0, not 29.999999999999996.
            "pose": {k: round(v, 9) + 0.0 for k, v in self.pose.to_json().items()},
            "static": self.static,
            "chain": list(self.chain),
            "joints": {str(k): v for k, v in self.joints.items()},
        }


#: (to the database, from the database) for text the driver sees; None: as is.
TextCodec = tuple[Callable[[str], str], Callable[[str], str]]
#: The one-line error for a driver error about the store itself (None: not one).
Translate = Callable[[Exception], Exception | None]
_PLACEHOLDER = re.compile(r":(\w+)")


class _Prepared:
    """A statement for one driver, run on a DBAPI connection.

    The driver sees no SQLAlchemy types, so text goes through the store's text
    codec here (the NUL escape on PostgreSQL) in both directions.
    """

    def __init__(
        self, sql: str, *, pyformat: bool, codec: TextCodec | None, translate: Translate | None
    ) -> None:
        # sqlite3 takes :name itself; psycopg wants %(name)s.
        self.sql = _PLACEHOLDER.sub(r"%(\1)s", sql) if pyformat else sql
        self.codec = codec
        self.translate = translate
        # A count answers a row even when nothing matched (alias_count).
        self._counts = sql.startswith("SELECT count(")

    def _run(self, raw: Any, params: dict[str, Any], one: bool) -> Any:
        if not any(isinstance(v, str) and has_surrogates(v) for v in params.values()):
            return self._execute(raw, params, one)
        # Names holding \udcXX escapes: neither sqlite3 nor psycopg takes them (the
        # store never holds them); look them up as the importer decoded their bytes.
        for variant in as_imported(params):
            found = self._execute(raw, variant, one)
            rows = found if not one else [] if found is None else [found]
            if rows and rows[0][0] is not None and not (self._counts and rows[0][0] == 0):
                return found
        return None if one else []

    def _execute(self, raw: Any, params: dict[str, Any], one: bool) -> Any:
        cur = raw.cursor()
        try:
            cur.execute(self.sql, self._args(params))
            return cur.fetchone() if one else cur.fetchall()
        except Exception as e:  # the driver's error: ours if the store's own, else as is
            known = self.translate(e) if self.translate is not None else None
            if known is None:
                raise
            raise known from e
        finally:
            cur.close()

    def _args(self, params: dict[str, Any]) -> dict[str, Any]:
        if self.codec is None:
            return params
        to_db = self.codec[0]
        return {k: to_db(v) if isinstance(v, str) else v for k, v in params.items()}

    def all(self, raw: Any, **params: Any) -> list[tuple[Any, ...]]:
        rows = self._run(raw, params, one=False)
        if self.codec is None:
            return [tuple(r) for r in rows]
        back = self.codec[1]
        return [tuple(back(v) if isinstance(v, str) else v for v in r) for r in rows]

    def first(self, raw: Any, **params: Any) -> Any:
        row = self._run(raw, params, one=True)
        if row is None:
            return None
        value = row[0]
        if self.codec is not None and isinstance(value, str):
            return self.codec[1](value)
        return value


#: device id -> (base id, joint, fixed pose as a (x, y, z, yaw, pitch, roll) tuple)
_Links = dict[int, tuple[int | None, str | None, tuple[float, float, float, float, float, float]]]


class Queries:
    """The services over one autocommit DBAPI connection (``sqlite3`` or psycopg).

    ``codec`` is how text travels to and from the database (the NUL escape on
    PostgreSQL, ``rpdstore.db.engine.text_codec``); ``track_commits``: the
    connection is SQLite's on a file, whose ``PRAGMA data_version`` counts
    other connections' commits.
    """

    def __init__(
        self,
        raw: Any,
        dialect: str,
        *,
        codec: TextCodec | None = None,
        track_commits: bool = False,
        translate: Translate | None = None,
    ) -> None:
        self.raw = raw

        def prepared(sql: str) -> _Prepared:
            return _Prepared(
                sql, pyformat=dialect == "postgresql", codec=codec, translate=translate
            )

        lower = stmt.postgresql_lower if dialect == "postgresql" else stmt.sqlite_lower
        self._selected = prepared(stmt.SELECTED)
        self._robot_id = prepared(stmt.ROBOT_ID)
        self._robots = prepared(stmt.ROBOTS)
        self._settings = {n: prepared(stmt.settings(n)) for n in (True, False)}
        self._param = {n: prepared(stmt.param(n, lower)) for n in (True, False)}
        self._alias_count = {n: prepared(stmt.alias_count(n)) for n in (True, False)}
        self._devices = {n: prepared(stmt.devices(n)) for n in (True, False)}
        self._device_params = {n: prepared(stmt.device_params(n)) for n in (True, False)}
        self._links = {n: prepared(stmt.links(n)) for n in (True, False)}
        self._revision = prepared(stmt.REVISION)
        self._answer_revision = {
            True: prepared(stmt.NAMED_CHANGESET),
            False: prepared(stmt.SELECTED_CHANGESET),
        }
        self._modules_of = prepared(stmt.MODULES)
        self._aliases_of = prepared(stmt.ALIASES)
        self._params_of = prepared(stmt.PARAMS)
        # SQLite counts commits by other connections (PRAGMA data_version): while
        # it stands still, a robot's device links can be reused between calls.
        # Not for an in-memory database: its one connection is also the writer's,
        # and a connection's own commits do not move its data_version.
        self._sqlite = track_commits
        self._links_cache: dict[str | None, _Links] = {}
        self._links_version: int | None = None

    # -- robots ------------------------------------------------------------------------

    def revision(self) -> int:
        """The store's revision: its newest changeset (0 before any); every write moves it."""
        return int(self._revision.first(self.raw) or 0)

    def answer_revision(self, robot: str | None = None) -> int | None:
        """The newest changeset the services' answers for ``robot`` depend on.

        For a named robot, its revision (the newest changeset that touched it);
        without one, the newer of the selected robot's and the selection's (a
        re-select changes every answer).  None: no such robot, or none selected.
        """
        rows = self._answer_revision[robot is not None].all(self.raw, **self._rkw(robot))
        if not rows or rows[0][0] is None:
            return None
        return max(int(rows[0][1] or 0), int(rows[0][2] or 0))

    def robots(self) -> list[str]:
        return [r[0] for r in self._robots.all(self.raw)]

    def robot_name(self) -> str:
        """The selected robot (RPD_Server's getRobotName)."""
        name = self._selected.first(self.raw)
        if name is None:
            raise NotFoundError(
                f"no robot is selected; run 'rpdstore select NAME' ({robot_listing(self.robots())})"
            )
        return str(name)

    def stored_robot(self, robot: str) -> str:
        """``robot`` as the store names it, for code that binds it in SQL of its own.

        A name holding ``\\udcXX`` escapes (as MRPT read it, or as it came in a
        URL) is the robot the importer decoded from those bytes (see
        :func:`as_imported`); if there is none, the name with its escapes
        spelled out, which names no robot either but can be bound and quoted.
        """
        if not has_surrogates(robot):
            return robot
        for variant in as_imported({"robot": robot}):
            if self._robot_id.first(self.raw, **variant) is not None:
                return str(variant["robot"])
        return printable(robot)

    def _check_robot(self, robot: str | None) -> str:
        """The robot a service answers for; raises if it is unknown."""
        if robot is None:
            return self.robot_name()
        if self._robot_id.first(self.raw, robot=robot) is None:
            from rpdstore.db.load import unknown_robot  # the error path may load more

            raise unknown_robot(robot, self.robots())
        if has_surrogates(robot):  # the robot as the store names it (in messages too)
            for variant in as_imported({"robot": robot}):
                if self._robot_id.first(self.raw, **variant) is not None:
                    return str(variant["robot"])
        return robot

    # -- services ----------------------------------------------------------------------

    def settings_for_module(self, module: str, alias: str = "", robot: str | None = None) -> str:
        """The ``config`` text of ``<robot>:<module>:<alias>``; a blank alias means ``"0"``."""
        alias = normal_alias(alias)
        value = self._settings[robot is not None].first(
            self.raw, module=module, alias=alias, **({"robot": robot} if robot is not None else {})
        )
        if value is not None:
            return str(value)
        who = self._check_robot(robot)
        aliases = self._aliases(who, module)
        if not aliases:
            raise self._no_module(who, module)
        raise NotFoundError(
            f"robot {who!r} module {module!r} has no alias {alias!r}; "
            f"its aliases: {', '.join(aliases)}{did_you_mean(alias, aliases)}"
        )

    def _no_module(self, who: str, module: str) -> NotFoundError:
        modules = self._modules(who)
        return NotFoundError(
            f"robot {who!r} has no module {module!r}; "
            + (f"its modules: {', '.join(modules)}" if modules else "it has no modules")
            + did_you_mean(module, modules)
        )

    def alias_count(self, module: str, robot: str | None = None) -> int:
        """How many settings tables ``module`` has (``<module>:num_alias``)."""
        n = self._alias_count[robot is not None].first(
            self.raw, module=module, **({"robot": robot} if robot is not None else {})
        )
        if n:
            return int(n)
        raise self._no_module(self._check_robot(robot), module)

    def aliases(self, module: str, robot: str | None = None) -> list[str]:
        """The aliases of ``module``, in numeric order (an unknown module raises)."""
        self.alias_count(module, robot)
        return self._aliases(self._check_robot(robot), module)

    def get_param(self, name: str, robot: str | None = None) -> str:
        """A global parameter, or a computed meta-parameter (RPD_Server's getParam).

        ``robot_name`` and ``<module>:num_alias`` are computed and take precedence
        over stored parameters of the same name.  Other names are looked up like
        MRPT's ``query()``: the first record, compared ASCII case-insensitively.
        """
        if name == ROBOT_NAME:
            return self._check_robot(robot)
        if name.endswith(NUM_ALIAS) and len(name) > len(NUM_ALIAS):
            return str(self.alias_count(name[: -len(NUM_ALIAS)], robot))
        value = self._param[robot is not None].first(
            self.raw, name=name, **({"robot": robot} if robot is not None else {})
        )
        if value is not None:
            return str(value)
        who = self._check_robot(robot)
        known = list(dict.fromkeys(k for k, _ in self._params(who)))
        listed = ", ".join(known) or "none"
        raise NotFoundError(
            f"robot {who!r} has no parameter {name!r}; its parameters: {listed} "
            f"(and the computed {ROBOT_NAME}, <module>{NUM_ALIAS})"
            + did_you_mean(name, [*known, ROBOT_NAME])
        )

    def shape_2d(self, robot: str | None = None) -> Shape2D:
        """The footprint from ``shape_2D`` (``[x1 x2 …; y1 y2 …]``)."""
        who = self._check_robot(robot)
        text = self.get_param(SHAPE_PARAM, who)
        return parse_shape(text, who)

    def setting(
        self,
        module: str,
        alias: str,
        key: str,
        section: str | None = None,
        robot: str | None = None,
    ) -> ini.Entry:
        """One key of a module's settings, read as MRPT's CConfigFile reads it (``ini``).

        Without ``section`` the key must be in exactly one section.
        """
        config = self.settings_for_module(module, alias, robot)
        found = ini.lookup(config, key, section)
        where = printable(f"{self._check_robot(robot)}:{module}:{normal_alias(alias)}")
        if not found:
            keys = sorted({e.key for e in ini.entries(config)}, key=ini.fold)
            in_section = "" if section is None else f" in section [{section}]"
            raise NotFoundError(
                f"settings {where} have no key {key!r}{in_section}; "
                + (f"its keys: {', '.join(keys)}" if keys else "they hold no keys")
                + did_you_mean(key, keys)
            )
        if len(found) > 1:
            sections = ", ".join(f"[{e.section}]" for e in found)
            raise UsageError(
                f"settings {where}: key {key!r} is in sections {sections}; "
                "pass --section to pick one"
            )
        return found[0]

    # -- logical devices ---------------------------------------------------------------

    def _rkw(self, robot: str | None) -> dict[str, Any]:
        return {"robot": robot} if robot is not None else {}

    def all_logical_devices(self, robot: str | None = None) -> list[LogicalDevice]:
        """The robot's devices, in table order (inferred from HAD_* modules if it has no table)."""
        rows = self._devices[robot is not None].all(self.raw, **self._rkw(robot))
        if not rows:
            self._check_robot(robot)
            return []
        params: dict[int, list[tuple[str, str]]] = {}
        for dev, name, value in self._device_params[robot is not None].all(
            self.raw, **self._rkw(robot)
        ):
            params.setdefault(dev, []).append((name, value))
        return [
            LogicalDevice(
                id=r[0],
                type=r[1],
                pose=Pose3D(*r[2:8]),
                base=r[8],
                chaining=bool(r[9]),
                joint=r[10],
                module=r[11],
                alias=r[12],
                params=tuple(params.get(r[0], ())),
                inferred=bool(r[13]),
            )
            for r in rows
        ]

    def find_logical_devices_by_type(
        self, type: str, robot: str | None = None
    ) -> list[LogicalDevice]:
        """The robot's devices of ``type`` (ASCII-case-insensitive)."""
        want = ini.fold(type.strip())
        return [d for d in self.all_logical_devices(robot) if ini.fold(d.type) == want]

    def _data_version(self) -> int:
        return int(self.raw.execute("PRAGMA data_version").fetchone()[0])

    def _device_links(self, robot: str | None) -> _Links:
        version = None
        if self._sqlite:
            version = self._data_version()
            if version != self._links_version:
                self._links_cache.clear()
                self._links_version = version
            cached = self._links_cache.get(robot)
            if cached is not None:
                return cached
        rows = self._links[robot is not None].all(self.raw, **self._rkw(robot))
        links: _Links = {r[0]: (r[1], r[2], (r[3], r[4], r[5], r[6], r[7], r[8])) for r in rows}
        # Kept only if no commit came between the version read and the rows (a
        # Store shared by threads could otherwise file old links under a new version).
        if self._sqlite and links and self._data_version() == version == self._links_version:
            self._links_cache[robot] = links
        return links

    def logical_device_pose(
        self,
        device_id: int,
        joints: Mapping[int, float] | None = None,
        robot: str | None = None,
    ) -> DevicePose:
        """The device's pose in the robot frame: its chain of bases composed.

        ``joints`` gives the variable part of joint devices by id (degrees for
        yaw/pitch/roll joints, metres for x/y/z); a joint on the chain that is
        not given is at 0.  Naming a device that is no joint of the robot is an
        error; a joint of the robot that is not on the chain changes nothing.
        """
        device = device_id
        joints = joints or {}
        bad = next((j for j, v in joints.items() if not math.isfinite(v)), None)
        if bad is not None:
            raise UsageError(f"--joint {bad}: {joints[bad]} is not a finite number")
        links = self._device_links(robot)
        chain: list[int] = []
        at: int | None = device
        while at is not None and at in links and len(chain) <= len(links):
            chain.append(at)
            at = links[at][0]
        if not chain or at is not None or any(links.get(j, (0, None))[1] is None for j in joints):
            self._pose_error(device, joints, robot)
        chain.reverse()  # robot frame outwards
        used: dict[int, float] = {}
        steps = []
        for dev in chain:
            _base, joint, fixed = links[dev]
            steps.append(fixed)
            if joint is not None:
                used[dev] = value = float(joints.get(dev, 0.0))
                steps.append(motion_step(joint, value))
        pose = compose_steps(steps)
        if not all(math.isfinite(v) for v in pose.as_tuple()):  # 1e308 + 1e308 is inf
            raise UsageError(
                f"robot {self._check_robot(robot)!r}: device {device}'s pose is not finite:"
                " its chain's values or the joint values are too large"
            )
        return DevicePose(
            device=device,
            pose=pose,
            static=not used,
            chain=tuple(chain),
            joints=used,
        )

    def _pose_error(self, device: int, joints: Mapping[int, float], robot: str | None) -> None:
        """Raise the one-line error for a pose query that found nothing or misnamed joints."""
        who = self._check_robot(robot)
        found = {d.id: d for d in self.all_logical_devices(who)}
        if device not in found:
            ids = ", ".join(str(i) for i in sorted(found)) or "none"
            raise NotFoundError(f"robot {who!r} has no device {device}; its devices: {ids}")
        for j in joints:
            d = found.get(j)
            if d is None or d.joint is None:
                what = "no device" if d is None else f"device {j} ({d.type}) is no joint"
                joint_ids = [str(i) for i, x in sorted(found.items()) if x.joint is not None]
                raise UsageError(
                    f"robot {who!r}: --joint {j}: {what}; its joints: "
                    + (", ".join(joint_ids) or "none")
                )
        raise NotFoundError(f"robot {who!r}: device {device}'s chain of bases is broken")

    # -- diagnosis helpers (slow path) ----------------------------------------------------

    def _modules(self, robot: str) -> list[str]:
        # Sorted here, not by ORDER BY: PostgreSQL would sort by its collation,
        # SQLite by bytes.
        return sorted(r[0] for r in self._modules_of.all(self.raw, robot=robot))

    def _aliases(self, robot: str, module: str) -> list[str]:
        rows = self._aliases_of.all(self.raw, robot=robot, module=module)
        return sorted((r[0] for r in rows), key=_alias_key)

    def _params(self, robot: str) -> list[tuple[str, str]]:
        return [(r[0], r[1]) for r in self._params_of.all(self.raw, robot=robot)]


def robot_listing(names: list[str], limit: int = 10) -> str:
    """``robots: 'A', 'B' and 3 more`` (the error path: loads rpdstore.db.load)."""
    from rpdstore.db.load import robot_listing as listing

    return listing(names, limit)


def normal_alias(alias: str) -> str:
    """RPD_Server's rule: a blank alias means ``"0"``."""
    return alias if alias.strip() else "0"


def _alias_key(alias: str) -> tuple[int, int, str]:
    # isdigit() alone accepts "²", which int() refuses.
    return (0, int(alias), "") if alias.isascii() and alias.isdigit() else (1, 0, alias)


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def parse_shape(text: str, robot: str = "?") -> Shape2D:
    """Parse a MATLAB-style 2xN matrix ``[x1 x2 …; y1 y2 …]`` (commas also separate)."""
    s = text.strip()
    where = f"robot {robot!r}: {SHAPE_PARAM} {text!r}"
    if not (s.startswith("[") and s.endswith("]")):
        raise ShapeError(f"{where} is not a matrix: expected [x1 x2 ...; y1 y2 ...]")
    rows = [r for r in s[1:-1].split(";")]
    if len(rows) == 3 and not rows[2].strip():
        rows = rows[:2]  # a trailing ';' is allowed in MATLAB
    if len(rows) != 2:
        raise ShapeError(f"{where} has {len(rows)} rows, expected 2 (x and y)")
    parsed: list[list[float]] = []
    for i, row in enumerate(rows, 1):
        tokens = [t for t in re.split(r"[\s,]+", row.strip()) if t]
        bad = [t for t in tokens if not _NUMBER.fullmatch(t)]
        if bad:
            raise ShapeError(f"{where}: row {i} has a non-number {bad[0]!r}")
        values = [float(t) for t in tokens]
        # 1e309 is a number to the pattern, inf to float(): JSON has no such value.
        big = next((t for t, v in zip(tokens, values, strict=True) if not math.isfinite(v)), None)
        if big is not None:
            raise ShapeError(f"{where}: row {i} has {big!r}, too large to be a finite number")
        parsed.append(values)
    if not parsed[0]:
        raise ShapeError(f"{where} has no vertices")
    if len(parsed[0]) != len(parsed[1]):
        raise ShapeError(f"{where}: x has {len(parsed[0])} values but y has {len(parsed[1])}")
    return Shape2D(tuple(parsed[0]), tuple(parsed[1]))
