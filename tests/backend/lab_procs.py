"""The lab's processes for the broker's tests: a real redis-server of the tests' own, and ``gantry-lab``
web replicas and rig agents, each a real process with its output in a file."""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import redis

from tests.conftest import cli_env, free_port, warm

COMMAND = Path(sys.executable).parent / "gantry-lab"


def start_redis(where: Path) -> tuple[subprocess.Popen[bytes], str]:
    """A real redis-server of the test's own on a free loopback port, answering: the process and its URL."""
    exe = shutil.which("redis-server")
    assert exe, "redis-server is not installed (scripts/check installs Debian's redis-server)"
    port = free_port()
    proc = subprocess.Popen([exe, "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no",
                             "--dir", str(where)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"redis://127.0.0.1:{port}/0"
    until(lambda: _pings(url), 10, step_s=0.05)
    return proc, url


class Proc:
    """A ``gantry-lab`` process with its output in a file (read after it ends, or when a test needs it)."""

    def __init__(self, args: list[str], log: Path, **env: str) -> None:
        self.log = log
        self._out = log.open("w")
        self.p = subprocess.Popen([str(COMMAND), *args], stdout=self._out, stderr=subprocess.STDOUT, text=True,
                                  env=cli_env(**env))

    def output(self) -> str:
        self._out.flush()
        return self.log.read_text()

    def kill(self) -> None:
        self.p.kill()
        self.p.wait(10)

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()
        self._out.close()


def replica(url: str, where: Path, name: str, *args: str, **env: str) -> tuple[Proc, str]:
    p = Proc(["serve", "--port", "0", "--data-dir", str(where / name), "--broker", url, *args], where / f"{name}.log",
             **env)
    deadline = time.monotonic() + 60
    while not (m := re.search(r"http://127\.0\.0\.1:(\d+)/", p.output())):
        assert p.p.poll() is None and time.monotonic() < deadline, p.output()
        time.sleep(0.1)
    base = f"http://127.0.0.1:{m.group(1)}"
    warm(base)
    return p, base


def agent(url: str, where: Path, rig_id: str, backend: str = "sim", **env: str) -> Proc:
    """A rig agent, once its rig process is ready: a twin rig, or (``quanser-emulated``) the HIL double's board."""
    name = f"Twin rig {rig_id}" if backend == "sim" else f"Board {rig_id}"
    p = Proc(["rig", "--id", rig_id, "--name", name, "--backend", backend, "--broker", url],
             where / f"rig-{rig_id}.log", **env)
    r = redis.Redis.from_url(url)
    deadline = time.monotonic() + 60
    while not ((raw := r.hget("gantry:rigs", rig_id)) and json.loads(raw)["ready"]):
        assert p.p.poll() is None and time.monotonic() < deadline, p.output()
        time.sleep(0.1)
    return p


def until(what, timeout_s: float, step_s: float = 0.02):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not (got := what()):
        assert time.monotonic() < deadline, "not in time"
        time.sleep(step_s)
    return got


def _pings(url: str) -> bool:
    try:
        return bool(redis.Redis.from_url(url).ping())
    except redis.ConnectionError:
        return False


def running(pid: int) -> bool:
    """The process is there and not a zombie (a dead child whose parent has gone and not been reaped yet)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in "ZX"
    except OSError:
        return False
