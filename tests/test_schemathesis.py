"""Schemathesis over the served OpenAPI spec, every check: the spec says what the server does.

Every operation of ``/api/v1/openapi.json`` is fuzzed against the real app on a
store holding the bundled device sample, with the write token, so the write
routes run too: on SQLite, and on PostgreSQL when ``$RPDSTORE_TEST_PG_URL``
names a server (the ``store`` fixture, tests/conftest.py).  All of
schemathesis' checks run: no server error, only documented statuses, content
types and headers, bodies that match their schemas, invalid requests refused,
valid ones accepted, undeclared methods answered 405.  The seed is fixed
(``derandomize``), so a failure reproduces.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.config import SchemathesisConfig  # noqa: E402

from rpdstore.server import asgi  # noqa: E402
from rpdstore.server._asgi import ASGIApp  # noqa: E402
from rpdstore.store import Store, open_store  # noqa: E402

TOKEN = "s" * 43
#: Examples per operation.  100 took ~3.5 min of the suite's wall time once the 13
#: profile operations (issue 15) came, and CI has 20 minutes for everything; with
#: derandomize the same 60 examples run every time.
EXAMPLES = 60
# What the checks expect besides their defaults, and why.
CONFIG: dict[str, Any] = {
    "checks": {
        # 428 Precondition Required (RFC 6585) is the answer to a write without
        # its required If-Match.
        "missing_required_header": {"expected-statuses": [400, 401, 403, 406, 415, 422, 428]},
        # A well-formed request the store refuses: an edit that cannot be made
        # (400), an If-Match that is stale or no ETag of the robot (412), a
        # shape_2D that is not a matrix (422).
        # A write whose If-Match cannot match is refused (412) before the store sees
        # its body; FastAPI's lax parsing takes 0 and 1 for booleans, so a body the
        # spec calls invalid gets that far.
        "negative_data_rejection": {
            "expected-statuses": [400, 401, 403, 404, 405, 406, 409, 412, 415, 422, 428, 429, "5xx"]
        },
        "positive_data_acceptance": {
            "expected-statuses": ["2xx", "3xx", 400, 401, 403, 404, 409, 412, 422, 429, "5xx"]
        },
    },
    "operations": [
        {
            # A robot's name may hold '/', sent unencoded too (the robot resource takes
            # the rest of the path): DELETE /robots/A/devices removes a robot named
            # 'A/devices', which the spec, one segment a parameter, cannot say.  The
            # write answers its If-Match first (412), not 404 for the missing robot.
            "include-name": [
                "POST /api/v1/robots/{robot}/devices",
                "POST /api/v1/robots/{robot}/rename",
                # The same for a robot's profiles and explain, and for a profile's name
                # (model/PatrolBot), which takes the path up to the route's suffix:
                # GET /profiles/A/params/b reads a profile named 'A/params/b'.
                "GET /api/v1/robots/{robot}/profiles",
                "PUT /api/v1/robots/{robot}/profiles",
                "GET /api/v1/robots/{robot}/explain",
                "GET /api/v1/robots/{robot}/urdf",
                "PUT /api/v1/profiles/{profile}/params/{name}",
                "DELETE /api/v1/profiles/{profile}/params/{name}",
                "PUT /api/v1/profiles/{profile}/settings/{module}/{alias}",
                "PATCH /api/v1/profiles/{profile}/settings/{module}/{alias}",
                "DELETE /api/v1/profiles/{profile}/settings/{module}/{alias}",
                "DELETE /api/v1/profiles/{profile}/settings/{module}/{alias}/keys/{key}",
            ],
            "checks": {"unsupported_method": {"enabled": False}},
        }
    ],
}


def _stop_portal() -> None:
    """Stop the event-loop thread schemathesis runs ASGI apps on (it would live until exit).

    A thread left running would make later tests see a threaded process, where
    rpdstore rightly refuses to fork its deriving child (``db/derived.py``).
    Private API of the pinned schemathesis 4.32.5.
    """
    from schemathesis.python import asgi as st_asgi

    st_asgi._shutdown()


# The spec is loaded at import (schemathesis makes one test per operation from
# it); it is the same whatever the store holds, so any app serves it.  Each
# test then calls the app over its own store.
_TMP = tempfile.TemporaryDirectory(prefix="rpdstore-schemathesis-")
spec = schemathesis.openapi.from_asgi(
    "/api/v1/openapi.json",
    asgi(open_store(Path(_TMP.name) / "spec.sqlite"), "testserver", 80, TOKEN),
    config=SchemathesisConfig.from_dict(CONFIG),
)
_stop_portal()  # loading the spec started it


@pytest.fixture(scope="module", autouse=True)
def _portal_stopped_after() -> Iterator[None]:
    yield
    _stop_portal()
    _TMP.cleanup()


@pytest.fixture
def app(store: Store) -> ASGIApp:
    """The app over the test's store (the device sample, on SQLite or PostgreSQL), as
    schemathesis calls it: as http://testserver."""
    return asgi(store, "testserver", 80, TOKEN)


@spec.parametrize()  # type: ignore[untyped-decorator]
@settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
def test_the_spec_holds(case: Any, app: ASGIApp) -> None:
    query = case.query
    if case.path == "/api/v1/changes" and isinstance(query, dict):
        # A long-poll waits as long as asked: fuzzing that only sleeps.
        wait = query.get("wait")
        if isinstance(wait, int | float | str) and not isinstance(wait, bool):
            try:
                long = float(wait) > 0.2  # a number, or its text (the coverage phase sends text)
            except ValueError:
                long = False
            if long:
                query["wait"] = 0.2
    case.call_and_validate(headers={"Authorization": f"Bearer {TOKEN}"}, app=app)
