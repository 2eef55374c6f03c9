"""Legacy tables <-> the RPD domain (DESIGN.md §1).

A table becomes domain rows only when the domain can write it back exactly:

* ``RPD_list``: field ``robot_name``, at least one record, names unique;
* ``selected_RPD``: field ``selected_robot``, one record naming a listed robot;
* ``<robot>:global_params``: fields ``param``, ``value``, at least one record;
* ``<robot>:<module>:<alias>``: field ``config``, exactly one record; module and
  alias hold no ``:``.

Field names must be spelled exactly so (MRPT matches them case-insensitively, but
the exporter writes the canonical spelling).  Every other table, and any of the
above whose shape does not fit, is kept as an :class:`OpaqueTable`, verbatim, and
named in a warning.  Opaque tables whose name starts with ``<robot>:`` travel with
that robot.

Encodings: a legacy file holds bytes.  Each robot (its ``RPD_list`` entry and
domain tables) and each opaque table is decoded with the first codec of
``rpdstore.model.ENCODINGS`` that accepts all of its bytes (``utf-8``, then
``cp1252``, then ``latin-1``, which accepts anything) and remembers it; export
encodes with the same codec, so the bytes come back unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

from rpdstore.model import Fleet, GlobalParam, ModuleSettings, OpaqueTable, Robot

from .document import LegacyDocument, LegacyTable, from_bytes, has_surrogates, to_bytes

RPD_LIST = "RPD_list"
SELECTED = "selected_RPD"
GLOBAL_PARAMS = "global_params"
F_ROBOT = ("robot_name",)
F_SELECTED = ("selected_robot",)
F_PARAMS = ("param", "value")
F_CONFIG = ("config",)


def _has_surrogates(strings: Iterable[str]) -> bool:
    return any(not s.isascii() and has_surrogates(s) for s in strings)


def _codec_for(strings: list[str]) -> str:
    """The first codec that decodes every string's bytes (see module doc)."""
    if not _has_surrogates(strings):
        return "utf-8"
    raw = [to_bytes(s) for s in strings]
    for codec in ("cp1252", "latin-1"):
        try:
            for b in raw:
                b.decode(codec)
        except UnicodeDecodeError:
            continue
        return codec
    raise AssertionError("latin-1 decodes any byte string")  # pragma: no cover


def _same(s: str) -> str:
    return s


def _decoder(codec: str) -> Callable[[str], str]:
    """Document string (raw bytes) -> text decoded with ``codec``."""
    if codec == "utf-8":
        return _same
    return lambda s: to_bytes(s).decode(codec)


def _encoder(codec: str) -> Callable[[str], str]:
    """Text -> document string holding its bytes in ``codec``."""
    if codec == "utf-8":
        return _same
    return lambda s: from_bytes(s.encode(codec))


def _strings(t: LegacyTable) -> Iterator[str]:
    yield t.name
    yield from t.fields
    for r in t.records:
        yield from r


def split_robot_table(name: str, robots: set[str]) -> tuple[str, str, str | None] | None:
    """``(robot, module_or_global_params, alias)`` for a name ``<robot>:…``, or None.

    Robot names may contain ``:``; the longest listed prefix whose remainder is
    ``global_params`` or ``<module>:<alias>`` wins.
    """
    best: tuple[str, str, str | None] | None = None
    i = name.find(":")
    while i >= 0:
        robot, rest = name[:i], name[i + 1 :]
        if robot in robots:
            if rest == GLOBAL_PARAMS:
                best = (robot, rest, None)
            else:
                parts = rest.split(":")
                if len(parts) == 2 and parts[0]:
                    best = (robot, parts[0], parts[1])
                elif best is None or best[0] != robot:
                    best = (robot, "", None)  # robot-bound, but not a domain table
        i = name.find(":", i + 1)
    return best


