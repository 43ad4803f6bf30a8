"""``gantry-lab rig``: a rig process next to its board, reached by the web servers through Redis.

The agent is a relay, no more: the rig process (``worker.main``, the same as
on one machine) runs in a child of its own behind a ``RigLink``, so the
real-time loop shares its interpreter with nothing that talks to the network.
The agent pops what the web servers push for the rig, passes it down the
pipe, and publishes everything the rig says.

Safety does not depend on the agent or the network:

- an operator's signs reach the rig only from a live web server: when that
  server dies, the rig's operator watch stops the motor (0.5 s);
- the agent beats for its web servers only while it hears one of them: when
  every one is silent for ``server_timeout_s``, the rig's server watch stops
  every driven motor;
- when the agent dies, the pipe closes: the rig stops its motors, closes its
  plants and exits (on a board, the board's own watchdog stops the amplifier);
- a session whose web server has gone (its ``replica`` key lapsed) is closed
  by the agent, which frees the rig for the next student.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import logging
import os
import signal
import socket
import threading
import time
from typing import Any

import redis

from . import wire
from .link import RigLink
from .worker import WorkerConfig

log = logging.getLogger("gantry.rig.agent")


class Agent:
    def __init__(self, rig_id: str, name: str, cfg: WorkerConfig, url: str, slot_s: float = 1200.0) -> None:
        self.id, self.name, self.cfg, self.slot_s = rig_id, name, cfg, slot_s
        self.r = redis.Redis.from_url(url, socket_timeout=5.0, health_check_interval=10)
        self.r.ping()
        self._out = wire.rig_key(rig_id, "out")
        self._in = wire.rig_key(rig_id, "in")
        self._heard = 0.0  # the last time any web server said anything to this rig
        self._homes: dict[str, str] = {}  # session → the web server it was opened from
        self._ids = itertools.count(1)
        self.stopping = threading.Event()
        self._trouble = wire.Trouble(log, "the rig's own watches stop its motor while no web server is heard")
        self.r.delete(self._in)  # what a dead agent left unread is not for this rig process
        self.link = RigLink(cfg, self._from_rig, name=f"rig-{rig_id}", relay=True, beat_while=self._served)

    def _served(self) -> bool:
        return time.monotonic() - self._heard < self.cfg.server_timeout_s

    def _from_rig(self, msg: dict[str, Any]) -> None:
        if msg.get("type") == "rig_lost":
            log.error("the rig process ended: the agent ends too")
            self.stopping.set()
        state = msg.get("session") if isinstance(msg.get("session"), dict) else msg if msg.get("type") == "state" else None
        if state is not None and state.get("state") == "closed":  # the rig is free for the next session
            sid = str(state.get("id", msg.get("sid", "")))
            self._homes.pop(sid, None)
            with contextlib.suppress(redis.RedisError):
                wire.release_holder(self.r, self.id, sid)
        try:
            self.r.publish(self._out, wire.encode(msg))
        except redis.RedisError as exc:  # the web servers will see the rig offline; the rig keeps itself safe
            self._trouble.failed(exc)

    def describe(self) -> dict[str, Any]:
        return {"id": self.id, "name": self.name, "kind": "twin" if self.cfg.kind == "sim" else "quanser",
                "backend": self.cfg.kind, "host": socket.gethostname(), "pid": os.getpid(),
                "worker_pid": self.link.process.pid, "ready": self.link.ready, "started": time.time(),
                "slot_s": self.slot_s, "rig": dataclasses.asdict(self.cfg.rig)}

    def _refresh(self) -> None:
        """Every 0.25 s: alive, registered, and the sessions that no web server holds any more closed."""
        described = described_ready = False
        while not self.stopping.is_set():
            try:
                self.r.set(wire.rig_key(self.id, "alive"), "1", px=int(wire.ALIVE_TTL_S * 1000))
                if not described or (self.link.ready and not described_ready):
                    self.r.hset(wire.rigs_key(), self.id, json.dumps(self.describe()))
                    described, described_ready = True, self.link.ready
                holder = self.r.get(wire.rig_key(self.id, "holder")) if self._homes else None
                for sid, home in list(self._homes.items()):
                    # its web server gone, or no longer holding the rig (it saw the rig offline, after this agent
                    # was frozen or cut off, and let the session go): the rig process must not keep it open
                    why = ("its web server %s is gone" if not self.r.exists(wire.replica_key(home))
                           else "its web server %s no longer holds the rig" if holder != sid.encode() else "")
                    if why:
                        log.warning("session %s: " + why + "; closing it", sid, home)
                        self._homes.pop(sid, None)
                        self.link.post({"op": "close", "sid": sid, "re": f"agent-{self.id}:{next(self._ids)}"})
                self._trouble.ok()
            except redis.RedisError as exc:
                self._trouble.failed(exc)
            if not self.link.alive:
                self.stopping.set()
            self.stopping.wait(wire.REFRESH_S)

    def run(self) -> None:
        threading.Thread(target=self._refresh, name="gantry-agent-refresh", daemon=True).start()
        log.info("rig %s (%s) on the broker; waiting for its web servers", self.id, self.cfg.kind)
        try:
            while not self.stopping.is_set():
                try:
                    popped = self.r.blpop([self._in], timeout=0.25)
                except redis.RedisError as exc:
                    self._trouble.failed(exc)
                    time.sleep(0.25)
                    continue
                if popped is None:
                    continue
                self._heard = time.monotonic()
                try:
                    msg = wire.decode(popped[1])
                except ValueError:
                    log.warning("a message for the rig that is not one: dropped")
                    continue
                op = msg.get("op")
                if op == "hb" or op == "shutdown":  # a web server never shuts a remote rig down
                    continue
                if op == "open" and "home" in msg:
                    self._homes[str(msg["sid"])] = str(msg["home"])
                self.link.post(msg)
        finally:
            self.close()

    def close(self) -> None:
        self.stopping.set()
        self.link.close()  # motors off, plants closed, the rig process gone
        try:
            self.r.hdel(wire.rigs_key(), self.id)
            self.r.delete(wire.rig_key(self.id, "alive"), wire.rig_key(self.id, "holder"))
        except redis.RedisError:
            pass


def serve_rig(rig_id: str, name: str, cfg: WorkerConfig, url: str, slot_s: float) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s agent %(levelname)s %(message)s")
    agent = Agent(rig_id, name, cfg, url, slot_s)

    def stop(*_: Any) -> None:
        agent.stopping.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    agent.run()
