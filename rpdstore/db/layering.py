"""The layer rows: profiles, the profiles each robot inherits, and a layered robot's own values.

Reads and writes ``profile``, ``robot_profile`` and ``layer_param`` /
``layer_table`` / ``layer_key`` (schema.py) as :class:`rpdstore.layers.Layer`
values, and their JSON images for history (scopes "profile" and "layers").
A robot is *layered* when it inherits a profile; then its own values are a
layer in these tables, and its effective RPD (``global_param`` and
``module_settings``) is what they merge to.  Nothing here records history or
materialises: ``rpdstore.db.history`` and ``rpdstore.profiles`` do.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import Connection, Table, delete, insert, select

from rpdstore.errors import NotFoundError
from rpdstore.layers import KeySetting, Layer, robot_layer_name
from rpdstore.model import GlobalParam, ModuleSettings

from . import schema
from .load import _bulk_insert, _chunks, robot_ids

profile_t = cast(Table, schema.Profile.__table__)
robot_profile_t = cast(Table, schema.RobotProfile.__table__)
layer_param_t = cast(Table, schema.LayerParam.__table__)
layer_table_t = cast(Table, schema.LayerTable.__table__)
layer_key_t = cast(Table, schema.LayerKey.__table__)
LAYER_TABLES = (layer_param_t, layer_table_t, layer_key_t)


@dataclass(frozen=True, slots=True)
class Layering:
    """A layered robot: the profiles it inherits (least specific first) and its own layer."""

    profiles: tuple[str, ...]
    own: Layer


# -- profiles ----------------------------------------------------------------------------


def profile_ids(conn: Connection, names: Iterable[str] | None = None) -> dict[str, int]:
    """Profile name -> id, of ``names`` that exist (None: every profile)."""
    q = select(profile_t.c.name, profile_t.c.id)
    if names is None:
        return {str(n): int(i) for n, i in conn.execute(q)}
    out: dict[str, int] = {}
    for chunk in _chunks(list(dict.fromkeys(names))):
        out.update((str(n), int(i)) for n, i in conn.execute(q.where(profile_t.c.name.in_(chunk))))
    return out


def profile_id(conn: Connection, name: str) -> int:
    found = profile_ids(conn, [name])
    if name not in found:
        known = sorted(profile_ids(conn))
        hint = f" (profiles: {', '.join(known[:10])})" if known else " (the store has none)"
        raise NotFoundError(f"no profile {name!r}{hint}")
    return found[name]


def read_profiles(conn: Connection, names: Iterable[str] | None = None) -> dict[str, Layer]:
    """The profiles ``names`` that exist (None: all), by name, in name order."""
    ids = profile_ids(conn, names)
    layers = _read_layers(conn, "profile_id", {i: n for n, i in ids.items()})
    return {n: layers[ids[n]] for n in sorted(ids)}


def create_profile(conn: Connection, name: str) -> int:
    made = conn.execute(insert(profile_t).values(name=name).returning(profile_t.c.id))
    return int(made.scalar_one())


def write_profile(conn: Connection, pid: int, layer: Layer) -> None:
    """Make profile ``pid`` hold exactly ``layer``."""
    _write_layer(conn, "profile_id", pid, layer)


def delete_profile(conn: Connection, pid: int) -> None:
    for t in LAYER_TABLES:
        conn.execute(delete(t).where(t.c.profile_id == pid))
    conn.execute(delete(profile_t).where(profile_t.c.id == pid))


def users(conn: Connection, pid: int) -> list[str]:
    """The robots inheriting profile ``pid``, in store order."""
    from .load import robot_t

    q = (
        select(robot_t.c.name)
        .join(robot_profile_t, robot_profile_t.c.robot_id == robot_t.c.id)
        .where(robot_profile_t.c.profile_id == pid)
        .distinct()
    )
    names = set(conn.execute(q).scalars())
    order = select(robot_t.c.name).order_by(robot_t.c.position)
    return [n for n in conn.execute(order).scalars() if n in names] if names else []


def use_counts(conn: Connection) -> dict[str, int]:
    """Profile name -> robots inheriting it (0 for an unused profile)."""
    from sqlalchemy import func

    q = (
        select(profile_t.c.name, func.count(robot_profile_t.c.robot_id.distinct()))
        .outerjoin(robot_profile_t, robot_profile_t.c.profile_id == profile_t.c.id)
        .group_by(profile_t.c.name)
    )
    return {str(n): int(k) for n, k in conn.execute(q)}


# -- robots ------------------------------------------------------------------------------


def layerings(conn: Connection, robots: Iterable[str] | None = None) -> dict[str, Layering]:
    """The layered robots among ``robots`` (None: all), by name."""
    from .load import robot_t

    if robots is None:
        ids = {str(n): int(i) for n, i in conn.execute(select(robot_t.c.name, robot_t.c.id))}
    else:
        ids = robot_ids(conn, list(robots))
    by_id = {i: n for n, i in ids.items()}
    rp, p = robot_profile_t.c, profile_t.c
    q = (
        select(rp.robot_id, p.name)
        .join(profile_t, p.id == rp.profile_id)
        .order_by(rp.robot_id, rp.position)
    )
    chains: dict[int, list[str]] = {}
    for chunk in [None] if robots is None else _chunks(sorted(by_id)):
        part = q if chunk is None else q.where(rp.robot_id.in_(chunk))
        for rid, name in conn.execute(part):
            if rid in by_id:
                chains.setdefault(int(rid), []).append(str(name))
    if not chains:
        return {}
    own = _read_layers(conn, "robot_id", {i: robot_layer_name(by_id[i]) for i in chains})
    return {by_id[i]: Layering(tuple(c), own[i]) for i, c in chains.items()}


def chain_of(conn: Connection, robot: str) -> tuple[str, ...]:
    """The profiles robot ``robot`` inherits, least specific first, in one query (empty:
    none, or no such robot): what a robot's view (``rpdstore.view``) reads of every robot."""
    from .load import robot_t

    rp, p = robot_profile_t.c, profile_t.c
    q = (
        select(p.name)
        .select_from(robot_profile_t)
        .join(profile_t, p.id == rp.profile_id)
        .join(robot_t, robot_t.c.id == rp.robot_id)
        .where(robot_t.c.name == robot)
        .order_by(rp.position)
    )
    return tuple(str(n) for n in conn.execute(q).scalars())


