"""RemoteStore over the real app: its cache, watch, retries, errors, history and edits.

The app runs in-process through FastAPI's TestClient on a real SQLite store
(and PostgreSQL where configured).  A connection that fails is a transport
that raises before handing the request to the app; waiting is recorded, never
done, so no test depends on time.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from rpdstore.client import RemoteStore, ShownLines
from rpdstore.db.timeline import Expect
from rpdstore.edit import NewDevice
from rpdstore.errors import (
    ConflictError,
    EditError,
    NotFoundError,
    RpdstoreError,
    StaleError,
    StoreError,
    TokenError,
    UsageError,
)
from rpdstore.server import create_app
from rpdstore.store import Store

TOKEN = "a-test-token-of-some-length"


class Seen:
    """What went over the wire: each request's method, URL and If-None-Match; each status."""

    def __init__(self, http: httpx.Client) -> None:
        self.requests: list[tuple[str, str, str | None]] = []
        self.statuses: list[int] = []
        http.event_hooks = {"request": [self._request], "response": [self._response]}

    def _request(self, request: httpx.Request) -> None:
        if len(self.requests) > 5000:  # a watch that never sees its change: fail, not hang
            raise AssertionError("over 5000 requests")
        self.requests.append(
            (request.method, request.url.raw_path.decode(), request.headers.get("if-none-match"))
        )

    def _response(self, response: httpx.Response) -> None:
        self.statuses.append(response.status_code)


class Failing(httpx.BaseTransport):
    """The app's transport, but the first ``failures`` requests get ``error`` instead
    (the server down, restarting, or slow), or, with ``answer``, that answer."""

    def __init__(
        self,
        app: httpx.BaseTransport,
        failures: int,
        error: type[httpx.TransportError] = httpx.ConnectError,
        answer: httpx.Response | None = None,
    ) -> None:
        self.app = app
        self.failures = failures
        self.error = error
        self.answer = answer

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        if self.failures > 0:
            self.failures -= 1
            if self.answer is not None:
                return self.answer
            raise self.error("[Errno 111] Connection refused", request=request)
        return self.app.handle_request(request)


@pytest.fixture
def http(store: Store) -> Iterator[TestClient]:
    with TestClient(create_app(store, TOKEN)) as client:
        yield client


@pytest.fixture
def slept() -> list[float]:
    return []


@pytest.fixture
def remote(http: TestClient, slept: list[float]) -> RemoteStore:
    return RemoteStore(http=http, token=TOKEN, sleep=slept.append)


def failing(http: TestClient, failures: int, **kw: Any) -> httpx.Client:
    """A client of the same app whose first ``failures`` requests fail."""
    return httpx.Client(base_url=http.base_url, transport=Failing(http._transport, failures, **kw))


def outcome(call: Callable[[], Any]) -> tuple[str, Any]:
    try:
        return "ok", call()
    except RpdstoreError as e:
        return type(e).__name__, str(e)


# -- the cache --------------------------------------------------------------------------


def test_an_answer_is_revalidated_and_a_304_reuses_it(
    store: Store, http: TestClient, remote: RemoteStore
) -> None:
    seen = Seen(http)
    first = remote.settings_for_module("HAD_GPS", "0", "Guide")
    again = remote.settings_for_module("HAD_GPS", "0", "Guide")
    assert first == again == store.settings_for_module("HAD_GPS", "0", "Guide")
    assert seen.statuses == [200, 304]
    sent = seen.requests[1][2]
    assert sent is not None and sent == remote.cache.get(seen.requests[0][1]).etag  # type: ignore[union-attr]
    store.set_key("HAD_GPS", "0", "baud_rate", "1200", robots=["Guide"])
    moved = remote.settings_for_module("HAD_GPS", "0", "Guide")
    assert seen.statuses[-1] == 200 and "baud_rate = 1200" in moved
    assert remote.aliases("HAD_SONAR", "Guide") == ["0", "1"]
    assert remote.alias_count("HAD_SONAR", "Guide") == 2  # the same URL: a 304
    assert seen.statuses[-1] == 304


