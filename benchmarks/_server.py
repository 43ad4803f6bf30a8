"""A real gantry-lab server in a subprocess, for the benchmarks (the CLI, as a user starts it)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

import httpx
import redis

CLK_TCK = os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def server(**settings: object) -> Iterator[tuple[str, int]]:
    """Yields (base URL, pid); settings go in as GANTRY_* environment variables."""
    port = free_port()
    with tempfile.TemporaryDirectory() as data:
        env = dict(os.environ, **{f"GANTRY_{k.upper()}": str(v) for k, v in settings.items()})
        cmd = [sys.executable, "-m", "backend.cli", "serve", "--port", str(port), "--data-dir", data]
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                cwd=Path(__file__).resolve().parents[1])
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    if httpx.get(base + "/api/health", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the server did not start")
                time.sleep(0.1)
            yield base, proc.pid
        finally:
            proc.terminate()
            proc.wait(timeout=20)


def children(pid: int) -> list[int]:
    """Child processes of pid (the rig process and the design workers of a server), Linux /proc."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with suppress(OSError):
            out += [int(c) for c in (task / "children").read_text().split()]
    return out


def cpu_seconds(pid: int, with_children: bool = True) -> float:
    """User + system CPU time of a process (and, by default, its child processes) so far, s (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    own = (int(fields[11]) + int(fields[12])) / CLK_TCK
    return own + (sum(cpu_seconds(c) for c in children(pid)) if with_children else 0.0)


def redis_server(where: Path) -> tuple[str, subprocess.Popen[bytes]]:
    """A real redis-server on a free port (nothing saved, its files in ``where``), answering: (URL, process)."""
    exe = shutil.which("redis-server")
    assert exe, "redis-server is not installed (scripts/check installs it)"
    port = free_port()
    proc = subprocess.Popen([exe, "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no",
                             "--dir", str(where)], stdout=subprocess.DEVNULL)
    url = f"redis://127.0.0.1:{port}/0"
    r = redis.Redis.from_url(url)
    while True:
        try:
            r.ping()
            return url, proc
        except redis.ConnectionError:
            time.sleep(0.05)


def stop_all(procs: list[subprocess.Popen[bytes]]) -> None:
    """Every process a benchmark started, the last first: terminated, then killed if it has not gone in 20 s."""
    for p in reversed(procs):
        p.terminate()
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
