"""The change feed behind ``GET /api/v1/changes``: one watcher per process, waiters woken by it.

On SQLite and PostgreSQL: a commit from another connection or another process
(the CLI) wakes the waiters on the store and on the robots it touched, and no
others; the waiter cap answers 503 with Retry-After; a notification is sent
only by a committed write; the feed survives its PostgreSQL connection dying.
"""

from __future__ import annotations

import asyncio
import subprocess
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient
from helpers import RPDSTORE

from rpdstore.db import notify
from rpdstore.server import create_app
from rpdstore.server.changes import ChangeFeed, TooManyWaiters, _PostgresWatch
from rpdstore.server.names import quote_name
from rpdstore.store import Store, open_store

SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
FIXTURES = Path(__file__).parent / "fixtures" / "legacy"


@pytest.fixture
def writer(store_url: str, store: Store) -> Iterator[Store]:
    """A second Store on the same database: its commits come from another connection."""
    with open_store(store_url) as other:
        yield other


def test_a_commit_wakes_the_store_waiters_and_those_of_the_robots_it_touched(
    store: Store, writer: Store
) -> None:
    async def scenario() -> tuple[int, int, int, int]:
        feed = ChangeFeed(store, cadence=0.01)
        await feed.start()
        since = feed.revision
        anything = asyncio.create_task(feed.wait(since, 10.0))
        porter = asyncio.create_task(feed.wait(store.robot_revision("Porter"), 10.0, "Porter"))
        guide = asyncio.create_task(feed.wait(store.robot_revision("Guide"), 0.5, "Guide"))
        await asyncio.sleep(0.05)
        assert feed.waiters == 3
        await asyncio.to_thread(writer.set_param, "wheels", "4", robots=["Porter"])
        done = await asyncio.gather(anything, porter, guide)
        await feed.stop()
        return since, *done

    since, anything, porter, guide = asyncio.run(scenario())
    assert anything == porter == store.revision() == since + 1
    assert porter == store.robot_revision("Porter")
    assert guide == store.robot_revision("Guide") < porter  # not woken: timed out unchanged


