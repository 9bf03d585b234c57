"""The studio's guard on loopback: which requests reach the app at all.

A server on 127.0.0.1 is still reachable from every web page the user's browser opens: a page can
send it simple cross-site POSTs (``text/plain``, no preflight), and a domain of its own that
resolves to 127.0.0.1 (DNS rebinding) reads its answers. The guard refuses, each with a one-line
JSON error:

* a ``Host`` header that is not one of the allowed names with the server's port (403): the
  loopback names, the address the server was bound to, and names added by ``--allow-host``;
* a POST whose ``Origin`` is not the page's own (403), or which a browser marks cross-site
  (``Sec-Fetch-Site``); scripts send no ``Origin`` and pass;
* a POST that is not ``Content-Type: application/json`` (415), which a cross-site page cannot send
  without a preflight the studio never answers.

Starlette's ``TrustedHostMiddleware`` checks host names only (not the port, which a rebinding page
controls too) and answers in plain text, hence this middleware.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import orjson

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")
"""Names a browser on this machine reaches a loopback server by."""


def host_name(host: str) -> str:
    """``host`` as it appears in a ``Host`` header: an IPv6 address in brackets, lower case."""
    host = host.strip().lower()
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def split_host(header: str) -> tuple[str, int | None]:
    """``Host`` header -> (name, port or None when it has none); a malformed port is -1."""
    header = header.strip().lower()
    if header.startswith("["):
        end = header.find("]")
        if end < 0:
            return header, -1
        name, rest = header[: end + 1], header[end + 1 :]
    else:
        name = header.partition(":")[0]
        rest = header[len(name) :]
    if not rest:
        return name, None
    port = rest[1:]
    return (name, int(port)) if rest[0] == ":" and port.isdigit() and len(port) <= 5 else (name, -1)


class LoopbackGuard:
    """ASGI middleware: the checks of this module's docstring in front of ``app``."""

    def __init__(self, app: Any, hosts: Iterable[str] = ()) -> None:
        self.app = app
        self.hosts = frozenset(host_name(h) for h in (*LOOPBACK_HOSTS, *hosts))

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "http":
            refusal = self.refusal(scope)
            if refusal is not None:
                status, message = refusal
                body = orjson.dumps({"error": message})
                headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
                await send({"type": "http.response.start", "status": status, "headers": headers})
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)

    def refusal(self, scope: dict[str, Any]) -> tuple[int, str] | None:
        """(status, message) when the request is refused, else None."""
        headers: dict[str, str] = {}
        for key, value in scope.get("headers", ()):
            headers.setdefault(key.decode("latin-1").lower(), value.decode("latin-1"))
        server = scope.get("server") or (None, None)
        host = headers.get("host", "")
        if not self.allowed_host(host, server[1]):
            shown = host[:80] or "(none)"
            return 403, (
                f"host {shown!r} is not this studio's address: open http://127.0.0.1:{server[1]}/, "
                "or start amorsyn serve with --allow-host NAME"
            )
        if scope.get("method") != "POST":
            return None
        origin = headers.get("origin")
        if origin is not None and origin.lower() != f"http://{host.lower()}":
            return 403, f"cross-site request from {origin[:80]!r} refused: the studio answers its own page only"
        if headers.get("sec-fetch-site", "same-origin") not in ("same-origin", "none"):
            return 403, "cross-site request refused: the studio answers its own page only"
        media = headers.get("content-type", "").split(";")[0].strip().lower()
        if media != "application/json":
            return 415, f"send the request body as Content-Type: application/json, not {media or 'none'!r}"
        return None

    def allowed_host(self, header: str, port: int | None) -> bool:
        name, given = split_host(header)
        if name not in self.hosts:
            return False
        return given == port or (given is None and port in (80, None))
