"""Starting uvicorn the one way the CLI, the tests and the benchmarks all use.

The listening socket is made here so that every connection accepted from it
inherits ``TCP_NOTSENT_LOWAT``: the kernel then holds at most 16 KiB of unsent
stream data per client instead of megabytes (loopback autotunes the send
buffer to ~4 MB). A client that stops reading therefore backs up into
uvicorn's flow control (websockets-sansio, which has write flow control from
uvicorn 0.52.1), then into the hub's bounded queue, which drops its oldest
frames and tells the client: a stalled browser costs bounded memory and loses
old frames within seconds, as the sessions contract says.

The websocket protocol is uvicorn's websockets-sansio with one addition
(``FramedWebSocket``): a stream's frame is encoded once for every watcher
(``lab/hub.py``) and written as the same bytes to each client's socket, with no
per-client task, ASGI message or framing; the writer is offered to the app in
the scope's ``extensions`` (``gantry.frames``). permessage-deflate is off, so
every client's frames are the same bytes (a lab's floats gain little from it,
and compressing for each client was the relay's largest cost per client).

The HTTP protocol is uvicorn's own (httptools) with two guards uvicorn does not
have: a client must finish its request headers within ``header_timeout_s``
(slowloris), and connections beyond ``max_connections`` are closed at once, so
the file descriptors an operator's STOP needs are never all taken.
"""

from __future__ import annotations

import asyncio
import logging
import socket
from typing import Any

import uvicorn
from fastapi import FastAPI
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.http11 import Request

from .guard import ScrubTokens

NOTSENT_LOWAT_BYTES = 16 * 1024
log = logging.getLogger("gantry.serve")


class GuardedHttp(HttpToolsProtocol):
    header_timeout_s = 10.0
    max_connections = 1000

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._header_timer: asyncio.TimerHandle | None = None
        if len(self.connections) > self.max_connections:
            log.warning("connection refused: %d open (limit %d)", len(self.connections), self.max_connections)
            transport.close()
            return
        self._arm()

    def _arm(self) -> None:
        self._header_timer = self.loop.call_later(self.header_timeout_s, self._headers_too_slow)

    def _headers_too_slow(self) -> None:
        self._header_timer = None
        if not self.transport.is_closing():
            self.transport.close()

    def on_headers_complete(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None
        super().on_headers_complete()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing() and self._header_timer is None:
            self._arm()  # the next request on a kept-alive connection gets the same deadline

    def connection_lost(self, exc: Exception | None) -> None:
        if getattr(self, "_header_timer", None) is not None:
            self._header_timer.cancel()  # type: ignore[union-attr]
        super().connection_lost(exc)


class FramedWebSocket(WebSocketsSansIOProtocol):
    """uvicorn's websockets-sansio protocol that also takes whole frames encoded once for many clients."""

    def handle_connect(self, event: Request) -> None:
        super().handle_connect(event)
        scope: Any = getattr(self, "scope", None)
        if scope is not None:  # (the app's task has not started yet: it sees the writer from its first step)
            scope["extensions"]["gantry.frames"] = self

    def write_frame(self, frame: bytes) -> bool:
        """A whole websocket frame, as is, after everything sent so far; False once the connection is closing."""
        if self.disconnected or self.close_sent or not self.handshake_complete or self.transport.is_closing():
            return False
        self.transport.write(frame)
        return True

    def unsent_bytes(self) -> int:
        """What this client has not taken yet, in this process (the kernel holds at most NOTSENT_LOWAT more)."""
        return int(self.transport.get_write_buffer_size())


class Server(uvicorn.Server):
    """uvicorn's, telling the app the moment it is asked to stop (Ctrl+C, SIGTERM): uvicorn waits for every
    request in hand before the app's shutdown, and a request waiting for a rig process or a design worker that
    is still warming up (seconds; tens on a cold cache) would hold the exit up that long. ``app.state.stopping``
    (set by the lifespan) answers them 503 at once."""

    def handle_exit(self, sig: int, frame: Any) -> None:
        super().handle_exit(sig, frame)
        stopping = getattr(getattr(self.config.app, "state", None), "stopping", None)
        if stopping is not None:
            stopping()


def raise_fd_limit() -> None:
    """Let the server hold as many sockets as the OS allows this user (POSIX only)."""
    try:
        import resource
    except ImportError:  # Windows
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < hard:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))


def listening_socket(host: str, port: int) -> socket.socket:
    """A bound TCP socket for host:port (IPv4 or IPv6), with SO_REUSEADDR and TCP_NOTSENT_LOWAT."""
    family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if hasattr(socket, "TCP_NOTSENT_LOWAT"):  # Linux and macOS
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NOTSENT_LOWAT, NOTSENT_LOWAT_BYTES)
    sock.bind(addr)
    return sock


def make_server(app: FastAPI, host: str, port: int, log_level: str = "info") -> tuple[Server, socket.socket]:
    """A uvicorn server for app and its socket; run it with ``server.run(sockets=[sock])``."""
    settings: Any = getattr(app.state, "settings", None)
    raise_fd_limit()
    sock = listening_socket(host, port)
    http = type("GuardedHttp", (GuardedHttp,), {
        "header_timeout_s": getattr(settings, "header_timeout_s", GuardedHttp.header_timeout_s),
        "max_connections": getattr(settings, "max_connections", GuardedHttp.max_connections),
    })
    config = uvicorn.Config(app, host=host, port=sock.getsockname()[1], log_level=log_level, ws=FramedWebSocket,
                            ws_per_message_deflate=False, http=http, timeout_keep_alive=5)
    logging.getLogger("uvicorn.access").addFilter(ScrubTokens())
    return Server(config), sock