def test_a_weak_etag_is_sent_back_as_it_came(store: Store, http: TestClient) -> None:
    big = "[big]\n" + "".join(f"key{i} = {i}\n" for i in range(200))  # gzip-compressed
    store.set_settings("HAD_BIG", "0", big, robots=["Guide"])
    seen = Seen(http)
    remote = RemoteStore(http=http)
    assert remote.settings_for_module("HAD_BIG", "0", "Guide") == big
    assert remote.settings_for_module("HAD_BIG", "0", "Guide") == big
    tag = seen.requests[1][2]
    assert tag is not None and tag.startswith('W/"'), tag
    assert seen.statuses == [200, 304]


def test_the_cache_is_bounded_and_can_be_off(http: TestClient) -> None:
    seen = Seen(http)
    remote = RemoteStore(http=http, cache=3)
    robots = ["Guide", "Porter", "Scout", "Scout2"]
    for robot in robots:
        remote.get_param("model", robot)
    assert len(remote.cache) == 3
    remote.get_param("model", "Guide")  # dropped first: fetched anew, no If-None-Match
    remote.get_param("model", "Scout2")
    assert [tag is None for *_, tag in seen.requests[-2:]] == [True, False]
    off = RemoteStore(http=http, cache=0)
    off.robots()
    off.robots()
    assert len(off.cache) == 0 and seen.requests[-1][2] is None


# -- names in URLs ----------------------------------------------------------------------


def test_every_segment_and_query_value_is_percent_encoded(store: Store, http: TestClient) -> None:
    name = "odd/ ?#%&+;é\udce9"
    store.add_robot("R/1 ?")
    seen = Seen(http)
    remote = RemoteStore(http=http)
    with pytest.raises(NotFoundError) as far:
        remote.get_param(name, "R/1 ?")
    with pytest.raises(NotFoundError) as near:
        store.get_param(name, "R/1 ?")
    assert str(far.value) == str(near.value)
    assert seen.requests[0][1] == (
        "/api/v1/params/odd%2F%20%3F%23%25%26%2B%3B%C3%A9%E9?robot=R%2F1%20%3F"
    )


# -- errors -------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_server_that_cannot_be_reached_is_one_line_naming_it(slept: list[float]) -> None:
    port = _free_port()
    with (
        RemoteStore(f"http://127.0.0.1:{port}", retries=2, sleep=slept.append) as remote,
        pytest.raises(StoreError) as caught,
    ):
        remote.robots()
    assert str(caught.value) == (
        f"cannot reach the rpdstore server at http://127.0.0.1:{port}: connection refused"
    )
    assert slept == [0.25, 0.5]  # two retries, the wait doubling


def test_a_get_is_retried_after_connection_errors(http: TestClient, slept: list[float]) -> None:
    flaky = failing(http, 2)
    remote = RemoteStore(http=flaky, retries=2, backoff=1.0, max_backoff=1.5, sleep=slept.append)
    assert remote.robots() == ["Guide", "Porter", "Scout", "Scout2"]
    assert slept == [1.0, 1.5]
    once = RemoteStore(http=failing(http, 2), retries=1, sleep=slept.append)
    with pytest.raises(StoreError, match="connection refused"):
        once.robots()


def test_a_timeout_says_how_long_it_waited(http: TestClient) -> None:
    slow = failing(http, 1, error=httpx.ReadTimeout)
    remote = RemoteStore(http=slow, timeout=2.5, retries=0)
    with pytest.raises(StoreError, match=r"at http://testserver: no answer within 2.5 s$"):
        remote.robots()


def test_an_answer_that_is_not_json_is_one_line(http: TestClient) -> None:
    page = httpx.Response(200, text="<html>login</html>", headers={"Content-Type": "text/html"})
    remote = RemoteStore(http=failing(http, 1, answer=page))
    with pytest.raises(StoreError) as caught:
        remote.robots()
    assert str(caught.value) == (
        "HTTP 200 from http://testserver/api/v1/robots: the answer is not JSON"
    )


def test_a_write_is_never_sent_twice(store: Store, http: TestClient) -> None:
    remote = RemoteStore(http=failing(http, 1), token=TOKEN, retries=3)
    with pytest.raises(StoreError, match="cannot reach"):
        remote.set_param("wheels", "4", robots=["Guide"])
    assert outcome(lambda: store.get_param("wheels", "Guide"))[0] == "NotFoundError"


