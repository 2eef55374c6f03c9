"""What profiles cost the robot page (over HTTP, SQLite and PostgreSQL): a flat robot's
page asks nothing of them (its view reads its empty profile list in its own snapshot),
whether or not the store has profiles; a layered robot's page costs a fixed number of
queries whatever its profiles hold and however many robots share them."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from rpdstore.server import asgi
from rpdstore.store import Store

BASE = "http://127.0.0.1:8642"
TOKEN = "g" * 43
BOT = "model/PatrolBot"
BEGUN = "-- a transaction begins"


@pytest.fixture
def web(store: Store) -> Iterator[TestClient]:
    with TestClient(asgi(store, "127.0.0.1", 8642, TOKEN), base_url=BASE) as client:
        assert client.post("/login", data={"token": TOKEN}, follow_redirects=False).is_redirect
        yield client


def statements(store: Store, web: TestClient, robot: str) -> list[str]:
    """The SQL statements ``robot``'s page runs, in order, each transaction's start
    marked :data:`BEGUN` (PostgreSQL's BEGIN is no statement of its own)."""
    seen: list[str] = []

    def record(_conn: object, _cursor: object, statement: str, *_args: object) -> None:
        seen.append(statement)

    def begun(_conn: object) -> None:
        seen.append(BEGUN)

    engine = store.engine()
    event.listen(engine, "before_cursor_execute", record)
    event.listen(engine, "begin", begun)
    try:
        assert web.get(f"/robots/{robot}").status_code == 200
    finally:
        event.remove(engine, "before_cursor_execute", record)
        event.remove(engine, "begin", begun)
    return seen


def test_profiles_cost_a_flat_robot_page_nothing(store: Store, web: TestClient) -> None:
    flat = statements(store, web, "Scout2")
    store.create_profile(BOT)
    store.profile_set_param(BOT, "fleet", "north")
    store.set_robot_profiles("Scout", [BOT])
    assert statements(store, web, "Scout2") == flat  # profiles in the store, none its own
    # One query names profiles: the profile list, in the snapshot its parameters come from.
    asks = [i for i, q in enumerate(flat) if "profile" in q]
    assert len(asks) == 1, asks
    begun = max(i for i, q in enumerate(flat[: asks[0]]) if q == BEGUN)
    assert any("global_param" in q for q in flat[begun : asks[0]])
    layered = len(statements(store, web, "Scout"))
    store.create_profile("site/lab-3")
    store.profile_set_settings("site/lab-3", "HAD_GPS", "0", "[gps]\nCOM_port = COM9\n")
    store.profile_set_key(BOT, "HAD_LASER", "0", "baud_rate", "9600", section="laser")
    for robot in ("Scout", "Scout2", "Guide"):
        store.set_robot_profiles(robot, [BOT, "site/lab-3"])
    # more profiles, tables, keys and robots sharing them: the same cost
    assert len(statements(store, web, "Scout")) == layered
