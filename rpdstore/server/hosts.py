"""Which ``Host`` the server answers to: a guard against DNS rebinding."""

from __future__ import annotations

from collections.abc import Iterable

from rpdstore.server._asgi import ASGIApp, Receive, Scope, Send


class HostCheck:
    """Refuse requests whose ``Host`` is not a name the server is bound as (DNS rebinding).

    Pure ASGI (no ``BaseHTTPMiddleware``): one header look-up per request.
    """

    def __init__(self, app: ASGIApp, hosts: Iterable[str]) -> None:
        self.app = app
        self.hosts = {h.lower().encode("latin-1") for h in hosts}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            host = next((v for k, v in scope["headers"] if k == b"host"), b"")
            if host.lower() not in self.hosts:
                body = b'{"error":"unexpected Host header (DNS rebinding is refused)"}'
                await send(
                    {
                        "type": "http.response.start",
                        "status": 421,
                        "headers": [
                            (b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode()),
                        ],
                    }
                )
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)


def allowed_hosts(host: str, port: int) -> list[str]:
    """The ``Host`` values a server bound to ``host``:``port`` answers to."""
    names = {host}
    if host in ("127.0.0.1", "localhost", "::1", "[::1]"):
        names |= {"127.0.0.1", "localhost", "[::1]"}
    out = []
    for n in names:
        if ":" in n and not n.startswith("["):
            n = f"[{n}]"  # an IPv6 literal, as browsers send it
        out.append(f"{n}:{port}")
        if port == 80:
            out.append(n)
    return out
