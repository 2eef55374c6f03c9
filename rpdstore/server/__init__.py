"""RPD_Server over HTTP: the run-time services as a read API (``rpdstore serve``).

One route per RPD_Server service, under ``/api/v1``; each takes ``?robot=NAME``
and answers for the selected robot without it, as RPD_Server did.  Every answer
carries an ``ETag`` made of the store's revision (its newest changeset), and a
request whose ``If-None-Match`` names the current one gets ``304 Not
Modified``.  ``GET /api/v1/changes?since=REV&wait=SECONDS`` returns as soon as
the store moves past ``REV`` (or after ``wait``): robots refresh their settings
without polling hard.

Handlers are ``async def`` and run the store's prepared queries inline: each is
tens of microseconds, less than a thread hop would cost.  The one middleware is
pure ASGI (:class:`HostCheck`).
"""

from rpdstore.server.app import asgi, create_app
from rpdstore.server.running import listen, run, stop_on_signals

__all__ = ["asgi", "create_app", "listen", "run", "stop_on_signals"]