@pytest.mark.parametrize(
    "call",
    [
        lambda s: s.get_param("model", "Nobody"),
        lambda s: s.settings_for_module("HAD_GPS", "7", "Guide"),
        lambda s: s.aliases("HAD_NONE", "Guide"),
        lambda s: s.logical_device_pose(5, {2: 1.0}, "Guide"),
        lambda s: s.logical_device_pose(99),
        lambda s: s.setting("HAD_SONAR", "0", "nope", robot="Guide"),
        lambda s: s.show(999),
        lambda s: s.robot_revision("Nobody"),
        lambda s: s.set_param("", "1", robots=["Guide"]),
        lambda s: s.set_param("x", "1", robots=["Nobody"]),
        lambda s: s.set_settings("HAD:X", "0", "", robots=["Guide"]),
        lambda s: s.set_key("HAD_GPS", "0", "new_key", "1", robots=["Guide"]),
        lambda s: s.rename_robot("Guide", "Porter"),
        lambda s: s.add_robot("Guide"),
        lambda s: s.copy_robot("Nobody", "Other"),
        lambda s: s.remove_device("Guide", 99),
        lambda s: s.revert(999),
    ],
)
def test_errors_are_the_store_s_class_and_line(
    store: Store, remote: RemoteStore, call: Callable[[Any], Any]
) -> None:
    with pytest.raises(RpdstoreError) as far:
        call(remote)
    with pytest.raises(RpdstoreError) as near:
        call(store)
    assert str(far.value) == str(near.value)
    # The class, or the one its status stands for (SectionNeededError: an EditError, 400).
    assert isinstance(near.value, type(far.value)), (near.value, far.value)
    assert type(far.value) in (type(near.value), EditError)
    assert store.revision() == 1  # nothing was written


def test_a_malformed_shape_is_a_shape_error(store: Store, remote: RemoteStore) -> None:
    with store.engine(write=True).begin() as conn:  # as a hand-edited legacy file holds it
        conn.exec_driver_sql("UPDATE global_param SET value = '[1 2]' WHERE name = 'shape_2D'")
    assert outcome(lambda: remote.shape_2d("Porter")) == outcome(lambda: store.shape_2d("Porter"))
    assert outcome(lambda: remote.shape_2d("Porter"))[0] == "ShapeError"


def test_writes_need_the_token_and_a_writable_server(store: Store, http: TestClient) -> None:
    wrong = RemoteStore(http=http, token="not-the-token-at-all")
    with pytest.raises(TokenError, match="Authorization: Bearer"):
        wrong.set_param("x", "1", robots=["Guide"])
    with TestClient(create_app(store)) as read_only, pytest.raises(StoreError, match="read-only"):
        RemoteStore(http=read_only, token=TOKEN).set_param("x", "1", robots=["Guide"])


# -- history --------------------------------------------------------------------------------


def test_history_and_show_are_the_store_s(store: Store, remote: RemoteStore) -> None:
    store.set_param("max_v", "1.0", robots=["Guide", "Porter"], message="faster")
    store.set_param("max_v", "2.0", robots=["Porter"])
    assert remote.history() == store.history()
    assert remote.history("Guide") == store.history("Guide")
    assert [c.id for c in remote.history("Porter")] == [3, 2, 1]
    shown = store.show(2)
    assert remote.show(2) == ShownLines(shown.info, tuple(shown.diff.lines()))


def test_setting_reads_one_key_as_the_store_does(store: Store, remote: RemoteStore) -> None:
    store.set_settings("HAD_X", "0", "[a]\nk = 1 // one\n[b]\nk = 2\n", robots=["Guide"])
    assert remote.setting("HAD_X", "0", "K", "a", "Guide") == store.setting(
        "HAD_X", "0", "K", "a", "Guide"
    )
    assert remote.setting("HAD_X", "0", "k", "a", "Guide").number == 1.0
    for call in (
        lambda s: s.setting("HAD_X", "0", "k", robot="Guide"),
        lambda s: s.setting("HAD_X", "0", "k", "c", "Guide"),
        lambda s: s.setting("HAD_X", "", "z", robot="Guide"),
    ):
        assert outcome(lambda c=call: c(remote)) == outcome(lambda c=call: c(store))  # type: ignore[misc]


