"""A web server's side of the broker: the rigs on other machines, and the sessions other replicas opened.

``Broker`` holds a fail-fast Redis client for the requests (``redis_gate``:
while Redis does not answer, a call is refused at once, a 503), one pub/sub
reader thread that hears every rig (``gantry:rig:*:out``), one sender thread
that pushes what the sessions post (heartbeats and STOP first, on the rig's
``urgent`` list), and one thread that every 0.1 s keeps this replica alive,
beats for the rigs it has sessions on, keeps its rigs held (set again if Redis
lost them), reads which rigs are alive and which of its sessions a rig closed
while this replica could not hear it. ``RemoteLink`` is a ``RigLink`` for a rig
the broker reaches: the same ``post``/``request`` and the same messages, so a
``Session`` cannot tell them apart. The event loop never waits on Redis longer
than one fail-fast call, and never for a post.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from typing import Any

import redis
from redis.backoff import NoBackoff
from redis.retry import Retry

from ..errors import Unreachable
from ..rig.errors import Refused
from ..rig.link import REPLY_TIMEOUT_S, Pending, ask, fail_pending, resolve_reply
from . import wire
from .gate import Gate

log = logging.getLogger("gantry.remote")
BEAT_S = 0.1  # the agent beats for its rig while it hears a web server within server_timeout_s (1 s)
_BEAT = wire.encode({"op": "hb"})
STALE_BEAT_S = 0.3  # a heartbeat older than this is not sent (it would vouch for an operator who may be gone)
HEALED_GRACE_S = 2.0  # after Redis answers again, this long for the agents to register again before a rig is lost
TOMBSTONES_EVERY = 5  # beats: which of our sessions a rig closed while we could not hear it, every 0.5 s


def down(exc: Exception) -> Unreachable:
    """What a request that needs the broker says when Redis does not answer (a 503, never a 500)."""
    log.warning("broker: %s", exc)
    return Unreachable("the lab's broker (Redis) does not answer: the rigs on other machines and the "
                       "other replicas' sessions are out of reach until it is back", headers={"Retry-After": "1"})


class RemoteLink:
    """A rig on another machine, through the broker."""

    def __init__(self, broker: Broker, rig_id: str) -> None:
        self.broker, self.rig_id = broker, rig_id
        self._pending: Pending = {}
        self.alive = True
        self.ready = True
        self.max_beat_gap_s = 0.0

    def post(self, msg: dict[str, Any], timeout_s: float | None = None) -> None:
        """Queued for the broker's sender thread (returns at once); not sent at all after ``timeout_s``."""
        self.broker.send(self.rig_id, msg, timeout_s)

    async def request(self, msg: dict[str, Any], timeout_s: float = REPLY_TIMEOUT_S) -> dict[str, Any]:
        if not self.alive:
            raise Refused(503, f"the rig {self.rig_id!r} is offline")
        return await ask(self._pending, f"{self.broker.replica_id}:{next(self.broker.ids)}",
                         lambda m: self.post(m, timeout_s), msg, timeout_s)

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
        self.gate = Gate(url)
        self.r = self.gate.client  # the requests' client: refused at once while Redis does not answer
        # the threads' own client: a call that fails is not retried (the next beat is the retry), so a Redis
        # restarted empty is seen at once and everything it lost is written again
        self._bg = redis.Redis.from_url(url, socket_timeout=1.0, socket_connect_timeout=1.0,
                                        retry=Retry(NoBackoff(), 0), health_check_interval=10)
        self._bg.ping()
        self.replica_id = replica_id or uuid.uuid4().hex[:8]
        self.ids = itertools.count(1)
        self._on_message = on_message
        self.links: dict[str, RemoteLink] = {}
        # our sessions on remote rigs: sid → (rig, live?, the record other replicas serve it from)
        self.home: dict[str, tuple[str, Callable[[], bool], bytes]] = {}
        self.turns: dict[str, str] = {}  # our sessions that are a queue's turn: sid → the turn's key (kept alive)
        self.watched: Callable[[], list[str]] = lambda: []  # every live session on a remote rig here (ours, mirrors)
        self._stop = threading.Event()
        self._trouble = wire.Trouble(log, "the rigs' own watches keep every motor safe")
        self._healed_s = 0.0  # when Redis last answered again after not answering
        self._urgent: deque[tuple[str, bytes, float]] = deque()  # (list key, message, send by: time.monotonic())
        self._ordinary: deque[tuple[str, bytes, float]] = deque()
        self._cv = threading.Condition()
        self._alive()
        self._ps: Any = self._bg.pubsub(ignore_subscribe_messages=True)
        self._ps.psubscribe(f"{wire.PREFIX}rig:*:out")
        for target, what in ((self._read, "reader"), (self._beat, "beat"), (self._send, "sender")):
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
        self.home.pop(sid, None)  # first: the beat no longer keeps it, even if Redis does not answer now
        with contextlib.suppress(redis.RedisError):
            wire.release_holder(self.r, rig_id, sid)
            self.r.delete(wire.session_key(sid))

    # ---- sessions any replica may serve -------------------------------------------------------

    def publish_session(self, sid: str, record: dict[str, Any], live: Callable[[], bool]) -> None:
        raw = wire.encode(record)
        self.home[sid] = (record["rig"], live, raw)  # first: the beat keeps the rig held even if this set fails
        with contextlib.suppress(redis.RedisError):
            self.r.set(wire.session_key(sid), raw, px=int(wire.HOLD_TTL_S * 1000))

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

    def closed_why(self, sid: str) -> str:
        """Why a rig's agent closed this session ("" if none did, or Redis does not answer)."""
        try:
            raw = self.r.get(wire.session_key(sid) + ":closed")
        except redis.RedisError:
            return ""
        return (raw.decode() if isinstance(raw, bytes) else str(raw)) if raw else ""

    # ---- out ----------------------------------------------------------------------------------

    def send(self, rig_id: str, msg: dict[str, Any], timeout_s: float | None = None) -> None:
        """For the sender thread: heartbeats and STOP on the rig's urgent list, ahead of everything else."""
        urgent = wire.urgent(msg)
        by = time.monotonic() + (STALE_BEAT_S if msg.get("op") in ("hb", "operator") else
                                 timeout_s if timeout_s is not None else 3600.0)
        with self._cv:
            if urgent:
                self._urgent.append((wire.rig_key(rig_id, "urgent"), wire.encode(msg), by))
            else:
                self._ordinary.append((wire.rig_key(rig_id, "in"), wire.encode(msg), by))
            self._cv.notify()

    def _send(self) -> None:
        """Everything queued, urgent first, in one round trip; what is past its time is dropped, not sent late
        (a request whose caller stopped waiting must not act: an ``open`` would take the rig for nobody)."""
        while not self._stop.is_set():
            with self._cv:
                while not (self._urgent or self._ordinary) and not self._stop.is_set():
                    self._cv.wait(0.5)
                batch = [*self._urgent, *self._ordinary]
                self._urgent.clear()
                self._ordinary.clear()
            now = time.monotonic()
            due = [(k, m) for k, m, by in batch if by >= now]
            if not due:
                continue
            try:
                pipe = self._bg.pipeline(transaction=False)
                for key, raw in due:
                    pipe.rpush(key, raw)
                pipe.execute()
            except redis.RedisError as exc:  # the rig's operator watch stops the motor: nothing is left driven
                self._trouble.failed(exc)

    # ---- threads ------------------------------------------------------------------------------

    def _alive(self) -> None:
        self._bg.set(wire.replica_key(self.replica_id), "1", px=int(wire.REPLICA_TTL_S * 1000))

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                if self._ps is None:  # subscribed again from scratch after a failure (a Redis restarted, a cut)
                    ps = self._bg.pubsub(ignore_subscribe_messages=True)
                    ps.psubscribe(f"{wire.PREFIX}rig:*:out")
                    self._ps = ps
                m = self._ps.get_message(timeout=0.5)
            except redis.RedisError as exc:
                self._trouble.failed(exc)
                if self._ps is not None:
                    with contextlib.suppress(redis.RedisError):
                        self._ps.close()
                self._ps = None
                time.sleep(0.1)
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

    def _gone(self, sid: str, why: str) -> None:
        """One of the sessions here ended on its rig while this replica did not hear it (or lost its rig)."""
        log.warning("session %s: %s", sid, why)
        self.home.pop(sid, None)
        try:
            self._on_message({"type": "gone", "sid": sid, "why": why})
        except Exception:
            log.exception("session %s could not be closed here", sid)

    def _beat(self) -> None:
        n = 0
        while not self._stop.wait(BEAT_S):
            n += 1
            if self._trouble.why:  # not answering until now: what it lost (a restart) is written again first
                self._healed_s = time.monotonic()
            try:
                self._beat_once(n)
                self._trouble.ok()
            except redis.RedisError as exc:
                self._trouble.failed(exc)

    def _beat_once(self, n: int) -> None:
        hold_ms = int(wire.HOLD_TTL_S * 1000)
        home = list(self.home.items())
        pipe = self._bg.pipeline(transaction=False)
        pipe.set(wire.replica_key(self.replica_id), "1", px=int(wire.REPLICA_TTL_S * 1000))
        for rig in {rig for _, (rig, _, _) in home}:
            pipe.rpush(wire.rig_key(rig, "urgent"), _BEAT)
        kept = [(sid, rig, raw) for sid, (rig, live, raw) in home if live()]
        for sid, rig, raw in kept:  # set again if Redis lost them (restarted empty): the session goes on
            wire.keep(pipe, rig, sid, hold_ms)
            pipe.set(wire.session_key(sid), raw, px=hold_ms)
            if sid in self.turns:
                pipe.pexpire(self.turns[sid], hold_ms)
        got = pipe.execute()
        i = 1 + len({rig for _, (rig, _, _) in home})  # the holders' answers, after the replica's and the beats'
        for sid, rig, _ in kept:
            kept_as = [x.decode() if isinstance(x, bytes) else str(x) for x in got[i]]
            i += 2 + (sid in self.turns)
            if kept_as[0] == "closed":  # its agent closed it while we could not hear it
                self._gone(sid, kept_as[1])
            elif kept_as[0] == "taken":  # another session took the rig while our keys had lapsed: ours is a ghost
                self._gone(sid, f"the rig {rig!r} was taken by another session while this web server could not "
                                "reach the broker; the rig's own watch had stopped the motor")
        for sid, (rig, live, _) in home:
            if not live():
                self.release(rig, sid)
        if n % 2 == 0 and time.monotonic() - self._healed_s > HEALED_GRACE_S:  # every 0.2 s: which rigs are gone
            ids = list(self.links)
            if ids:
                alive = self._bg.mget([wire.rig_key(i, "alive") for i in ids])
                for rid, a in zip(ids, alive, strict=True):
                    if a is None:
                        self._lost(rid)
        if n % TOMBSTONES_EVERY == 0:
            sids = self.watched()
            if sids:
                whys = self._bg.mget([wire.session_key(sid) + ":closed" for sid in sids])
                for sid, why in zip(sids, whys, strict=True):
                    if why is not None:
                        self._gone(sid, why.decode() if isinstance(why, bytes) else str(why))

    @property
    def trouble(self) -> str:
        """Why Redis does not answer, while it does not ("" while it does)."""
        return self._trouble.why or self.gate.why

    def close(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        with contextlib.suppress(redis.RedisError):
            self._bg.delete(wire.replica_key(self.replica_id))
            if self._ps is not None:
                self._ps.close()
        self.gate.close()
