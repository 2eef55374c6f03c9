"""``rpdstore serve``: RPD_Server over HTTP."""

from __future__ import annotations

from typing import Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors


def serve(
    ctx: typer.Context,
    host: Annotated[str, typer.Option(help="The address to bind (only this host by default).")] = (
        "127.0.0.1"
    ),
    port: Annotated[int, typer.Option(help="The TCP port.")] = 8642,
) -> None:
    """Serve the RPD_Server services over HTTP (/api/v1/...; spec at /api/v1/openapi.json).

    Requests whose Host header is not the bound name are refused (DNS rebinding).

    Example: rpdstore serve --port 8642  (then: curl localhost:8642/api/v1/robots)
    """
    import uvicorn

    from rpdstore.server import asgi

    with cli_errors(), store_of(ctx) as store:
        store.robots()  # a missing or old store: one clear line before binding
        typer.echo(f"serving {store.display} on http://{host}:{port}/api/v1 (Ctrl-C stops)")
        uvicorn.run(asgi(store, host, port), host=host, port=port, log_level="warning")