# -- watch --------------------------------------------------------------------------------


def test_watch_yields_each_new_revision(store: Store, http: TestClient) -> None:
    Seen(http)  # the guard against a watch that never sees its change
    remote = RemoteStore(http=http)
    changes = remote.watch(wait=0)  # the revision now, read before next()
    store.set_param("a", "1", robots=["Guide"])
    assert next(changes) == 2
    store.set_param("b", "1", robots=["Porter"])
    assert next(changes) == 3


def test_watch_of_a_robot_wakes_for_that_robot_only(store: Store, http: TestClient) -> None:
    Seen(http)
    remote = RemoteStore(http=http)
    porter = remote.watch("Porter", wait=0)
    store.set_param("a", "1", robots=["Porter"])  # changeset 2
    store.set_param("a", "1", robots=["Guide"])  # changeset 3: not Porter's
    assert next(porter) == 2
    store.set_param("b", "1", robots=["Guide"])
    store.set_param("b", "1", robots=["Porter"])  # changeset 5
    assert next(porter) == 5


def test_watch_reconnects_with_a_capped_backoff(
    store: Store, http: TestClient, slept: list[float]
) -> None:
    restarting = failing(http, 0)
    remote = RemoteStore(http=restarting, backoff=1.0, max_backoff=3.0, sleep=slept.append)
    changes = remote.watch(wait=0)
    store.set_param("a", "1", robots=["Guide"])
    assert isinstance(restarting._transport, Failing)
    restarting._transport.failures = 5  # the server goes away for five attempts
    assert next(changes) == 2
    assert slept == [1.0, 2.0, 3.0, 3.0, 3.0]


def test_watch_waits_as_long_as_a_busy_server_says(
    store: Store, http: TestClient, slept: list[float]
) -> None:
    busy = httpx.Response(503, headers={"Retry-After": "7"}, json={"error": "too many waiters"})
    client = failing(http, 0, answer=busy)
    remote = RemoteStore(http=client, sleep=slept.append)
    changes = remote.watch(wait=0)
    store.set_param("a", "1", robots=["Guide"])
    assert isinstance(client._transport, Failing)
    client._transport.failures = 2
    assert next(changes) == 2
    assert slept == [7.0, 7.0]


def test_watch_raises_what_is_no_outage(http: TestClient) -> None:
    gone = httpx.Response(404, json={"error": "unknown robot 'Nobody'"})
    client = failing(http, 0, answer=gone)
    changes = RemoteStore(http=client).watch("Guide", wait=0)
    assert isinstance(client._transport, Failing)
    client._transport.failures = 1
    with pytest.raises(NotFoundError, match=r"^unknown robot 'Nobody'$"):
        next(changes)
    with pytest.raises(UsageError, match="since -1"):
        RemoteStore(http=http).watch(since=-1)


# -- writes ---------------------------------------------------------------------------------


def test_a_write_checked_against_the_robot_s_revision(store: Store, remote: RemoteStore) -> None:
    seen = remote.robot_revision("Guide")
    done = remote.set_param("wheels", "4", robots=["Guide"], expect=seen, actor="tool")
    assert (done.changeset, done.robots) == (2, ("Guide",))
    assert store.get_param("wheels", "Guide") == "4"
    assert store.history()[0].actor == "tool"
    with pytest.raises(StaleError) as caught:
        remote.set_param("wheels", "6", robots=["Guide"], expect=Expect({"Guide": seen}))
    assert (caught.value.robot, caught.value.expected, caught.value.current) == ("Guide", 1, 2)
    assert str(caught.value) == str(StaleError("Guide", seen, 2))
    assert store.get_param("wheels", "Guide") == "4"  # nothing written
    assert remote.robot_revision("Guide") == 2
    remote.unset_param("wheels", robots=["Guide"], expect=2)
    assert outcome(lambda: store.get_param("wheels", "Guide"))[0] == "NotFoundError"


