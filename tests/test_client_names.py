"""RemoteStore answers every name exactly as the store does, legacy bytes included.

The names are those of the genuine MRPT files in ``fixtures/legacy``: as the
store lists them, and as MRPT read them (``NAME.json``, where a byte that is
not UTF-8 is a ``\\udcXX`` escape and the store holds the text the importer
decoded, ``Café`` for ``Caf\\udce9``).  Each answer of the remote store (the real
app through FastAPI's TestClient) must equal the local store's, or be the same
error class with the same one-line message.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from helpers import rpd_file

from rpdstore import ini
from rpdstore.client import RemoteStore, quote_name
from rpdstore.errors import NotFoundError, RpdstoreError, UsageError
from rpdstore.importers.csimpledb.document import from_bytes
from rpdstore.query import DevicePose
from rpdstore.server import create_app
from rpdstore.server.names import exact_path
from rpdstore.store import Store, open_store

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
VECTORS = [
    v for v in json.loads((LEGACY / "MANIFEST.json").read_text("utf-8"))["vectors"] if v["loads"]
]
#: Robots of a file checked with every service; after them, only those whose
#: names are new (fleet_200: 200 robots alike), and every robot by name.
FULL = 3

Answer = tuple[str, Any]


def answer(call: Callable[[], Any]) -> Answer:
    """What a call answered: ("ok", value) or (error class, its one line).

    A pose travels rounded to a nanometre (``DevicePose.to_json``): compared so.
    """
    try:
        found = call()
        return "ok", found.to_json() if isinstance(found, DevicePose) else found
    except RpdstoreError as e:
        message = str(e)
        assert "\n" not in message, message
        message.encode("utf-8")  # it renders: no bare \udcXX escape left in it
        return type(e).__name__, message


class Names:
    """The robots, parameters and settings tables a file names (MRPT's view of it)."""

    def __init__(self, robots: list[str]) -> None:
        self.robots = robots
        self.params: dict[str, list[str]] = {r: [] for r in robots}
        self.settings: dict[str, list[tuple[str, str]]] = {r: [] for r in robots}


def mrpt_names(read_back: dict[str, Any]) -> Names:
    """The names in a ``NAME.json`` (what MRPT read), by the longest robot prefix."""
    listed = read_back.get("RPD_list", {"records": []})["records"]
    names = Names([r[0] for r in listed if r])
    for table, content in read_back.items():
        owners = [r for r in names.robots if table.startswith(f"{r}:")]
        if not owners:
            continue
        robot = max(owners, key=len)
        rest = table[len(robot) + 1 :]
        fields = [f.lower() for f in content["fields"]]
        if rest == "global_params" and "param" in fields:
            at = fields.index("param")
            names.params[robot] += [rec[at] for rec in content["records"] if len(rec) > at]
        elif rest.count(":") == 1:
            module, alias = rest.split(":")
            names.settings[robot].append((module, alias))
    return names


def store_names(store: Store) -> Names:
    names = Names(store.robots())
    for robot in names.robots:
        view = store.robot_view(robot)
        names.params[robot] = [p.name for p in view.params]
        names.settings[robot] = [(s.module, s.alias) for s in view.settings]
    return names


@pytest.fixture(params=VECTORS, ids=[v["file"] for v in VECTORS])
def vector(request: pytest.FixtureRequest) -> dict[str, Any]:
    found: dict[str, Any] = request.param
    return found


@pytest.fixture
def served(vector: dict[str, Any], store_url: str) -> Iterator[tuple[Store, RemoteStore]]:
    with open_store(store_url) as store:
        store.import_file(LEGACY / vector["file"])
        with TestClient(create_app(store)) as http:
            yield store, RemoteStore(http=http)


#: A method of both stores and its arguments.
Call = tuple[str, tuple[Any, ...]]


def check_robot(store: Store, remote: RemoteStore, robot: str | None, names: Names) -> int:
    """Every service for ``robot`` and the names the file gives it; how many compared."""
    calls: list[Call] = []
    own = names.params.get(robot or "", []) if robot is not None else []
    for name in [*own, "robot_name", "", "no_such_param", "SHAPE_2D"]:
        calls.append(("get_param", (name, robot)))
    tables = names.settings.get(robot or "", []) if robot is not None else []
    for module in [*dict.fromkeys(m for m, _ in tables), "", "NO_SUCH_MODULE"]:
        calls.append(("get_param", (f"{module}:num_alias", robot)))
        calls += [("aliases", (module, robot)), ("alias_count", (module, robot))]
        calls.append(("settings_for_module", (module, "", robot)))
        calls.append(("settings_for_module", (module, "99", robot)))
    for module, alias in tables:
        calls.append(("settings_for_module", (module, alias, robot)))
        kind, config = answer(partial(store.settings_for_module, module, alias, robot))
        keys = [(e.key, e.section) for e in ini.entries(config)] if kind == "ok" else []
        for key, section in [*keys, ("no_such_key", None)]:
            calls.append(("setting", (module, alias, key, None, robot)))
            calls.append(("setting", (module, alias, key, section, robot)))
    calls.append(("shape_2d", (robot,)))
    calls.append(("all_logical_devices", (robot,)))
    calls.append(("find_logical_devices_by_type", ("sonar", robot)))
    kind, devices = answer(partial(store.all_logical_devices, robot))
    for d in devices if kind == "ok" else []:
        calls.append(("logical_device_pose", (d.id, None, robot)))
    for method, args in calls:
        local = answer(partial(getattr(store, method), *args))
        assert answer(partial(getattr(remote, method), *args)) == local, (method, args, local)
    return len(calls)


def test_the_remote_store_answers_every_name_as_the_store(
    vector: dict[str, Any], served: tuple[Store, RemoteStore]
) -> None:
    store, remote = served
    read = json.loads((LEGACY / vector["read_back"]).read_text("utf-8"))
    held, mrpt = store_names(store), mrpt_names(read)
    assert remote.robots() == held.robots
    assert answer(remote.robot_name) == answer(store.robot_name)
    compared = check_robot(store, remote, None, held)  # the selected robot
    seen: set[tuple[str, ...]] = set()  # ("p", param) and ("s", module, alias)
    checked: set[tuple[str, str, str]] = set()
    for names in (held, mrpt):
        for i, robot in enumerate(names.robots):
            new: set[tuple[str, ...]] = {("p", p) for p in names.params[robot]}
            new |= {("s", m, a) for m, a in names.settings[robot]}
            same = (robot, repr(names.params[robot]), repr(names.settings[robot])) in checked
            if not same and (i < FULL or not new <= seen):
                compared += check_robot(store, remote, robot, names)
                checked.add((robot, repr(names.params[robot]), repr(names.settings[robot])))
                seen |= new
            else:
                local = answer(partial(store.get_param, "robot_name", robot))
                assert answer(partial(remote.get_param, "robot_name", robot)) == local
    assert compared > 0


def test_a_name_as_mrpt_read_it_finds_what_the_store_name_finds(
    vector: dict[str, Any], served: tuple[Store, RemoteStore]
) -> None:
    """``Caf\\udce9 au lait`` (MRPT's bytes) names the robot the store holds as
    ``Café au lait``: its parameters are found, by either name."""
    store, remote = served
    read = json.loads((LEGACY / vector["read_back"]).read_text("utf-8"))
    held, mrpt = store_names(store), mrpt_names(read)
    assert len(mrpt.robots) == len(held.robots)
    for theirs, ours in zip(mrpt.robots, held.robots, strict=True):
        if (theirs, mrpt.params[theirs]) == (ours, held.params[ours]):
            continue  # the same names: the test above compared them
        for s in (store, remote):
            assert s.get_param("robot_name", theirs) == ours
        if len(mrpt.params[theirs]) != len(held.params[ours]):
            continue  # a parameter table the store keeps verbatim: not a parameter table
        for their_name, our_name in zip(mrpt.params[theirs], held.params[ours], strict=True):
            expected = answer(partial(store.get_param, our_name, ours))
            for s in (store, remote):
                assert answer(partial(s.get_param, their_name, theirs)) == expected


# -- legacy bytes in every kind of name ---------------------------------------------------

TOKEN = "a-test-token-of-some-length"
#: A robot written by a Windows tool: cp1252 bytes in its name, parameter, module and alias.
LATIN = {
    "robot": from_bytes(b"Se\xf1or"),
    "param": from_bytes(b"gr\xf6\xdfe"),
    "module": from_bytes(b"HAD_C\xc1MARA"),
    "alias": from_bytes(b"\xe9"),
}


@pytest.fixture
def latin(tmp_path: Path, store_url: str) -> Iterator[tuple[Store, RemoteStore]]:
    robot, param, module, alias = LATIN.values()
    path = rpd_file(
        tmp_path / "latin.db",
        [robot, "Plain"],
        selected=robot,
        params={robot: [(param, "1.5"), ("shape_2D", "[0 1 1; 0 0 1]")]},
        settings={robot: {(module, alias): "[cam]\nfps = 30\n", (module, "0"): "[cam]\nfps=5"}},
    )
    with open_store(store_url) as store:
        store.import_file(path)
        with TestClient(create_app(store, TOKEN)) as http:
            yield store, RemoteStore(http=http)


def test_names_holding_bytes_find_what_the_importer_decoded(
    latin: tuple[Store, RemoteStore],
) -> None:
    store, remote = latin
    robot, param, module, alias = LATIN.values()
    assert store.robots() == ["Señor", "Plain"]
    for s in (store, remote):
        assert s.get_param(param, robot) == "1.5" == s.get_param("größe", "Señor")
        assert s.get_param("robot_name", robot) == "Señor"  # as the store names it
        assert s.settings_for_module(module, alias, robot) == "[cam]\nfps = 30\n"
        assert s.aliases(module, robot) == ["0", "é"]
        assert s.alias_count(module) == 2
        assert s.setting(module, alias, "FPS", robot=robot).number == 30.0
        assert s.shape_2d(robot).x == (0.0, 1.0, 1.0)
        assert s.all_logical_devices(robot) == store.all_logical_devices("Señor")


@pytest.mark.parametrize(
    ("call", "error"),
    [
        (lambda s: s.get_param("x", from_bytes(b"Se\xf1ora")), "unknown robot 'Se\\udcf1ora'"),
        (lambda s: s.get_param("x", from_bytes(b"Se\xf1or")), "robot 'Señor' has no parameter"),
        (
            lambda s: s.settings_for_module(from_bytes(b"HAD_\xff"), "0", "Señor"),
            "robot 'Señor' has no module 'HAD_\\udcff'",
        ),
        (lambda s: s.aliases(from_bytes(b"\x81"), "Señor"), "no module '\\udc81'"),
        (lambda s: s.get_param("x", from_bytes(b"Plain\x9d")), "unknown robot 'Plain\\udc9d'"),
        (
            lambda s: s.setting(LATIN["module"], LATIN["alias"], "x", robot="Señor"),
            "settings Señor:HAD_C\\udcc1MARA:\\udce9 have no key 'x'",
        ),
        (
            lambda s: s.setting(
                "HAD_C\udcc1MARA", "\udce9", from_bytes(b"\xe9"), robot="Se\udcf1or"
            ),
            "have no key '\\udce9'",
        ),
    ],
)
def test_a_name_holding_bytes_that_name_nothing_is_one_line(
    latin: tuple[Store, RemoteStore], call: Callable[[Store | RemoteStore], Any], error: str
) -> None:
    store, remote = latin
    local = answer(lambda: call(store))
    assert local[0] == "NotFoundError" and error in local[1], local
    assert answer(lambda: call(remote)) == local


def test_a_surrogate_that_is_no_byte_names_nothing(latin: tuple[Store, RemoteStore]) -> None:
    """``\\ud800`` is no ``surrogateescape`` byte: the store finds nothing, and the
    client, which cannot send it, says so."""
    store, remote = latin
    with pytest.raises(NotFoundError, match=r"unknown robot '\\ud800'"):
        store.get_param("x", "\ud800")
    with pytest.raises(UsageError, match="names nothing"):
        remote.get_param("x", "\ud800")


#: Names needing every escape: separators, spaces, Unicode, a legacy byte.
ODD_NAMES = ["plain", "a/b", "?#%&+;", " spaced ", "Müller-Ñandú", "日本", "Caf\udce9", "..."]


@pytest.mark.parametrize("name", ODD_NAMES)
def test_names_are_quoted_as_the_server_unquotes_them(name: str) -> None:
    """The client's segment, routed as the server routes it (exact_path, then the 'name'
    convertor), is the name again: one segment, '/' and bytes included."""
    from starlette.convertors import CONVERTOR_TYPES

    segment = exact_path(quote_name(name).encode("ascii"))
    assert "/" not in segment
    assert CONVERTOR_TYPES["name"].convert(segment) == name


@pytest.mark.parametrize("name", [".", ".."])
def test_a_dot_segment_is_escaped_so_that_no_url_normalisation_drops_it(name: str) -> None:
    assert quote_name(name) == "%2E" * len(name)


def test_dot_names_and_separators_reach_the_robot_they_name(store_url: str) -> None:
    with open_store(store_url) as store:
        for name in (".", "..", "a/b", "x?y#z", "100%", "a+b c"):
            store.add_robot(name)
            store.set_param(name, f"value of {name}", robots=[name.replace("?", "[?]")])
        with TestClient(create_app(store)) as http:
            remote = RemoteStore(http=http)
            for name in (".", "..", "a/b", "x?y#z", "100%", "a+b c"):
                assert remote.get_param(name, name) == f"value of {name}"
                assert remote.robot_revision(name) == store.robot_revision(name)


def test_a_legacy_name_reaches_the_routes_beyond_the_services(
    latin: tuple[Store, RemoteStore],
) -> None:
    """History, revisions, watching and a robot's own writes name the robot as the store
    does: the client asks the services (which find ``Se\\udcf1or``) for its name first."""
    store, remote = latin
    raw = LATIN["robot"]
    assert remote.robot_revision(raw) == store.robot_revision("Señor")
    assert remote.history(raw) == store.history("Señor")
    changes = remote.watch(raw, wait=0)
    remote.token = TOKEN
    done = remote.set_param("wheels", "4", robots=[raw], expect=store.robot_revision("Señor"))
    assert done.robots == ("Señor",) and store.get_param("wheels", "Señor") == "4"
    assert next(changes) == done.changeset
    with pytest.raises(NotFoundError, match=r"unknown robot 'Se\\udcf1ora'"):
        remote.history(from_bytes(b"Se\xf1ora"))
