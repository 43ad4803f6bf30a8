"""The lab's processes for the broker's tests: a real redis-server of the tests' own, and ``gantry-lab``
web replicas and rig agents, each a real process with its output in a file."""

from __future__ import annotations

import contextlib
import json
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import redis

from backend.clock import JumpClock
from tests.conftest import INSTRUCTOR, cli_env, free_port, new_database, running_server, warm

COMMAND = Path(sys.executable).parent / "gantry-lab"


def start_redis(where: Path, port: int | None = None) -> tuple[subprocess.Popen[bytes], str]:
    """A real redis-server of the test's own on a free loopback port (or ``port``: a restart), answering, with
    no snapshot (restarted, it is empty): the process and its URL."""
    exe = shutil.which("redis-server")
    assert exe, "redis-server is not installed (scripts/check installs Debian's redis-server)"
    port = port or free_port()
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
    """A web replica on the broker, once it is warm: its process and its URL."""
    return replica_ready(start_replica(url, where, name, *args, **env))


def start_replica(url: str, where: Path, name: str, *args: str, **env: str) -> Proc:
    """A web replica starting (``replica_ready`` waits for it): several start side by side, on both cores."""
    return Proc(["serve", "--port", "0", "--data-dir", str(where / name), "--broker", url, *args],
                where / f"{name}.log", **env)


def replica_ready(p: Proc) -> tuple[Proc, str]:
    deadline = time.monotonic() + 60
    while not (m := re.search(r"http://127\.0\.0\.1:(\d+)/", p.output())):
        assert p.p.poll() is None and time.monotonic() < deadline, p.output()
        time.sleep(0.1)
    base = f"http://127.0.0.1:{m.group(1)}"
    warm(base)
    return p, base


def agent(url: str, where: Path, rig_id: str, backend: str = "sim", **env: str) -> Proc:
    """A rig agent, once its rig process is ready: a twin rig, or (``quanser-emulated``) the HIL double's board."""
    return agent_ready(start_agent(url, where, rig_id, backend, **env), url, rig_id)


def start_agent(url: str, where: Path, rig_id: str, backend: str = "sim", **env: str) -> Proc:
    """A rig agent starting (``agent_ready`` waits for its rig process)."""
    name = f"Twin rig {rig_id}" if backend == "sim" else f"Board {rig_id}"
    return Proc(["rig", "--id", rig_id, "--name", name, "--backend", backend, "--broker", url],
                where / f"rig-{rig_id}.log", **env)


def agent_ready(p: Proc, url: str, rig_id: str) -> Proc:
    r = redis.Redis.from_url(url)
    deadline = time.monotonic() + 60
    while not ((raw := r.hget("gantry:rigs", rig_id)) and json.loads(raw)["ready"]):
        assert p.p.poll() is None and time.monotonic() < deadline, p.output()
        time.sleep(0.1)
    return p


@contextlib.contextmanager
def queue_lab(broker: str, postgres: str, where: Path, slot_s: float, call_s: float) -> Iterator[dict[str, object]]:
    """Replicas A and B on one new PostgreSQL database and the broker, the twin rig agent q1 with its slot, and a
    class made on A: the replicas' URLs, the class code, the lab's clock and where it all is.

    The agent is a real ``gantry-lab rig`` process. The replicas are real servers (uvicorn, the app as
    ``gantry-lab serve --broker`` makes it) in the test's process, sharing one ``JumpClock``: the queue's
    slot ends and calls are wall-clock seconds both replicas read, so a jump of the clock moves them on
    alike, and a test jumps past a call or a slot instead of waiting for it. (test_broker.py and
    test_broker_faults.py have replicas as processes of their own, killed, frozen and cut off.)"""
    db = new_database(postgres)
    clock = JumpClock()
    q1 = start_agent(broker, where, "q1", GANTRY_SLOT_S=str(slot_s))  # its interpreter starts beside the replicas
    try:
        with contextlib.ExitStack() as stack:
            bases = {name: stack.enter_context(running_server(
                where / name, clock, broker=broker, database=db, replica_id=name, turn_timeout_s=call_s,
                turn_grace_s=3600.0))  # the holders here speak HTTP, no page open: not what ends their turns
                for name in ("A", "B")}
            agent_ready(q1, broker, "q1")
            for base in bases.values():
                warm(base)
            code = httpx.post(bases["A"] + "/api/classes", headers=INSTRUCTOR).json()["code"]
            yield {**bases, "code": code, "broker": broker, "where": where, "db": db, "clock": clock}
    finally:
        q1.stop()


def join(base: str, code: str, name: str) -> dict[str, str]:
    """A student joins the class: the header of their token."""
    r = httpx.post(base + "/api/auth/join", json={"code": code, "name": name})
    assert r.status_code in (200, 201), r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}


def listed(base: str, rig_id: str = "q1") -> dict[str, object]:
    """The rig as the lab's list of rigs shows it."""
    return next(r for r in httpx.get(base + "/api/rigs", timeout=5).json() if r["id"] == rig_id)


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


