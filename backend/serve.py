"""Starting uvicorn the one way the CLI, the tests and the benchmarks all use.

The listening socket is made here so that every connection accepted from it
inherits ``TCP_NOTSENT_LOWAT``: the kernel then holds at most 16 KiB of unsent
stream data per client instead of megabytes (loopback autotunes the send
buffer to ~4 MB). A client that stops reading therefore backs up into
uvicorn's flow control (websockets-sansio, which has write flow control from
uvicorn 0.52.1), then into the hub's bounded queue, which drops its oldest
frames and tells the client: a stalled browser costs bounded memory and loses
old frames within seconds, as the sessions contract says.
"""

from __future__ import annotations

import socket

import uvicorn
from fastapi import FastAPI

NOTSENT_LOWAT_BYTES = 16 * 1024


def listening_socket(host: str, port: int) -> socket.socket:
    """A bound TCP socket for host:port (IPv4 or IPv6), with SO_REUSEADDR and TCP_NOTSENT_LOWAT."""
    family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if hasattr(socket, "TCP_NOTSENT_LOWAT"):  # Linux and macOS
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NOTSENT_LOWAT, NOTSENT_LOWAT_BYTES)
    sock.bind(addr)
    return sock


def make_server(app: FastAPI, host: str, port: int, log_level: str = "info") -> tuple[uvicorn.Server, socket.socket]:
    """A uvicorn server for app and its socket; run it with ``server.run(sockets=[sock])``."""
    sock = listening_socket(host, port)
    config = uvicorn.Config(app, host=host, port=sock.getsockname()[1], log_level=log_level, ws="websockets-sansio")
    return uvicorn.Server(config), sock
