"""``rpdstore serve``: RPD_Server over HTTP, the write API and the editor."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors
from rpdstore.cli._options import DbOption

if TYPE_CHECKING:
    from rpdstore.server._asgi import ASGIApp


def serve(
    ctx: typer.Context,
    host: Annotated[str, typer.Option(help="The address to bind (only this host by default).")] = (
        "127.0.0.1"
    ),
    port: Annotated[
        int, typer.Option(min=0, max=65535, help="The TCP port (0: any free port, printed).")
    ] = 8642,
    token_file: Annotated[
        Path | None,
        typer.Option(
            help="The write token's file (created 0600 if missing; default "
            "$RPDSTORE_TOKEN_FILE, else ~/.config/rpdstore/token).",
        ),
    ] = None,
    read_only: Annotated[
        bool, typer.Option("--read-only", help="Serve reads only: every write answers 403.")
    ] = False,
    max_body: Annotated[
        str,
        typer.Option(
            metavar="BYTES",
            help="The largest request body (bytes, or with KiB, MiB, GiB): more is refused "
            "with 413 as it arrives, before authentication.",
        ),
    ] = "1MiB",
    max_bulk_body: Annotated[
        str,
        typer.Option(
            metavar="BYTES",
            help="The largest body of a bulk edit (POST /api/v1/edits), instead of --max-body.",
        ),
    ] = "16MiB",
    max_waiters: Annotated[
        int,
        typer.Option(
            min=0,
            help="The /changes long-polls held at once (per worker); more are answered 503 "
            "with Retry-After.",
        ),
    ] = 10_000,
    workers: Annotated[
        int,
        typer.Option(
            min=1,
            max=64,
            help="Worker processes on the one socket (each watches the store for changes).",
        ),
    ] = 1,
    db: DbOption = None,
) -> None:
    """Serve the RPD_Server services over HTTP (/api/v1/...), the write API and the editor (/).

    Writes need the token: 'Authorization: Bearer TOKEN' for the API; the editor
    logs in once through the link printed at start.  Requests whose Host header
    is not the bound name are refused (DNS rebinding).

    Ctrl-C (SIGINT) or SIGTERM stops it: requests in flight finish (a /changes
    long-poll within its wait; a second Ctrl-C does not wait), it prints
    'rpdstore serve: stopped (SIGINT)' and exits 0, because stopping is how a
    server's run ends (exit 0 is what systemd takes for a clean stop; 130 or 143
    would read as a failure).  A port in use is one error line, exit 1.

    A body over --max-body (--max-bulk-body for a bulk edit) is refused with 413
    as it arrives, before authentication; more than 100 headers or 16 KiB of
    them with 431; a body still arriving 30 s after its headers with 408.

    A /changes long-poll waits in memory, woken by one watcher per process that
    notices every commit (any process's); --max-waiters bounds how many wait.

    Example: rpdstore serve --port 8642  (then: curl localhost:8642/api/v1/robots)
    """
    with cli_errors():  # Ctrl-C during the imports: one line, as for any command
        from rpdstore.server import asgi, listen, reserve_descriptors, run, stop_on_signals
        from rpdstore.server.auth import default_token_file, load_or_create_token, revoked_file
        from rpdstore.server.limits import Limits, parse_size

        limits = Limits(
            max_body=parse_size("--max-body", max_body),
            max_bulk_body=parse_size("--max-bulk-body", max_bulk_body),
        )
        with store_of(ctx) as store, stop_on_signals() as stop:
            store.robots()  # a missing or old store: one clear line before binding
            # Bound before anything is printed or the token file made: a port in
            # use is one line and nothing else, and uvicorn serves on this socket.
            with listen(host, port) as sock:
                port = sock.getsockname()[1]  # --port 0: the one bound
                token: str | None = None
                path = token_file or default_token_file()
                if not read_only:
                    token, created = load_or_create_token(path)
                shown = f"[{host}]" if ":" in host else host
                url = f"http://{shown}:{port}"
                reserve_descriptors(max_waiters)
                typer.echo(f"serving {store.display} on {url}/api/v1 (Ctrl-C stops)")
                if token is None:
                    typer.echo("read-only: writes are refused")
                else:
                    typer.echo(f"write token in {path}{' (new)' if created else ''}")
                    typer.echo(f"editor: {url}/login (paste the token; or {url}/login?token=...)")
                if workers > 1:
                    from rpdstore.server.workers import WorkerApp

                    typer.echo(f"{workers} worker processes")
                    app: ASGIApp = WorkerApp(
                        store.url, host, port, token, max_waiters, limits, revoked_file(path)
                    )
                else:
                    app = asgi(
                        store,
                        host,
                        port,
                        token,
                        limits=limits,
                        max_waiters=max_waiters,
                        revoked=revoked_file(path),
                    )
                run(app, sock, stop, workers=workers, connections=max_waiters)
    why = f" ({stop.received.name})" if stop.received is not None else ""
    typer.echo(f"rpdstore serve: stopped{why}")