class Relay:
    """A TCP relay to Redis that can be cut like a network (run in a process of its own: ``Cut``): after
    ``cut()`` nothing crosses it (what is sent is lost, new connections connect and then hear nothing);
    ``heal()`` drops the connections that lost bytes (as TCP would, in time) and relays new ones again."""

    def __init__(self, url: str) -> None:
        m = re.match(r"redis://([^:/]+):(\d+)(/.*)?", url)
        assert m, url
        self._to = (m.group(1), int(m.group(2)))
        self._server = socket.create_server(("127.0.0.1", 0))
        self.url = f"redis://127.0.0.1:{self._server.getsockname()[1]}{m.group(3) or ''}"
        self._lock = threading.Lock()
        self._open: list[socket.socket] = []
        self.is_cut = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            with self._lock:
                self._open.append(client)
                if self.is_cut:
                    continue  # connected, and then nothing
            try:
                upstream = socket.create_connection(self._to, timeout=2)
            except OSError:
                client.close()
                continue
            upstream.settimeout(None)
            with self._lock:
                self._open.append(upstream)
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, a: socket.socket, b: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := a.recv(65536):
                if not self.is_cut:  # cut: lost on the way
                    b.sendall(data)
        for s in (a, b):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        self.is_cut = True

    def heal(self) -> None:
        with self._lock:
            for s in self._open:
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
            self._open = []
            self.is_cut = False

    def close(self) -> None:
        self.heal()
        self._server.close()


class Cut:
    """A ``Relay`` in a process of its own (a relay sharing the test's interpreter would wait for its GIL):
    ``url`` to connect to, ``cut()`` and ``heal()`` (SIGUSR1, SIGUSR2)."""

    def __init__(self, url: str) -> None:
        code = ("import signal, sys; from tests.backend.lab_procs import Relay; r = Relay(sys.argv[1]); "
                "signal.signal(signal.SIGUSR1, lambda *_: r.cut()); signal.signal(signal.SIGUSR2, lambda *_: r.heal()); "
                "print(r.url, flush=True)\nwhile True: signal.pause()")
        self.p = subprocess.Popen([sys.executable, "-c", code, url], stdout=subprocess.PIPE, text=True, env=cli_env())
        assert self.p.stdout is not None
        self.url = self.p.stdout.readline().strip()
        assert self.url.startswith("redis://"), self.url

    def cut(self) -> None:
        self.p.send_signal(signal.SIGUSR1)

    def heal(self) -> None:
        self.p.send_signal(signal.SIGUSR2)

    def close(self) -> None:
        self.p.kill()
        self.p.wait(10)
        if self.p.stdout is not None:
            self.p.stdout.close()


class Postgres:
    """A real PostgreSQL server of the test's own that can be stopped (``pg_ctl stop -m fast``) and started
    again on the same port and data; ``url`` is its ``gantry`` database's."""

    def __init__(self) -> None:
        import glob
        import os
        import tempfile

        bins = sorted(glob.glob("/usr/lib/postgresql/*/bin/postgres"))
        assert bins, "PostgreSQL is not installed (scripts/check installs Debian's)"
        self._bin = Path(bins[-1]).parent
        self.where = Path(tempfile.mkdtemp(prefix="gantry-tests-pgctl-"))
        self._as: list[str] = []
        if os.geteuid() == 0:  # it refuses to run as root: as the postgres user the Debian package made
            shutil.chown(self.where, "postgres")
            self._as = ["runuser", "-u", "postgres", "--"]
        subprocess.run([*self._as, str(self._bin / "initdb"), "-D", str(self.where / "data"), "-A", "trust", "-U",
                        "gantry", "--no-sync"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.port = free_port()
        self.p: subprocess.Popen[bytes] | None = None
        self.start()
        import psycopg

        with psycopg.connect(f"postgresql://gantry@127.0.0.1:{self.port}/postgres", autocommit=True) as con:
            con.execute("CREATE DATABASE gantry")
        self.url = f"postgresql://gantry@127.0.0.1:{self.port}/gantry"

    def start(self) -> None:
        import psycopg

        self.p = subprocess.Popen([*self._as, str(self._bin / "postgres"), "-D", str(self.where / "data"), "-p",
                                   str(self.port), "-k", str(self.where), "-c", "listen_addresses=127.0.0.1",
                                   "-c", "fsync=off", "-c", "synchronous_commit=off", "-c", "max_connections=100"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while True:
            try:
                psycopg.connect(f"postgresql://gantry@127.0.0.1:{self.port}/postgres").close()
                return
            except psycopg.OperationalError:
                assert self.p.poll() is None and time.monotonic() < deadline, "PostgreSQL did not start"
                time.sleep(0.1)

    def stop(self) -> None:
        """As ``pg_ctl stop -m fast``: every session ended, the server down."""
        assert self.p is not None
        subprocess.run([*self._as, str(self._bin / "pg_ctl"), "stop", "-m", "fast", "-D", str(self.where / "data")],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=30)
        self.p.wait(30)

    def close(self) -> None:
        if self.p is not None and self.p.poll() is None:
            self.stop()
        shutil.rmtree(self.where, ignore_errors=True)