def test_a_cli_write_in_another_process_wakes_a_waiter(store: Store, store_url: str) -> None:
    async def scenario() -> int:
        feed = ChangeFeed(store, cadence=0.01)
        await feed.start()
        waiting = asyncio.create_task(feed.wait(feed.revision, 30.0, "Scout"))
        await asyncio.sleep(0.05)
        cli = [str(RPDSTORE), "--db", store_url, "param", "set", "max_speed", "1.5", "-r", "Scout"]
        done = await asyncio.to_thread(subprocess.run, cli, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        revision = await waiting
        await feed.stop()
        return revision

    assert asyncio.run(scenario()) == store.robot_revision("Scout") == store.revision()


def test_a_waiter_whose_revision_is_behind_answers_at_once(store: Store, writer: Store) -> None:
    writer.set_param("wheels", "6", robots=["Guide"])

    async def scenario() -> tuple[int, int]:
        feed = ChangeFeed(store)
        store_rev = await feed.wait(0, 30.0)
        robot_rev = await feed.wait(0, 30.0, "Guide")
        await feed.stop()
        return store_rev, robot_rev

    assert asyncio.run(scenario()) == (store.revision(), store.robot_revision("Guide"))


def test_beyond_max_waiters_a_waiter_is_refused(store: Store) -> None:
    async def scenario() -> None:
        feed = ChangeFeed(store, max_waiters=2)
        await feed.start()
        held = [asyncio.create_task(feed.wait(feed.revision, 0.3)) for _ in range(2)]
        await asyncio.sleep(0.05)
        with pytest.raises(TooManyWaiters, match="holds 2 waiting /changes requests"):
            await feed.wait(feed.revision, 0.3)
        # An answer that needs no waiting is no waiter: it is still given.
        assert await feed.wait(0, 0.3) == feed.revision
        await asyncio.gather(*held)
        assert feed.waiters == 0
        await feed.wait(feed.revision, 0.01)  # room again
        await feed.stop()

    asyncio.run(scenario())


def test_http_changes_with_a_robot_and_the_503_with_retry_after(store: Store) -> None:
    store.copy_robot("Guide", "a/b ?#%&+;\u00e9")
    name = "a/b ?#%&+;\u00e9"
    app = create_app(store, max_waiters=0)
    with TestClient(app) as http:
        r = http.get(f"/api/v1/changes?robot={quote_name(name)}")
        assert r.status_code == 200, r.text
        assert r.json() == {"revision": store.robot_revision(name), "changed": True}
        r = http.get(f"/api/v1/changes?since={store.revision()}&robot={quote_name(name)}")
        assert r.json() == {"revision": store.robot_revision(name), "changed": False}
        assert r.headers["cache-control"] == "no-store"
        r = http.get(f"/api/v1/changes?since={store.revision()}&wait=5")
        assert r.status_code == 503
        assert r.headers["retry-after"] == "2"
        assert "serve --max-waiters" in r.json()["error"]
        # An unknown robot is a 404, as on every route, not a wait that never ends.
        r = http.get("/api/v1/changes?robot=Nobody&wait=30")
        assert r.status_code == 404
        assert r.json()["error"].startswith("unknown robot 'Nobody'")


def test_a_legacy_name_waits_on_the_robot_the_importer_decoded(tmp_path: Path) -> None:
    with open_store(tmp_path / "s.sqlite") as store:
        store.import_file(FIXTURES / "quirks" / "iso_8859_1_midword.db")
        as_mrpt_read = "Caf\udce9 au lait"  # the file's latin-1 byte, as MRPT reads it
        with TestClient(create_app(store)) as http:
            r = http.get(f"/api/v1/changes?robot={quote_name(as_mrpt_read)}")
            assert r.status_code == 200, r.text
            assert r.json()["revision"] == store.robot_revision("Caf\u00e9 au lait") > 0
            # Repeated, the last one counts, as FastAPI reads every other parameter.
            r = http.get(f"/api/v1/robot-name?robot=Nobody&robot={quote_name(as_mrpt_read)}")
            assert r.json() == {"robot": "Caf\u00e9 au lait"}


def test_a_robot_removed_while_waited_on_wakes_its_waiter(store: Store, writer: Store) -> None:
    async def scenario() -> int:
        feed = ChangeFeed(store, cadence=0.01)
        waiting = asyncio.create_task(feed.wait(store.robot_revision("Scout2"), 30.0, "Scout2"))
        await asyncio.sleep(0.1)
        await asyncio.to_thread(writer.remove_robots, ["Scout2"])
        revision = await waiting
        await feed.stop()
        return revision

    assert asyncio.run(scenario()) == store.revision()


def test_postgresql_notifies_only_what_commits(backend: str, store: Store, store_url: str) -> None:
    if backend != "postgresql":
        pytest.skip("NOTIFY is PostgreSQL's")
    import psycopg

    url = sa.make_url(store_url).set(drivername="postgresql").render_as_string(False)
    with psycopg.connect(url, autocommit=True) as listener:
        listener.execute(f"LISTEN {notify.CHANNEL}")
        engine = store.engine(write=True)
        with pytest.raises(RuntimeError), engine.begin() as conn:
            notify.announce(conn, 12345)
            raise RuntimeError("rolled back")
        schema = listener.execute("SELECT current_schema()").fetchone()[0]  # type: ignore[index]
        heard = [n.payload for n in listener.notifies(timeout=0.3)]
        assert f"{schema}:12345" not in heard
        store.set_param("wheels", "6", robots=["Guide"])
        ours = f"{schema}:{store.revision()}"
        # Other tests' stores (other schemas of the database) notify too.
        assert any(n.payload == ours for n in listener.notifies(timeout=10.0))


def test_postgresql_feed_survives_its_connection_dying(
    backend: str, store: Store, writer: Store, store_url: str
) -> None:
    if backend != "postgresql":
        pytest.skip("the LISTEN connection is PostgreSQL's")

    async def scenario() -> int:
        feed = ChangeFeed(store)
        await feed.start()
        watch = feed._task
        assert watch is not None
        # Kill the feed's own connection from outside, as a server restart would.
        assert isinstance(feed.watch, _PostgresWatch)
        await asyncio.to_thread(_terminate, writer, feed.watch.conn.info.backend_pid)
        waiting = asyncio.create_task(feed.wait(feed.revision, 30.0, "Porter"))
        await asyncio.sleep(0.2)
        await asyncio.to_thread(writer.set_param, "wheels", "8", robots=["Porter"])
        revision = await waiting
        await feed.stop()
        return revision

    assert asyncio.run(scenario()) == store.robot_revision("Porter")


def _terminate(store: Store, pid: int) -> None:
    with store.engine().connect() as conn:
        conn.execute(sa.text("SELECT pg_terminate_backend(:pid)"), {"pid": pid})


def test_the_long_poll_path_answers_as_the_route_would(store: Store) -> None:
    """LongPolls answers plain queries itself, and leaves the rest to the route (422s)."""
    rev, porter = store.revision(), store.robot_revision("Porter")
    expected = {
        "": (200, {"revision": rev, "changed": True}),
        f"since={rev}&wait=0.05": (200, {"revision": rev, "changed": False}),
        "since=1&robot=Porter": (200, {"revision": porter, "changed": porter > 1}),
        "robot=Nobody": (404, None),
        "wait=61": (422, None),
        "since=-1": (422, None),
        "since=x": (422, None),
        "wait=nan": (422, None),
        "other=1": (200, {"revision": rev, "changed": True}),  # ignored, as FastAPI does
    }
    with TestClient(create_app(store)) as http:
        for query, (status, body) in expected.items():
            r = http.get(f"/api/v1/changes?{query}")
            assert r.status_code == status, (query, r.text)
            if body is not None:
                assert r.json() == body, query
                assert r.headers["cache-control"] == "no-store"
            else:
                assert set(r.json()) == {"error"}, query


def test_a_store_the_feed_cannot_reach_is_a_503_not_a_500() -> None:
    unreachable = open_store("postgresql+psycopg://postgres@127.0.0.1:1/test")
    with unreachable, TestClient(create_app(unreachable), raise_server_exceptions=False) as http:
        r = http.get("/api/v1/changes?since=0&wait=1")
    assert r.status_code == 503
    assert "127.0.0.1:1" in r.json()["error"] and "\n" not in r.json()["error"]