def test_a_bulk_write_checked_against_the_store_s_revision(
    store: Store, remote: RemoteStore
) -> None:
    done = remote.set_param("max_v", "1.0", robots=["Scout*"], expect=Expect(store=1))
    assert done.robots == ("Scout", "Scout2")
    with pytest.raises(StaleError) as caught:
        remote.set_key("HAD_GPS", "*", "baud_rate", "1", all_robots=True, expect=Expect(store=1))
    assert (caught.value.robot, caught.value.expected, caught.value.current) == (None, 1, 2)
    done = remote.set_key("HAD_GPS", "*", "baud_rate", "4800", all_robots=True, message="slow")
    assert store.history()[0].message == "slow"
    assert "baud_rate = 4800" in store.settings_for_module("HAD_GPS", "0", "Porter")


def test_each_write_the_api_has(store: Store, remote: RemoteStore) -> None:
    remote.set_settings("HAD_X", "0", "[x]\na = 1\n", robots=["Guide"], expect=1)
    assert store.settings_for_module("HAD_X", "0", "Guide") == "[x]\na = 1\n"
    remote.set_settings("HAD_X", "left", "[x]\n", robots=["Guide"], allow_named_alias=True)
    remote.set_key("HAD_X", "0", "a", "2", section="x", robots=["Guide"], expect=3)
    assert store.setting("HAD_X", "0", "a", robot="Guide").value == "2"
    remote.remove_settings("HAD_X", "left", robots=["Guide"])
    assert store.aliases("HAD_X", "Guide") == ["0"]
    sonar = NewDevice("sonar", x=0.1, yaw=90.0, module="HAD_SONAR", alias="9")
    done = remote.add_device("Guide", sonar, settings=("HAD_SONAR", "9", "[s]\nport = 9\n"))
    added = store.find_logical_devices_by_type("sonar", "Guide")[-1]
    assert (added.module, added.alias, added.pose.yaw) == ("HAD_SONAR", "9", 90.0)
    remote.remove_device("Guide", added.id, expect=done.changeset)
    assert added.id not in [d.id for d in store.all_logical_devices("Guide")]
    remote.add_robot("New one")
    remote.copy_robot("Guide", "Guide copy")
    assert store.get_param("model", "Guide copy") == store.get_param("model", "Guide")
    remote.rename_robot("Guide copy", "Guide/2")
    remote.remove_robots(["New one"])
    assert store.robots() == ["Guide", "Porter", "Scout", "Scout2", "Guide/2"]
    reverted = remote.revert(2, force=True)
    assert (reverted.reverted, reverted.robots) == (2, ("Guide",))
    assert outcome(lambda: store.aliases("HAD_X", "Guide"))[0] == "NotFoundError"


@pytest.mark.parametrize(
    "call",
    [
        lambda s: s.set_param("x", "1", robots=["Gu*"], expect=1),  # a glob, one revision
        lambda s: s.set_param("x", "1", robots=["Guide", "Porter"], expect=1),
        lambda s: s.set_param("x", "1", robots=["Guide"], expect=1, message="why"),
        lambda s: s.set_param("x", "1", robots=["Guide"], expect=Expect({"Porter": 1})),
        lambda s: s.set_key("HAD_GPS", "[0]", "k", "1", robots=["Guide"], expect=1),
        lambda s: s.remove_robots(["Scout*"]),
        lambda s: s.add_device("Guide", NewDevice("laser"), message="why"),
        lambda s: s.revert(1, expect=Expect({"Guide": 1})),
    ],
)
def test_an_edit_the_api_cannot_make_as_asked_is_refused_before_sending(
    store: Store, http: TestClient, call: Callable[[RemoteStore], Any]
) -> None:
    seen = Seen(http)
    with pytest.raises(UsageError, match=r"over HTTP|write API"):
        call(RemoteStore(http=http, token=TOKEN))
    assert seen.requests == [] and store.revision() == 1


def test_a_conflict_keeps_its_class(store: Store, remote: RemoteStore) -> None:
    store.set_param("x", "1", robots=["Guide"])
    store.set_param("x", "2", robots=["Guide"])
    with pytest.raises(ConflictError) as caught:
        remote.revert(2)
    assert str(caught.value) == outcome(lambda: store.revert(2))[1]
    assert not isinstance(caught.value, EditError)
