"""The global options (``--db``, ``--wait``) and the store each command opens from them."""

from __future__ import annotations

from dataclasses import dataclass

import typer

from rpdstore.store import Store, open_store


@dataclass
class Options:
    db: str | None = None
    wait: float = 5.0


def store_of(ctx: typer.Context) -> Store:
    """The store named by ``--db`` / ``$RPDSTORE_DB`` / ``./rpdstore.sqlite``."""
    root = ctx.find_root()
    opts = root.obj if isinstance(root.obj, Options) else Options()
    return open_store(opts.db, wait=opts.wait)
