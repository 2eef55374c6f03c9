"""``RemoteStore``: the store's services, history and edits over ``rpdstore serve``.

A module written against :class:`rpdstore.store.Store` runs unchanged against
a server: the same method names, arguments, return types and errors
(``NotFoundError`` for a 404, ``StaleError`` for a 412...), each one line.

    with RemoteStore("http://127.0.0.1:8642") as store:
        store.settings_for_module("HAD_GPS", "0")
        for revision in store.watch("Sancho"):   # a robot's module, refreshing
            ...

:class:`RemoteStore` is put together here from its parts by concern:
``transport`` (URLs, sending and retrying, the remembered GETs, errors by
status), ``cache`` (the answers remembered with their ``ETag``), ``reads``
(the services, devices, history), ``writes`` (edits with ``If-Match``) and
``watch`` (long-polls of ``/changes``).  Names are encoded by
``rpdstore.urlnames``, as the server decodes them.  No web framework is
imported: a robot's client needs httpx alone.
"""

from __future__ import annotations

from rpdstore.client.reads import ShownLines
from rpdstore.client.watch import WatchMethods
from rpdstore.client.writes import WriteMethods
from rpdstore.urlnames import quote_name

__all__ = ["RemoteStore", "ShownLines", "quote_name"]


class RemoteStore(WatchMethods, WriteMethods):
    """The store served at ``base_url``: its services, history and edits.

    ``http``: any ``httpx.Client`` (the tests pass FastAPI's TestClient; it is
    not closed here, and keeps its own timeout); ``token``: the server's write
    token; ``timeout``: seconds per request (a long-poll gets its wait on top,
    whatever the client); ``retries``: how often a GET
    is sent again after a connection error, waiting ``backoff`` seconds, then
    twice as long each time, at most ``max_backoff``; ``cache``: how many answers
    to remember (0: none); ``actor``: who the server records for the writes;
    ``sleep``: how to wait (a test passes one that records instead).
    """
