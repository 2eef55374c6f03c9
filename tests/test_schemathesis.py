"""Schemathesis over the served OpenAPI spec: no server error, no undocumented status.

Every operation of ``/api/v1/openapi.json`` is fuzzed against the real app on a
SQLite store (the bundled device sample), with the write token, so the write
routes run too.  The seed is fixed (``derandomize``), so a failure reproduces.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from importlib.resources import files
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402
from schemathesis.specs.openapi.checks import status_code_conformance  # noqa: E402

from rpdstore.server import asgi  # noqa: E402
from rpdstore.store import Store, open_store  # noqa: E402

SAMPLE = Path(str(files("rpdstore.data").joinpath("devices.db")))
TOKEN = "s" * 43
#: Examples per operation: enough to hit every documented status, in about a minute.
EXAMPLES = 100


# The app is built at import: schemathesis makes one test per operation from it.
# The store lives in a temporary folder removed when the run ends.
_TMP = tempfile.TemporaryDirectory(prefix="rpdstore-schemathesis-")
_STORE: Store = open_store(Path(_TMP.name) / "fuzz.sqlite")
_STORE.import_file(SAMPLE)
# schemathesis calls the app as http://testserver
schema = schemathesis.openapi.from_asgi(
    "/api/v1/openapi.json", asgi(_STORE, "testserver", 80, TOKEN)
)


def _stop_portal() -> None:
    """Stop the event-loop thread schemathesis runs ASGI apps on (it would live until exit).

    A thread left running would make later tests see a threaded process, where
    rpdstore rightly refuses to fork its deriving child (``db/derived.py``).
    Private API of the pinned schemathesis 4.32.5.
    """
    from schemathesis.python import asgi as st_asgi

    st_asgi._shutdown()


_stop_portal()  # loading the spec started it


@pytest.fixture(scope="module", autouse=True)
def _portal_stopped_after() -> Iterator[None]:
    yield
    _stop_portal()


@schema.parametrize()  # type: ignore[untyped-decorator]
@settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
def test_the_spec_holds(case: object) -> None:
    query = case.query  # type: ignore[attr-defined]
    if case.path == "/api/v1/changes" and isinstance(query, dict):  # type: ignore[attr-defined]
        # A long-poll waits as long as asked: fuzzing that only sleeps.
        wait = query.get("wait")
        if isinstance(wait, int | float) and not isinstance(wait, bool) and wait > 0.2:
            query["wait"] = 0.2
    case.call_and_validate(  # type: ignore[attr-defined]
        headers={"Authorization": f"Bearer {TOKEN}"},
        checks=[not_a_server_error, status_code_conformance],
    )
