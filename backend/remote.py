"""A web server's side of the broker: the rigs on other machines, and the sessions other replicas opened.

``Broker`` holds one Redis connection pool, one pub/sub reader thread that
hears every rig (``gantry:rig:*:out``), and one thread that every 0.1 s keeps
this replica alive, beats for the rigs it has sessions on, keeps its rigs held,
and reads which rigs are alive. ``RemoteLink`` is a ``RigLink`` for a rig the
broker reaches: the same ``post``/``request`` and the same messages, so a
``Session`` cannot tell them apart.

Redis calls here are short (loopback or the lab's network: well under a
millisecond each) and few, so the event loop makes them in place; the heavy
traffic (samples) arrives on the reader thread.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any

import redis
from fastapi import HTTPException

from .rig import wire
from .rig.errors import Refused
from .rig.link import REPLY_TIMEOUT_S, Pending, ask, fail_pending, resolve_reply

log = logging.getLogger("gantry.remote")
BEAT_S = 0.1  # the agent beats for its rig while it hears a web server within server_timeout_s (1 s)
_BEAT = wire.encode({"op": "hb"})


def down(exc: Exception) -> HTTPException:
    """What a request that needs the broker says when Redis does not answer (a 503, never a 500)."""
    log.warning("broker: %s", exc)
    return HTTPException(503, detail="the lab's broker (Redis) does not answer: the rigs on other machines and the "
                                     "other replicas' sessions are out of reach until it is back")


class RemoteLink:
    """A rig on another machine, through the broker."""

    def __init__(self, broker: Broker, rig_id: str) -> None:
        self.broker, self.rig_id = broker, rig_id
        self._in = wire.rig_key(rig_id, "in")
        self._pending: Pending = {}
        self.alive = True
        self.ready = True
        self.max_beat_gap_s = 0.0

    def post(self, msg: dict[str, Any]) -> None:
        try:
            self.broker.r.rpush(self._in, wire.encode(msg))
        except redis.RedisError as exc:  # the rig's operator watch stops the motor: nothing is left driven
            log.warning("rig %s: could not reach the broker: %s", self.rig_id, exc)

    async def request(self, msg: dict[str, Any], timeout_s: float = REPLY_TIMEOUT_S) -> dict[str, Any]:
        if not self.alive:
            raise Refused(503, f"the rig {self.rig_id!r} is offline")
        return await ask(self._pending, f"{self.broker.replica_id}:{next(self.broker.ids)}", self.post, msg, timeout_s)

    def on_reply(self, msg: dict[str, Any]) -> None:
        entry = self._pending.get(str(msg.get("re")))
        if entry is not None:
            loop, fut = entry
            loop.call_soon_threadsafe(resolve_reply, fut, msg)

    def lost(self) -> None:
        self.alive = False
        fail_pending(self._pending, f"the rig {self.rig_id!r} went offline before it answered")


class Broker:
    def __init__(self, url: str, on_message: Callable[[dict[str, Any]], None], replica_id: str | None = None) -> None:
        self.r = redis.Redis.from_url(url, socket_timeout=5.0, health_check_interval=10)
        self.r.ping()
        self.replica_id = replica_id or uuid.uuid4().hex[:8]
        self.ids = itertools.count(1)
        self._on_message = on_message
        self.links: dict[str, RemoteLink] = {}
        self.home: dict[str, tuple[str, Callable[[], bool]]] = {}  # our sessions on remote rigs: sid → (rig, live?)
        self.turns: dict[str, str] = {}  # our sessions that are a queue's turn: sid → the turn's key (kept alive)
        self._stop = threading.Event()
        self._trouble = wire.Trouble(log, "the rigs' own watches keep every motor safe")
        self._alive()
        self._ps = self.r.pubsub(ignore_subscribe_messages=True)
        self._ps.psubscribe(f"{wire.PREFIX}rig:*:out")
        for target, what in ((self._read, "reader"), (self._beat, "beat")):
            threading.Thread(target=target, name=f"gantry-broker-{what}", daemon=True).start()

    # ---- the registry -------------------------------------------------------------------------

    def rigs(self) -> list[dict[str, Any]]:
        """Every registered rig with whether it is alive and the session holding it (if any); 503 without Redis."""
        try:
            reg = {k.decode() if isinstance(k, bytes) else k: v for k, v in self.r.hgetall(wire.rigs_key()).items()}
            return self._described(reg)
        except redis.RedisError as exc:
            raise down(exc) from None

    def rig(self, rig_id: str) -> dict[str, Any] | None:
        """One registered rig as ``rigs`` gives it (None if no agent registered it); 503 without Redis."""
        try:
            raw = self.r.hget(wire.rigs_key(), rig_id)
            return self._described({rig_id: raw})[0] if raw else None
        except redis.RedisError as exc:
            raise down(exc) from None

    def _described(self, reg: dict[str, Any]) -> list[dict[str, Any]]:
        """The agents' registrations, with each rig's liveness and holder read in one round trip."""
        ids = sorted(reg)
        pipe = self.r.pipeline()
        for i in ids:
            pipe.exists(wire.rig_key(i, "alive"))
            pipe.get(wire.rig_key(i, "holder"))
            pipe.llen(wire.queue_key(i))
            pipe.get(wire.queue_key(i, "turn"))
            pipe.get(wire.queue_key(i, "flag"))
            pipe.exists(wire.rig_key(i, "commissioning"))
        got = pipe.execute() if ids else []
        out = []
        for n, i in enumerate(ids):
            alive, holder, waiting, turn, flag, commissioning = got[6 * n: 6 * n + 6]
            out.append({**json.loads(reg[i]), "alive": bool(alive), "holder_session": holder.decode() if holder else None,
                        "queue_length": int(waiting), "turn": turn.decode() if turn else None,
                        "flag": flag.decode() if flag else "", "commissioning": bool(commissioning)})
        return out

    def link(self, rig_id: str) -> RemoteLink:
        link = self.links.get(rig_id)
        if link is None or not link.alive:
            link = self.links[rig_id] = RemoteLink(self, rig_id)
        return link

    def hold(self, rig_id: str, sid: str) -> bool:
        """One operator per rig, across every replica: the rig's holder key, set only if absent."""
        try:
            return bool(self.r.set(wire.rig_key(rig_id, "holder"), sid, nx=True, px=int(wire.HOLD_TTL_S * 1000)))
        except redis.RedisError as exc:
            raise down(exc) from None

    def release(self, rig_id: str, sid: str) -> None:
        with contextlib.suppress(redis.RedisError):
            wire.release_holder(self.r, rig_id, sid)
            self.r.delete(wire.session_key(sid))
        self.home.pop(sid, None)

    # ---- sessions any replica may serve -------------------------------------------------------

    def publish_session(self, sid: str, record: dict[str, Any], live: Callable[[], bool]) -> None:
        self.home[sid] = (record["rig"], live)  # first: the beat keeps the rig held even if this set fails
        with contextlib.suppress(redis.RedisError):
            self.r.set(wire.session_key(sid), wire.encode(record), px=int(wire.HOLD_TTL_S * 1000))

    def commissioning(self, rig_ids: list[str]) -> None:
        """These rigs run a commissioning run from this replica (said for 2 s: say it again while it runs)."""
        with contextlib.suppress(redis.RedisError):
            pipe = self.r.pipeline(transaction=False)
            for rig in rig_ids:
                pipe.set(wire.rig_key(rig, "commissioning"), "1", px=2000)
            pipe.execute()

    def operated(self, sid: str) -> None:
        """An operator of another replica's session showed up here (its queue's turn is not abandoned)."""
        with contextlib.suppress(redis.RedisError):
            self.r.set(wire.session_key(sid) + ":operated", "1", px=int(wire.TICKET_KEEP_S * 1000))

    def ticket_rig(self, tid: str) -> str | None:
        """The rig whose queue issued a ticket (None: no such ticket); 503 without Redis."""
        try:
            raw = self.r.get(wire.ticket_key(tid))
        except redis.RedisError as exc:
            raise down(exc) from None
        return str(json.loads(raw)["rig"]) if raw else None

    def session(self, sid: str) -> dict[str, Any] | None:
        try:
            raw = self.r.get(wire.session_key(sid))
        except redis.RedisError as exc:
            raise down(exc) from None
        return wire.decode(raw) if raw else None

    # ---- threads ------------------------------------------------------------------------------

    def _alive(self) -> None:
        self.r.set(wire.replica_key(self.replica_id), "1", px=int(wire.REPLICA_TTL_S * 1000))

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                m = self._ps.get_message(timeout=0.5)
            except redis.RedisError as exc:
                self._trouble.failed(exc)
                time.sleep(0.25)
                continue
            if m is None or m.get("type") != "pmessage":
                continue
            rig_id = m["channel"].decode()[len(f"{wire.PREFIX}rig:"):-len(":out")]
            link = self.links.get(rig_id)
            if link is None:  # a rig this replica has no session on (nor mirror): its samples are not decoded here
                continue
            try:
                msg = wire.decode(m["data"])
            except ValueError:
                continue
            if "re" in msg:
                link.on_reply(msg)
                continue
            if msg.get("type") == "rig_lost":
                self._lost(rig_id)
                continue
            try:
                self._on_message(msg)
            except Exception:
                log.exception("message from rig %s could not be handled", rig_id)

    def _lost(self, rig_id: str) -> None:
        link = self.links.get(rig_id)
        if link is not None and link.alive:
            log.error("rig %s is offline", rig_id)
            link.lost()
            self._on_message({"type": "rig_lost"})

    def _beat(self) -> None:
        n = 0
        while not self._stop.wait(BEAT_S):
            n += 1
            try:
                self._alive()
                pipe = self.r.pipeline(transaction=False)
                for rig in {rig for rig, _ in self.home.values()}:
                    pipe.rpush(wire.rig_key(rig, "in"), _BEAT)
                for sid, (rig, live) in list(self.home.items()):
                    if live():
                        pipe.pexpire(wire.rig_key(rig, "holder"), int(wire.HOLD_TTL_S * 1000))
                        pipe.pexpire(wire.session_key(sid), int(wire.HOLD_TTL_S * 1000))
                        if sid in self.turns:
                            pipe.pexpire(self.turns[sid], int(wire.HOLD_TTL_S * 1000))
                pipe.execute()
                self._trouble.ok()
                for sid, (rig, live) in list(self.home.items()):
                    if not live():
                        self.release(rig, sid)
                if n % 2 == 0:  # every 0.2 s: which rigs are gone (their key lapsed)
                    ids = list(self.links)
                    if ids:
                        alive = self.r.mget([wire.rig_key(i, "alive") for i in ids])
                        for i, a in zip(ids, alive, strict=True):
                            if a is None:
                                self._lost(i)
            except redis.RedisError as exc:
                self._trouble.failed(exc)

    @property
    def trouble(self) -> str:
        """Why Redis does not answer, while it does not ("" while it does)."""
        return self._trouble.why

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(redis.RedisError):
            self.r.delete(wire.replica_key(self.replica_id))
            self._ps.close()

