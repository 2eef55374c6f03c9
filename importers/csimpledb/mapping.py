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
encodes with the same codec, so the bytes come back unchanged, and a store that
merges files of different encodings exports and re-imports to the same names.
Should two different byte strings decode to the same text (``Jos\xe9`` in cp1252
and ``Jos\xc3\xa9`` in UTF-8 are both "José"), the whole file falls back to one
codec, which is injective.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Iterator, Sequence

from rpdstore import devices
from rpdstore.model import Fleet, GlobalParam, ModuleSettings, OpaqueTable, Robot

from .document import (
    LegacyDocument,
    LegacyTable,
    from_bytes,
    has_surrogates,
    map_order_key,
    to_bytes,
)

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
    ``global_params`` or ``<module>:<alias>`` wins.  If no remainder fits, the
    longest listed prefix owns the table as ``(robot, "", None)``.
    """
    fits: tuple[str, str, str | None] | None = None
    owner: tuple[str, str, str | None] | None = None
    i = name.find(":")
    while i >= 0:
        robot, rest = name[:i], name[i + 1 :]
        if robot in robots:
            owner = (robot, "", None)
            parts = rest.split(":")
            if rest == GLOBAL_PARAMS:
                fits = (robot, rest, None)
            elif len(parts) == 2 and parts[0]:
                fits = (robot, parts[0], parts[1])
        i = name.find(":", i + 1)
    return fits or owner


def document_to_fleet(doc: LegacyDocument) -> Fleet:
    """Interpret ``doc`` (see module doc); nothing is dropped."""
    builder = FleetBuilder(utf8=doc.utf8)
    for t in doc.tables:
        builder.add(t)
    return builder.finish()


_Opaque = tuple[LegacyTable, str | None, str]  # table, owning robot, why it is opaque


class FleetBuilder:
    """Interprets tables one at a time, as a reader streams them (see module doc).

    Memory stays near the size of the content: a module table is kept as one
    ``config`` string under its robot and (module, alias), not as a table, and
    MRPT's "the last table of a name wins" falls out of the keyed storage.
    Which robots exist is only known from ``RPD_list``, which may come last, so
    entries are filed under the name's first ``:`` part and checked in
    :meth:`finish`.  ``utf8=True`` promises no non-UTF-8 bytes (see
    ``LegacyDocument.utf8``).
    """

    def __init__(self, *, utf8: bool = False) -> None:
        self.utf8 = utf8
        self._rpd: LegacyTable | None = None
        self._sel: LegacyTable | None = None
        self._params: dict[str, LegacyTable] = {}
        self._settings: dict[str, dict[tuple[str, str], str]] = {}
        self._other: dict[str, LegacyTable] = {}
        self._pool: dict[str, str] = {}

    def add(self, t: LegacyTable) -> None:
        name = t.name
        if name == RPD_LIST:
            self._rpd = t
            return
        if name == SELECTED:
            self._sel = t
            return
        parts = name.split(":")
        n = len(parts)
        if n == 3 and parts[1] and t.fields == F_CONFIG and len(t.records) == 1:
            pool = self._pool
            robot = pool.setdefault(parts[0], parts[0])
            by_key = self._settings.get(robot)
            if by_key is None:
                by_key = self._settings[robot] = {}
            key = (pool.setdefault(parts[1], parts[1]), pool.setdefault(parts[2], parts[2]))
            by_key[key] = t.records[0][0]
            if self._other:
                self._other.pop(name, None)
            return
        if n == 2 and parts[1] == GLOBAL_PARAMS and t.fields == F_PARAMS and t.records:
            self._params[parts[0]] = t
            if self._other:
                self._other.pop(name, None)
            return
        # Not a domain table: it also replaces a same-named one read earlier.
        if n == 3:
            self._settings.get(parts[0], {}).pop((parts[1], parts[2]), None)
        elif n == 2 and parts[1] == GLOBAL_PARAMS:
            self._params.pop(parts[0], None)
        self._other[name] = t

    # -- finish --------------------------------------------------------------------------

    def _robot_list(self, opaque: list[_Opaque]) -> list[str]:
        rpd = self._rpd
        if rpd is None:
            return []
        if rpd.fields != F_ROBOT:
            opaque.append((rpd, None, f"fields are {list(rpd.fields)}, expected {list(F_ROBOT)}"))
            return []
        listed = [r[0] for r in rpd.records]
        if not listed:
            opaque.append((rpd, None, "it lists no robot"))
            return []
        if len(set(listed)) != len(listed):
            opaque.append((rpd, None, "it lists a robot more than once"))
            return []
        return listed

    def _selection(self, robots: set[str], opaque: list[_Opaque]) -> str | None:
        sel = self._sel
        if sel is None:
            return None
        if sel.fields != F_SELECTED or len(sel.records) != 1:
            opaque.append((sel, None, f"expected one record with field {F_SELECTED[0]!r}"))
            return None
        if sel.records[0][0] not in robots:
            why = f"it selects {sel.records[0][0]!r}, which RPD_list does not list"
            opaque.append((sel, None, why))
            return None
        return sel.records[0][0]

    def _all_tables(self) -> list[LegacyTable]:
        """Every table but RPD_list and selected_RPD, as read."""
        tables = list(self._other.values()) + list(self._params.values())
        for robot, by_key in self._settings.items():
            for (module, alias), config in by_key.items():
                tables.append(LegacyTable(f"{robot}:{module}:{alias}", F_CONFIG, ((config,),)))
        return tables

    def _strings(self) -> Iterator[str]:
        for t in (self._rpd, self._sel, *self._params.values(), *self._other.values()):
            if t is not None:
                yield from _strings(t)
        for robot, by_key in self._settings.items():
            yield robot
            for (module, alias), config in by_key.items():
                yield module
                yield alias
                yield config

    def finish(self) -> Fleet:
        opaque_raw: list[_Opaque] = []
        names = self._robot_list(opaque_raw)
        robot_set = set(names)
        selected = self._selection(robot_set, opaque_raw)
        if any(":" in n for n in names):
            # A robot name with ':' makes the first-part filing ambiguous: classify
            # every table again by the longest listed prefix.
            params, settings = _classify(self._all_tables(), robot_set, opaque_raw)
        else:
            params = {r: t for r, t in self._params.items() if r in robot_set}
            settings = {r: d for r, d in self._settings.items() if r in robot_set}
            for r, t in self._params.items():
                if r not in robot_set:
                    opaque_raw.append((t, None, "not an RPD table"))
            for r, by_key in self._settings.items():
                if r not in robot_set:
                    for (m, a), config in by_key.items():
                        t = LegacyTable(f"{r}:{m}:{a}", F_CONFIG, ((config,),))
                        opaque_raw.append((t, None, "not an RPD table"))
            for t in self._other.values():
                opaque_raw.append(_why_opaque(t, robot_set))
        opaque_raw.sort(key=lambda o: map_order_key(o[0].name))
        warnings = tuple(
            w for w in (_opaque_warning(t, owner, why) for t, owner, why in opaque_raw) if w
        )
        if self.utf8:
            codec_of: dict[str, str] = {}
            table_codec: list[str] = ["utf-8"] * len(opaque_raw)
        else:
            codec_of = {n: self._robot_codec(n, params.get(n), settings.get(n, {})) for n in names}
            table_codec = [_codec_for(list(_strings(t))) for t, _o, _w in opaque_raw]
        fleet = self._decoded(names, params, settings, selected, opaque_raw, codec_of, table_codec)
        if not self.utf8 and _names_collide(fleet):
            # Two different byte strings decoded to the same text (b"Jos\xe9" in
            # cp1252 and b"Jos\xc3\xa9" in UTF-8 are both "José"): one codec for
            # the whole file is injective, so fall back to it.
            codec = _codec_for(list(self._strings()))
            codec_of = dict.fromkeys(names, codec)
            table_codec = [codec] * len(opaque_raw)
            fleet = self._decoded(
                names, params, settings, selected, opaque_raw, codec_of, table_codec
            )
        return dataclasses.replace(fleet, warnings=warnings)

    def _robot_codec(
        self, name: str, p: LegacyTable | None, own: dict[tuple[str, str], str]
    ) -> str:
        strings = [name, *(s for key in own for s in key), *own.values()]
        if p is not None:
            strings += _strings(p)
        return _codec_for(strings)

    def _decoded(
        self,
        names: list[str],
        params: dict[str, LegacyTable],
        settings: dict[str, dict[tuple[str, str], str]],
        selected: str | None,
        opaque_raw: list[_Opaque],
        codec_of: dict[str, str],
        table_codec: list[str],
    ) -> Fleet:
        robots = [
            self._robot(n, params.get(n), settings.get(n, {}), codec_of.get(n, "utf-8"))
            for n in names
        ]
        opaque = [
            _opaque(t, owner, codec, codec_of.get(owner, "utf-8") if owner else "utf-8")
            for (t, owner, _why), codec in zip(opaque_raw, table_codec, strict=True)
        ]
        sel = _decoder(codec_of.get(selected, "utf-8"))(selected) if selected is not None else None
        return Fleet(tuple(robots), sel, tuple(opaque))

    def _robot(
        self, name: str, p: LegacyTable | None, own: dict[tuple[str, str], str], codec: str
    ) -> Robot:
        # Settings in map order (that of their table names), whatever the file order.
        keys = [f"{m}:{a}" for m, a in own]
        if any(keys[i] > keys[i + 1] for i in range(len(keys) - 1)) or not self.utf8:
            order = sorted(zip(keys, own, strict=True), key=lambda ka: map_order_key(ka[0]))
            own = {k: own[k] for _s, k in order}
        if codec == "utf-8":
            return Robot(
                name,
                tuple([GlobalParam(k, v) for k, v in p.records]) if p else (),
                tuple([ModuleSettings(m, a, c) for (m, a), c in own.items()]),
            )
        dec = _decoder(codec)
        return Robot(
            name=dec(name),
            params=tuple(GlobalParam(dec(k), dec(v)) for k, v in p.records) if p else (),
            settings=tuple(ModuleSettings(dec(m), dec(a), dec(c)) for (m, a), c in own.items()),
            encoding=codec,
        )


def _opaque_warning(t: LegacyTable, owner: str | None, why: str) -> str | None:
    """The import warning for a table kept verbatim (None: a table we understand).

    A robot's ``RPD_logical_devices`` table is kept verbatim too, and read as
    its device list (``rpdstore.devices``): it warns only if it cannot be read.
    """
    if owner is not None and t.name == devices.table_name(owner):
        try:
            devices.parse_table(OpaqueTable(t.name, t.fields, t.records))
        except devices.DeviceTableError as e:
            return f"table {t.name!r}: {e}; its devices are inferred from the HAD_* modules"
        return None
    return f"table {t.name!r} kept verbatim as an opaque table: {why}"


def _why_opaque(t: LegacyTable, robots: set[str]) -> _Opaque:
    parts = t.name.split(":")
    owner = parts[0] if len(parts) > 1 and parts[0] in robots else None
    if owner is None:
        return t, None, "not an RPD table"
    if len(parts) == 2 and parts[1] == GLOBAL_PARAMS:
        return t, owner, f"expected fields {list(F_PARAMS)} and at least one record"
    if len(parts) == 3 and parts[1]:
        return t, owner, "expected one record with field 'config'"
    return t, owner, "not <robot>:global_params or <robot>:<module>:<alias>"


def _classify(
    tables: list[LegacyTable], robots: set[str], opaque: list[_Opaque]
) -> tuple[dict[str, LegacyTable], dict[str, dict[tuple[str, str], str]]]:
    """The general classification, by the longest listed robot prefix of each name."""
    params: dict[str, LegacyTable] = {}
    settings: dict[str, dict[tuple[str, str], str]] = {}
    for t in tables:
        split = split_robot_table(t.name, robots)
        if split is None:
            opaque.append((t, None, "not an RPD table"))
            continue
        robot, module, alias = split
        if module == GLOBAL_PARAMS and alias is None:
            if t.fields == F_PARAMS and t.records:
                params[robot] = t
            else:
                why = f"expected fields {list(F_PARAMS)} and at least one record"
                opaque.append((t, robot, why))
        elif module and alias is not None:
            if t.fields == F_CONFIG and len(t.records) == 1:
                settings.setdefault(robot, {})[(module, alias)] = t.records[0][0]
            else:
                opaque.append((t, robot, "expected one record with field 'config'"))
        else:
            why = "not <robot>:global_params or <robot>:<module>:<alias>"
            opaque.append((t, robot, why))
    return params, settings


def _names_collide(fleet: Fleet) -> bool:
    """Whether decoding made two robots, or two tables of an export, share a name."""
    robots = [r.name for r in fleet.robots]
    if len(set(robots)) != len(robots):
        return True
    try:
        fleet_to_document(fleet)
    except CollisionError:
        return True
    return False


def _opaque(t: LegacyTable, owner: str | None, codec: str, owner_codec: str) -> OpaqueTable:
    dec = _decoder(codec)
    return OpaqueTable(
        name=dec(t.name),
        fields=tuple(dec(f) for f in t.fields),
        records=tuple(tuple(dec(v) for v in r) for r in t.records),
        encoding=codec,
        robot=_decoder(owner_codec)(owner) if owner is not None else None,
    )


class CollisionError(ValueError):
    """Two tables of an export would get the same name."""


def fleet_to_document(fleet: Fleet) -> LegacyDocument:
    """The legacy tables for ``fleet``; raises CollisionError on a duplicate table name."""
    tables: list[LegacyTable] = []
    by_robot = {r.name: r for r in fleet.robots}
    if fleet.robots:
        tables.append(list_table([(r.name, r.encoding) for r in fleet.robots]))
    if fleet.selected is not None:
        codec = by_robot[fleet.selected].encoding if fleet.selected in by_robot else "utf-8"
        tables.append(selected_table(fleet.selected, codec))
    for r in fleet.robots:
        tables += robot_tables(
            r.name,
            r.encoding,
            [(p.name, p.value) for p in r.params],
            [(s.module, s.alias, s.config) for s in r.settings],
        )
    tables += [opaque_table(o) for o in fleet.opaque]
    seen: set[str] = set()
    for t in tables:
        if t.name in seen:
            raise CollisionError(t.name)
        seen.add(t.name)
    return LegacyDocument.from_tables(tables)


# -- the parts of an export, for writers that stream them (rpdstore.export_stream) ------


def list_table(robots: Sequence[tuple[str, str]]) -> LegacyTable:
    """``RPD_list`` of ``(name, encoding)`` robots, in their order."""
    return LegacyTable(RPD_LIST, F_ROBOT, tuple((_encoder(enc)(n),) for n, enc in robots))


def selected_table(name: str, encoding: str) -> LegacyTable:
    return LegacyTable(SELECTED, F_SELECTED, ((_encoder(encoding)(name),),))


def robot_prefix(name: str, encoding: str) -> str:
    """What the name of each of a robot's own tables starts with: its name as written, ':'."""
    return _encoder(encoding)(name) + ":"