def write_layering(conn: Connection, rid: int, layering: Layering | None) -> None:
    """Make robot ``rid`` inherit ``layering`` (None: flat, no layer rows)."""
    conn.execute(delete(robot_profile_t).where(robot_profile_t.c.robot_id == rid))
    if layering is None or not layering.profiles:
        for t in LAYER_TABLES:
            conn.execute(delete(t).where(t.c.robot_id == rid))
        return
    ids = profile_ids(conn, layering.profiles)
    missing = [p for p in layering.profiles if p not in ids]
    if missing:
        raise NotFoundError(f"no profile {missing[0]!r}")
    conn.execute(
        insert(robot_profile_t),
        [
            {"robot_id": rid, "position": k, "profile_id": ids[p]}
            for k, p in enumerate(layering.profiles)
        ],
    )
    _write_layer(conn, "robot_id", rid, layering.own)


def write_layerings(
    conn: Connection, ids: Mapping[str, int], chains: Mapping[str, Layering]
) -> None:
    """:func:`write_layering` for many robots at once (a fleet factored into profiles):
    one delete and one bulk insert per table, whatever the number of robots."""
    rids = sorted(ids[n] for n in chains)
    for chunk in _chunks(rids):
        conn.execute(delete(robot_profile_t).where(robot_profile_t.c.robot_id.in_(chunk)))
        for t in LAYER_TABLES:
            conn.execute(delete(t).where(t.c.robot_id.in_(chunk)))
    pids = profile_ids(conn, {p for x in chains.values() for p in x.profiles})
    _bulk_insert(
        conn,
        robot_profile_t,
        ("robot_id", "position", "profile_id"),
        ((ids[n], k, pids[p]) for n, x in chains.items() for k, p in enumerate(x.profiles)),
    )
    params: list[tuple[Any, ...]] = []
    tables: list[tuple[Any, ...]] = []
    keys: list[tuple[Any, ...]] = []
    for n, x in chains.items():
        rid, own = ids[n], x.own
        params += [(rid, k, p.name, p.value) for k, p in enumerate(own.params)]
        params += [(rid, len(own.params) + k, u, None) for k, u in enumerate(own.unset_params)]
        tables += [(rid, k, t.module, t.alias, t.config) for k, t in enumerate(own.tables)]
        tables += [
            (rid, len(own.tables) + k, m, a, None) for k, (m, a) in enumerate(own.unset_tables)
        ]
        keys += [(rid, k, *kv) for k, kv in enumerate(own.keys)]
    _bulk_insert(conn, layer_param_t, ("robot_id", "position", "name", "value"), params)
    _bulk_insert(conn, layer_table_t, ("robot_id", "position", "module", "alias", "config"), tables)
    _bulk_insert(
        conn,
        layer_key_t,
        ("robot_id", "position", "module", "alias", "section", "key", "value"),
        keys,
    )


# -- the rows of a layer -------------------------------------------------------------------


