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
  by the agent, which frees the rig for the next student, and says why under
  ``session:{sid}:closed`` for the replicas that could not hear it then.

A Redis restarted empty loses nothing for long: the agent registers its rig
again at every refresh (0.25 s), and a session whose keys vanished is closed
only when they stay gone for ``GONE_GRACE_S`` (its web server sets them again
at its next beat). Heartbeats and STOP come on the rig's ``urgent`` list, read
before the requests, and go down the pipe ahead of them.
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

import numpy as np
import redis
from redis.backoff import NoBackoff
from redis.retry import Retry

from ..rig.link import RigLink
from ..rig.replay import ReplayLink
from ..rig.worker import WorkerConfig
from . import wire

log = logging.getLogger("gantry.rig.agent")
GONE_GRACE_S = 1.0  # a session's web server or holder key missing this long (not one refresh after a restart)


class Agent:
    def __init__(self, rig_id: str, name: str, cfg: WorkerConfig, url: str, slot_s: float = 1200.0,
                 replay: tuple[np.ndarray, str, float] | None = None) -> None:
        """``replay``: a recording's rows, label and rate, played instead of a rig process (``replay.py``)."""
        self.id, self.name, self.cfg, self.slot_s = rig_id, name, cfg, slot_s
        # not retried inside a call: the next refresh is the retry, and a restarted Redis is seen at once
        self.r = redis.Redis.from_url(url, socket_timeout=2.0, socket_connect_timeout=1.0, health_check_interval=10,
                                      retry=Retry(NoBackoff(), 0))
        self.r.ping()
        self._out = wire.rig_key(rig_id, "out")
        self._in = wire.rig_key(rig_id, "in")
        self._urgent = wire.rig_key(rig_id, "urgent")
        self._missing: dict[str, float] = {}  # session → since when its web server or its hold is missing
        self._started = time.time()
        self._why: dict[str, str] = {}  # session → why this agent closed it (for the replicas that missed it)
        self._heard = 0.0  # the last time any web server said anything to this rig
        self._homes: dict[str, str] = {}  # session → the web server it was opened from
        self._ids = itertools.count(1)
        self.stopping = threading.Event()
        self._trouble = wire.Trouble(log, "the rig's own watches stop its motor while no web server is heard")
        self.r.delete(self._in, self._urgent)  # what a dead agent left unread is not for this rig process
        self.link: RigLink | ReplayLink = (ReplayLink(*replay, self._from_rig, rig=cfg.rig) if replay is not None else
                                           RigLink(cfg, self._from_rig, name=f"rig-{rig_id}", relay=True,
                                                   beat_while=self._served))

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
            why = self._why.get(sid, "the session was closed on its rig")
            with contextlib.suppress(redis.RedisError):
                wire.release_holder(self.r, self.id, sid)
                # the first word stands (the close's reply comes before the rig's own "closed" state)
                self.r.set(wire.session_key(sid) + ":closed", why, px=int(wire.TICKET_KEEP_S * 1000), nx=True)
        try:
            self.r.publish(self._out, wire.encode(msg))
        except redis.RedisError as exc:  # the web servers will see the rig offline; the rig keeps itself safe
            self._trouble.failed(exc)

    def describe(self) -> dict[str, Any]:
        replay = isinstance(self.link, ReplayLink)
        return {"id": self.id, "name": self.name, "kind": "replay" if replay else "twin" if self.cfg.kind == "sim"
                else "quanser", "backend": "replay" if replay else self.cfg.kind, "host": socket.gethostname(),
                "pid": os.getpid(), "worker_pid": self.link.pid if isinstance(self.link, ReplayLink) else
                self.link.process.pid, "ready": self.link.ready, "started": self._started,
                "slot_s": self.slot_s, "rig": dataclasses.asdict(self.cfg.rig)}

    def _refresh(self) -> None:
        """Every 0.25 s: alive, registered (again: a Redis restarted empty lists the rig at once), and the
        sessions that no web server holds any more closed."""
        while not self.stopping.is_set():
            try:
                pipe = self.r.pipeline(transaction=False)
                pipe.set(wire.rig_key(self.id, "alive"), "1", px=int(wire.ALIVE_TTL_S * 1000))
                pipe.hset(wire.rigs_key(), self.id, json.dumps(self.describe()))
                pipe.get(wire.rig_key(self.id, "holder"))
                homes = list(self._homes.items())
                for _, home in homes:
                    pipe.exists(wire.replica_key(home))
                _, _, holder, *served = pipe.execute()
                now = time.monotonic()
                for (sid, home), there in zip(homes, served, strict=True):
                    # its web server gone, or no longer holding the rig (it saw the rig offline, after this agent
                    # was frozen or cut off, and let the session go): the rig process must not keep it open
                    why = ("its web server %s is gone" if not there
                           else "its web server %s no longer holds the rig" if holder != sid.encode() else "")
                    if not why:
                        self._missing.pop(sid, None)
                        continue
                    if now - self._missing.setdefault(sid, now) < GONE_GRACE_S:
                        continue
                    log.warning("session %s: " + why + "; closing it", sid, home)
                    self._homes.pop(sid, None)
                    self._missing.pop(sid, None)
                    while len(self._why) > 100:
                        self._why.pop(next(iter(self._why)))
                    self._why[sid] = (why % home) + "; the rig stopped the motor and closed the session"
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
                    popped = self.r.blpop([self._urgent, self._in], timeout=0.25)  # the urgent list first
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
                self.link.post(msg, urgent=popped[0] == self._urgent.encode())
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


def serve_rig(rig_id: str, name: str, cfg: WorkerConfig, url: str, slot_s: float,
              replay: tuple[np.ndarray, str, float] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s agent %(levelname)s %(message)s")
    agent = Agent(rig_id, name, cfg, url, slot_s, replay)

    def stop(*_: Any) -> None:
        agent.stopping.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    agent.run()