def document_to_fleet(doc: LegacyDocument) -> Fleet:
    """Interpret ``doc`` (see module doc); nothing is dropped."""
    warnings: list[str] = []
    opaque_raw: list[tuple[LegacyTable, str | None, str]] = []

    def keep(t: LegacyTable, robot: str | None, why: str) -> None:
        opaque_raw.append((t, robot, why))

    names: list[str] = []
    by_name = {t.name: t for t in doc.tables}
    rpd = by_name.pop(RPD_LIST, None)
    if rpd is not None:
        listed = [r[0] for r in rpd.records] if rpd.fields == F_ROBOT else []
        if rpd.fields != F_ROBOT:
            keep(rpd, None, f"fields are {list(rpd.fields)}, expected {list(F_ROBOT)}")
        elif not listed:
            keep(rpd, None, "it lists no robot")
        elif len(set(listed)) != len(listed):
            keep(rpd, None, "it lists a robot more than once")
        else:
            names = listed
    robot_set = set(names)

    selected: str | None = None
    sel = by_name.pop(SELECTED, None)
    if sel is not None:
        if sel.fields != F_SELECTED or len(sel.records) != 1:
            keep(sel, None, f"expected one record with field {F_SELECTED[0]!r}")
        elif sel.records[0][0] not in robot_set:
            keep(sel, None, f"it selects {sel.records[0][0]!r}, which RPD_list does not list")
        else:
            selected = sel.records[0][0]

    params: dict[str, LegacyTable] = {}
    settings: dict[str, list[tuple[str, str, LegacyTable]]] = {n: [] for n in names}
    for t in by_name.values():
        split = split_robot_table(t.name, robot_set) if robot_set else None
        if split is None:
            keep(t, None, "not an RPD table")
            continue
        robot, module, alias = split
        if module == GLOBAL_PARAMS and alias is None:
            if t.fields == F_PARAMS and t.records:
                params[robot] = t
            else:
                keep(t, robot, f"expected fields {list(F_PARAMS)} and at least one record")
        elif module and alias is not None:
            if t.fields == F_CONFIG and len(t.records) == 1:
                settings[robot].append((module, alias, t))
            else:
                keep(t, robot, "expected one record with field 'config'")
        else:
            keep(t, robot, "not <robot>:global_params or <robot>:<module>:<alias>")

    robots = []
    for name in names:
        own = [params[name]] if name in params else []
        own += [t for _m, _a, t in settings[name]]
        codec = _codec_for([name, *(s for t in own for s in _strings(t))])
        dec = _decoder(codec)
        p = params.get(name)
        robots.append(
            Robot(
                name=dec(name),
                params=tuple(GlobalParam(dec(k), dec(v)) for k, v in p.records) if p else (),
                settings=tuple(
                    ModuleSettings(dec(m), dec(a), dec(t.records[0][0]))
                    for m, a, t in settings[name]
                ),
                encoding=codec,
            )
        )
    codec_of: dict[str, str] = {n: r.encoding for n, r in zip(names, robots, strict=True)}

    opaque = []
    for t, owner, why in opaque_raw:
        codec = _codec_for(list(_strings(t)))
        dec = _decoder(codec)
        opaque.append(
            OpaqueTable(
                name=dec(t.name),
                fields=tuple(dec(f) for f in t.fields),
                records=tuple(tuple(dec(v) for v in r) for r in t.records),
                encoding=codec,
                robot=_decoder(codec_of[owner])(owner) if owner is not None else None,
            )
        )
        warnings.append(f"table {t.name!r} kept verbatim as an opaque table: {why}")
    sel_name = _decoder(codec_of[selected])(selected) if selected is not None else None
    return Fleet(tuple(robots), sel_name, tuple(opaque), tuple(warnings))


class CollisionError(ValueError):
    """Two tables of an export would get the same name."""


def fleet_to_document(fleet: Fleet) -> LegacyDocument:
    """The legacy tables for ``fleet``; raises CollisionError on a duplicate table name."""
    tables: list[LegacyTable] = []
    by_robot = {r.name: r for r in fleet.robots}
    if fleet.robots:
        tables.append(
            LegacyTable(
                RPD_LIST, F_ROBOT, tuple((_encoder(r.encoding)(r.name),) for r in fleet.robots)
            )
        )
    if fleet.selected is not None:
        codec = by_robot[fleet.selected].encoding if fleet.selected in by_robot else "utf-8"
        tables.append(LegacyTable(SELECTED, F_SELECTED, ((_encoder(codec)(fleet.selected),),)))
    for r in fleet.robots:
        enc = _encoder(r.encoding)
        prefix = enc(r.name) + ":"
        if r.params:
            recs = tuple((enc(p.name), enc(p.value)) for p in r.params)
            tables.append(LegacyTable(prefix + GLOBAL_PARAMS, F_PARAMS, recs))
        for s in r.settings:
            name = f"{prefix}{enc(s.module)}:{enc(s.alias)}"
            tables.append(LegacyTable(name, F_CONFIG, ((enc(s.config),),)))
    for o in fleet.opaque:
        enc = _encoder(o.encoding)
        tables.append(
            LegacyTable(
                enc(o.name),
                tuple(enc(f) for f in o.fields),
                tuple(tuple(enc(v) for v in rec) for rec in o.records),
            )
        )
    seen: set[str] = set()
    for t in tables:
        if t.name in seen:
            raise CollisionError(t.name)
        seen.add(t.name)
    return LegacyDocument.from_tables(tables)