def robot_tables(
    name: str,
    encoding: str,
    params: Sequence[tuple[str, str]],
    settings: Iterable[tuple[str, str, str]],
) -> list[LegacyTable]:
    """A robot's own tables as an export writes them: ``global_params`` (if it has
    parameters, ``(name, value)`` in record order), then one per ``(module, alias,
    config)``; not sorted."""
    if encoding == "utf-8":  # the usual case, without a call per string
        prefix = name + ":"
        tables = [LegacyTable(prefix + GLOBAL_PARAMS, F_PARAMS, tuple(params))] if params else []
        tables += [LegacyTable(f"{prefix}{m}:{a}", F_CONFIG, ((c,),)) for m, a, c in settings]
        return tables
    enc = _encoder(encoding)
    prefix = enc(name) + ":"
    tables = []
    if params:
        recs = tuple((enc(k), enc(v)) for k, v in params)
        tables.append(LegacyTable(prefix + GLOBAL_PARAMS, F_PARAMS, recs))
    for m, a, c in settings:
        tables.append(LegacyTable(f"{prefix}{enc(m)}:{enc(a)}", F_CONFIG, ((enc(c),),)))
    return tables


def opaque_table(o: OpaqueTable) -> LegacyTable:
    """An opaque table as an export writes it (verbatim, in its own encoding)."""
    enc = _encoder(o.encoding)
    return LegacyTable(
        enc(o.name),
        tuple(enc(f) for f in o.fields),
        tuple(tuple(enc(v) for v in rec) for rec in o.records),
    )


def opaque_name(name: str, encoding: str) -> str:
    """The name an opaque table is written under."""
    return _encoder(encoding)(name)
