"""Web hardening as ASGI middleware: request body limit, Host and Origin checks, in-flight request shedding.

Pure ASGI (not BaseHTTPMiddleware) so that websockets pass through the same
checks and no body is buffered on the way.
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
import socket
from collections.abc import Awaitable, Callable, Iterable
from typing import Any
from urllib.parse import parse_qsl, urlsplit

from ..lab.limits import SOURCE

log = logging.getLogger("gantry.guard")
Scope = dict[str, Any]
ASGI = Callable[[Scope, Callable[[], Awaitable[dict[str, Any]]], Callable[[dict[str, Any]], Awaitable[None]]],
                Awaitable[None]]
STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
# an operator's way to the rig is never shed: STOP and liveness come first
OPERATOR_PATH = re.compile(r"^/api/sessions/[^/]+/(commands|heartbeat)$")
# design work goes to the worker pool: when it is full, refuse before the body is even read
POOL_PATHS = frozenset({"/api/simulate", "/api/simulate/batch", "/api/gains"})


def implied_hosts(host: str) -> set[str]:
    """The names a browser may use for this server: loopback always, and what --host implies."""
    names = {"127.0.0.1", "localhost", "::1", "[::1]"}
    if host in ("0.0.0.0", "::", ""):
        hostname = socket.gethostname()
        names |= {hostname, socket.getfqdn()}
        with contextlib.suppress(OSError):
            names |= {str(info[4][0]) for info in socket.getaddrinfo(hostname, None)}
    else:
        names.add(host)
    return names


DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}
# the page's own files only (it has no inline script); Plotly and the strips set inline styles; the stream is
# this server's own websocket. /docs and /redoc (FastAPI's pages) start their viewers from an inline script.
CSP = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
       "connect-src 'self'; font-src 'self' data:; object-src 'none'; base-uri 'self'; form-action 'self'; "
       "frame-ancestors 'none'")
DOCS_CSP = CSP.replace("script-src 'self'", "script-src 'self' 'unsafe-inline'") + "; worker-src 'self' blob:"
DOCS_PATHS = ("/docs", "/redoc")
SECURITY_HEADERS = [(b"x-frame-options", b"DENY"), (b"x-content-type-options", b"nosniff"),
                    (b"referrer-policy", b"same-origin")]


def _origin_of(scheme: str, value: str) -> tuple[str, str, int | None]:
    """(scheme, host, port) of an origin or of scheme + a Host header: the port made explicit."""
    parts = urlsplit(value if "//" in value else f"{scheme}://{value}")
    scheme = {"ws": "http", "wss": "https"}.get(parts.scheme.lower(), parts.scheme.lower())
    try:
        port = parts.port
    except ValueError:  # a port that is not a number: matches nothing
        return scheme, "?", -1
    return scheme, (parts.hostname or "").lower(), port if port is not None else DEFAULT_PORTS.get(scheme)


def _host_of(value: str) -> str:
    """The host of a Host header or an origin, without the port."""
    if "//" not in value:
        value = "//" + value
    return (urlsplit(value).hostname or "").lower()


async def _send_json(send: Callable[[dict[str, Any]], Awaitable[None]], status: int, detail: Any,
                     headers: Iterable[tuple[bytes, bytes]] = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            *headers]})
    await send({"type": "http.response.body", "body": body})


def _nul(scope: Scope) -> list[str] | None:
    """Where a request's path or query has a NUL character (FastAPI's ``loc``), if it has one."""
    if "\x00" in scope["path"]:
        return ["path"]
    query = scope.get("query_string", b"")
    if b"%00" in query or b"\x00" in query:
        for name, value in parse_qsl(query.decode("latin-1"), keep_blank_values=True):
            if "\x00" in name or "\x00" in value:
                return ["query", name.replace("\x00", "")]
    return None


class Guard:
    def __init__(self, app: ASGI, allowed_hosts: set[str], allowed_origins: set[str], max_body_bytes: int,
                 max_inflight: int) -> None:
        self.app = app
        self.hosts = {h.lower() for h in allowed_hosts}
        self.any_host = "*" in self.hosts
        self.origins = {o.rstrip("/").lower() for o in allowed_origins}
        self.max_body = max_body_bytes
        self.max_inflight = max_inflight
        self.inflight = 0
        self.shed = 0

    async def __call__(self, scope: Scope, receive: Callable[[], Awaitable[dict[str, Any]]],
                       send: Callable[[dict[str, Any]], Awaitable[None]]) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        client = scope.get("client")
        SOURCE.set(str(client[0]) if client else "")  # limits per source (backend/lab/limits.py) read it
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        host = _host_of(headers.get("host", ""))
        why = ""
        if not self.any_host and host not in self.hosts:
            why = (f"this server does not answer to the host name {host!r}; add it to GANTRY_ALLOWED_HOSTS "
                   "if it is really this server's")
        origin = headers.get("origin")
        if not why and origin is not None and (scope["type"] == "websocket" or scope.get("method") in STATE_CHANGING):
            # scheme, host and port: https://127.0.0.1:P is not the http server on P
            same = _origin_of("", origin) == _origin_of(scope.get("scheme", "http"), headers.get("host", ""))
            if not same and origin.rstrip("/").lower() not in self.origins:
                why = (f"requests from the page at {origin} are not allowed here (same origin only; "
                       "GANTRY_ALLOWED_ORIGINS lists others)")
        if why:
            if scope["type"] == "websocket":
                await receive()  # websocket.connect
                await send({"type": "websocket.close", "code": 4403, "reason": why[:120]})
                return None
            return await _send_json(send, 403, why)
        if scope["type"] == "websocket":
            return await self.app(scope, receive, send)
        nul = _nul(scope)
        if nul is not None:  # no store keeps one (PostgreSQL refuses it in text): a clear 422, never its 500
            return await _send_json(send, 422, [{"loc": nul, "type": "value_error",
                                                 "msg": "must not contain a NUL character (%00)"}])
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            return await _send_json(send, 413, f"the request body is over the limit of {self.max_body} bytes")
        operator = bool(OPERATOR_PATH.match(scope["path"]))
        pool = getattr(getattr(scope.get("app"), "state", None), "pool", None)
        if scope["path"] in POOL_PATHS and pool is not None and pool.full:
            pool.refused += 1
            return await _send_json(send, 503, "the design workers are busy: try again in a second",
                                    [(b"retry-after", b"1")])
        if not operator and self.inflight >= self.max_inflight:
            self.shed += 1
            return await _send_json(send, 503, "the server is busy: try again in a second", [(b"retry-after", b"1")])
        received, too_large, started = 0, False, False

        async def limited() -> dict[str, Any]:
            nonlocal received, too_large
            msg = await receive()
            if msg["type"] == "http.request":
                received += len(msg.get("body", b""))
                if received > self.max_body:  # a body without Content-Length (chunked) that grows too large
                    too_large = True
                    return {"type": "http.disconnect"}
            return msg

        csp = (DOCS_CSP if scope["path"].startswith(DOCS_PATHS) else CSP).encode()

        async def tracked(msg: dict[str, Any]) -> None:
            nonlocal started
            if too_large:
                return  # whatever the app makes of a cut-off body, the answer is 413
            if msg["type"] == "http.response.start":
                started = True
                msg = msg | {"headers": [*msg.get("headers", []), *SECURITY_HEADERS,
                                         (b"content-security-policy", csp)]}
            await send(msg)

        self.inflight += not operator
        try:
            await self.app(scope, limited, tracked)
        except Exception:
            if not too_large:
                raise
        finally:
            self.inflight -= not operator
        if too_large and not started:
            await _send_json(send, 413, f"the request body is over the limit of {self.max_body} bytes")
        return None


class ScrubTokens(logging.Filter):
    """No secret in a log line: ``token=...`` in a logged URL becomes ``token=***``."""

    PATTERN = re.compile(r"(token=)[^&\s\"']+", re.IGNORECASE)

    def filter(self, record: logging.LogRecord) -> bool:
        if record.args:
            record.args = tuple(self.PATTERN.sub(r"\1***", a) if isinstance(a, str) else a
                                for a in (record.args if isinstance(record.args, tuple) else (record.args,)))
        record.msg = self.PATTERN.sub(r"\1***", str(record.msg))
        return True
