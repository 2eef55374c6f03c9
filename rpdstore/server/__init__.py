"""RPD_Server over HTTP: the run-time services, the write API and the editor (``rpdstore serve``).

One route per RPD_Server service, under ``/api/v1``; each takes ``?robot=NAME``
and answers for the selected robot without it, as RPD_Server did.  Every answer
carries an ``ETag``: ``"cN"`` for a named robot (its revision, the robot's write
ETag), ``"sN"`` for the selected robot (which moves with the selection too),
``"rN"`` for the store-wide routes; ``If-None-Match`` holding the current one
gets ``304 Not Modified``.  Every GET route answers HEAD; answers over 1 KB are
gzipped, their ETag weak.  ``GET /api/v1/changes?since=REV&wait=SECONDS
[&robot=NAME]`` returns as soon as the store (or that robot) moves past
``REV``, woken by one change feed per process (``changes.py``).

Handlers are ``async def`` and run the store's prepared queries inline: each is
tens of microseconds, less than a thread hop would cost.  The middleware is pure
ASGI: request limits (``limits.py``), the Host check (``hosts.py``), HEAD and
gzip (``transfer.py``), exact names (``names.py``).

Modules: ``app`` wires them; ``reads``, ``changes``, ``writes``, ``editor`` hold
the routes; ``caching`` the validators; ``answers`` and ``problems`` the answer
and error shapes; ``running`` and ``workers`` start and stop uvicorn.
"""

from rpdstore.server.app import asgi, create_app
from rpdstore.server.running import listen, reserve_descriptors, run, stop_on_signals

__all__ = ["asgi", "create_app", "listen", "reserve_descriptors", "run", "stop_on_signals"]