def _read_layers(conn: Connection, owner: str, names: Mapping[int, str]) -> dict[int, Layer]:
    params: dict[int, list[GlobalParam]] = {}
    unset: dict[int, list[str]] = {}
    tables: dict[int, list[ModuleSettings]] = {}
    unset_t: dict[int, list[tuple[str, str]]] = {}
    keys: dict[int, list[KeySetting]] = {}
    for chunk in _chunks(sorted(names)):
        lp, lt, lk = layer_param_t.c, layer_table_t.c, layer_key_t.c
        q = select(lp[owner], lp.name, lp.value).where(lp[owner].in_(chunk))
        for i, name, value in conn.execute(q.order_by(lp.position, lp.id)):
            if value is None:
                unset.setdefault(i, []).append(name)
            else:
                params.setdefault(i, []).append(GlobalParam(name, value))
        q2 = select(lt[owner], lt.module, lt.alias, lt.config).where(lt[owner].in_(chunk))
        for i, module, alias, config in conn.execute(q2.order_by(lt.position, lt.id)):
            if config is None:
                unset_t.setdefault(i, []).append((module, alias))
            else:
                tables.setdefault(i, []).append(ModuleSettings(module, alias, config))
        q3 = select(lk[owner], lk.module, lk.alias, lk.section, lk.key, lk.value)
        for i, *k in conn.execute(q3.where(lk[owner].in_(chunk)).order_by(lk.position, lk.id)):
            keys.setdefault(i, []).append(KeySetting(*k))
    return {
        i: Layer(
            name,
            tuple(params.get(i, ())),
            tuple(tables.get(i, ())),
            tuple(keys.get(i, ())),
            tuple(unset.get(i, ())),
            tuple(unset_t.get(i, ())),
        )
        for i, name in names.items()
    }


def _write_layer(conn: Connection, owner: str, oid: int, layer: Layer) -> None:
    for t in LAYER_TABLES:
        conn.execute(delete(t).where(t.c[owner] == oid))
    params: list[dict[str, Any]] = [
        {owner: oid, "position": k, "name": p.name, "value": p.value}
        for k, p in enumerate(layer.params)
    ]
    params += [
        {owner: oid, "position": len(params) + k, "name": n, "value": None}
        for k, n in enumerate(layer.unset_params)
    ]
    tables: list[dict[str, Any]] = [
        {owner: oid, "position": k, "module": s.module, "alias": s.alias, "config": s.config}
        for k, s in enumerate(layer.tables)
    ]
    tables += [
        {owner: oid, "position": len(tables) + k, "module": m, "alias": a, "config": None}
        for k, (m, a) in enumerate(layer.unset_tables)
    ]
    keys = [{owner: oid, "position": k, **kv._asdict()} for k, kv in enumerate(layer.keys)]
    for t, rows in ((layer_param_t, params), (layer_table_t, tables), (layer_key_t, keys)):
        if rows:
            # The other owner column is NULL: every row names the same columns.
            other = "robot_id" if owner == "profile_id" else "profile_id"
            conn.execute(insert(t), [{other: None, **r} for r in rows])


# -- JSON images (history) -----------------------------------------------------------------


def layer_json(layer: Layer) -> dict[str, Any]:
    return {
        "params": [list(p) for p in layer.params],
        "tables": [list(s) for s in layer.tables],
        "keys": [list(k) for k in layer.keys],
        "unset_params": list(layer.unset_params),
        "unset_tables": [list(t) for t in layer.unset_tables],
    }


def layer_of(name: str, data: Mapping[str, Any]) -> Layer:
    return Layer(
        name,
        tuple(GlobalParam(n, v) for n, v in data["params"]),
        tuple(ModuleSettings(m, a, c) for m, a, c in data["tables"]),
        tuple(KeySetting(*k) for k in data["keys"]),
        tuple(data["unset_params"]),
        tuple((m, a) for m, a in data["unset_tables"]),
    )


def _dumps(obj: Any) -> str:
    return json.dumps(obj, ensure_ascii=True, separators=(",", ":"))


def dump_profile(layer: Layer | None) -> str | None:
    return None if layer is None else _dumps(layer_json(layer))


def load_profile(name: str, text: str | None) -> Layer | None:
    return None if text is None else layer_of(name, json.loads(text))


def dump_layering(layering: Layering | None) -> str | None:
    if layering is None:
        return None
    return _dumps({"profiles": list(layering.profiles), "own": layer_json(layering.own)})


def load_layering(robot: str, text: str | None) -> Layering | None:
    if text is None:
        return None
    data = json.loads(text)
    return Layering(tuple(data["profiles"]), layer_of(robot_layer_name(robot), data["own"]))
