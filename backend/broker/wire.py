"""What a rig and its web servers say to each other through Redis: the keys, and the messages as JSON.

Over the local pipe the messages are pickled; through a broker they are JSON,
never pickle: whoever can write to Redis could otherwise run code in the rig
agent. The two kinds of value JSON lacks are tagged: bytes (a chunk of
samples, float64 rows) as base64, and the model's parameters as their fields.

Keys, all under ``gantry:`` (a Redis database may hold several labs with
other prefixes):

- ``rigs``: a hash, rig id → the agent's description (JSON), the registry;
- ``rig:{id}:alive``: the agent is running (expires ``ALIVE_TTL_S`` after its
  last refresh: then the rig shows ``offline`` and its session ends);
- ``rig:{id}:in``: a list, everything for the rig (requests, commands),
  from any web server; the agent pops it;
- ``rig:{id}:urgent``: a list, what must never wait behind a request (the
  servers' and operators' heartbeats, STOP); the agent pops it first;
- ``rig:{id}:out``: a pub/sub channel, everything the rig says; every web
  server hears it (a reply names the server that asked);
- ``rig:{id}:holder``: the session that holds the rig (set only if absent:
  one operator per rig), kept alive by its web server;
- ``rig:{id}:commissioning``: a commissioning run holds the rig (said by its
  session's web server every half second, for 2 s);
- ``replica:{id}``: a web server is running (expires like a rig's);
- ``session:{sid}``: a session as any web server needs it to serve it
  (``session:{sid}:operated``: its operator showed up through another replica;
  ``session:{sid}:closed``: why its rig's agent closed it, for the replicas
  that did not hear it then, cut off from Redis);
- ``queue:{id}``: a list, the tickets waiting for the rig, first at the head;
  ``queue:{id}:turn`` the ticket that holds the rig (kept alive by its
  session's web server), ``queue:{id}:clerk`` the web server that calls the
  next student (a lease), ``queue:{id}:flag`` why the rig waits for the
  instructor, ``queue:{id}:readying`` a hand-over under way,
  ``queue:{id}:mine:{owner}`` a person's ticket;
- ``ticket:{tid}``: a ticket (JSON), kept while it waits or holds the rig, then ``TICKET_KEEP_S``.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import logging
from typing import Any

import numpy as np

from gantry_core import GantryParams

from ..rig.messages import urgent as urgent  # the rig's rule, said where the broker sorts its lists

PREFIX = "gantry:"
ALIVE_TTL_S = 1.5  # an agent refreshes every 0.25 s: a dead one shows offline within 1.75 s
REFRESH_S = 0.25
REPLICA_TTL_S = 3.0  # a web server's key; its sessions are closed by their rigs when it lapses
HOLD_TTL_S = 5.0
CLERK_TTL_S = 3.0  # the replica that calls the next student; another takes over this long after it dies
TICKET_KEEP_S = 7200.0


def rigs_key() -> str:
    return f"{PREFIX}rigs"


def rig_key(rig_id: str, what: str) -> str:
    return f"{PREFIX}rig:{rig_id}:{what}"


def replica_key(replica_id: str) -> str:
    return f"{PREFIX}replica:{replica_id}"


def session_key(sid: str) -> str:
    return f"{PREFIX}session:{sid}"


def queue_key(rig_id: str, what: str = "") -> str:
    return f"{PREFIX}queue:{rig_id}" + (f":{what}" if what else "")


def ticket_key(tid: str) -> str:
    return f"{PREFIX}ticket:{tid}"


# the holder key kept alive while it names this session, or set again if it lapsed (a Redis restarted empty),
# unless the session's agent closed it (its tombstone, KEYS[2]): {"held"} / {"closed", why} / {"taken", holder}
_KEEP = ("local why = redis.call('get', KEYS[2]) if why then return {'closed', why} end "
         "local h = redis.call('get', KEYS[1]) "
         "if not h then redis.call('set', KEYS[1], ARGV[1], 'px', ARGV[2]) return {'held'} end "
         "if h == ARGV[1] then redis.call('pexpire', KEYS[1], ARGV[2]) return {'held'} end return {'taken', h}")


def keep(r: Any, rig_id: str, sid: str, ttl_ms: int) -> Any:
    """The rig's hold kept for session ``sid`` (see ``_KEEP``; a pipeline's answer later, when ``r`` is one)."""
    return r.eval(_KEEP, 2, rig_key(rig_id, "holder"), session_key(sid) + ":closed", sid, ttl_ms)


# the holder key is deleted only if it still names this session (atomic: a new holder is never undone)
_RELEASE = "if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('del', KEYS[1]) end return 0"


def release_holder(r: Any, rig_id: str, sid: str) -> None:
    release(r, rig_key(rig_id, "holder"), sid)


def release(r: Any, key: str, value: str) -> bool:
    """Delete ``key`` if it still holds ``value`` (a lease or a claim is let go only by whoever holds it)."""
    return bool(r.eval(_RELEASE, 1, key, value))


class Trouble:
    """Redis not answering, said once when it starts and once when it ends, not at every retry."""

    def __init__(self, log: logging.Logger, consequence: str) -> None:
        self._log, self._consequence, self.why = log, consequence, ""

    def failed(self, exc: Exception) -> None:
        if not self.why:
            self._log.error("broker: Redis does not answer (%s): %s", exc, self._consequence)
        self.why = str(exc) or type(exc).__name__

    def ok(self) -> None:
        if self.why:
            self._log.warning("broker: Redis answers again")
            self.why = ""


def _default(o: Any) -> Any:
    if isinstance(o, bytes | bytearray | memoryview):
        return {"$b": base64.b64encode(bytes(o)).decode("ascii")}
    if isinstance(o, GantryParams):
        return {"$params": dataclasses.asdict(o)}
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} cannot go through the broker")


def _hook(d: dict[str, Any]) -> Any:
    if len(d) == 1:
        if "$b" in d:
            return base64.b64decode(d["$b"])
        if "$params" in d:
            return GantryParams(**d["$params"])
    return d


def encode(msg: dict[str, Any]) -> bytes:
    return json.dumps(msg, default=_default, separators=(",", ":")).encode()


def decode(raw: bytes | str) -> dict[str, Any]:
    out = json.loads(raw, object_hook=_hook)
    if not isinstance(out, dict):
        raise ValueError("a broker message is a JSON object")
    return out
