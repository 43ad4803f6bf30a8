"""The lab: every live session, the rig processes that run them, the storage, idle expiry, motor-off at shutdown."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import sys
import uuid
from typing import Any

from gantry_core import GantryParams
from gantry_core.sip import sip_params, sip_rig
from gantry_core.twin import RigConfig

from ..broker.replica import Broker
from ..clock import REAL, Clock
from ..errors import LabError, NotFound, NotSignedIn, SessionStateError, unprocessable
from ..rig.errors import Refused
from ..rig.link import RigLink
from ..runs.manager import RunManager
from ..settings import Settings
from ..store.db import Database
from ..store.recordings import Storage
from ..store.runs import RunStore
from .access import private
from .bookings import Bookings
from .hub import Hub
from .people import People
from .queue.agent import RigQueue
from .queue.board import Turns
from .session import Session, State, raise_refused

log = logging.getLogger("gantry.lab")


class Lab:
    def __init__(self, settings: Settings, clock: Clock = REAL) -> None:
        """``clock``: the lab's time (its queue's slots and calls, bookings, sessions' activity, sign-in limits);
        the rig processes keep the machine's own."""
        self.settings = settings
        self.clock = clock
        self.sessions: dict[str, Session] = {}
        self.storage: Storage | None = None
        self.twin_link: RigLink | None = None
        self.board_links: dict[str, RigLink] = {}
        self._reaper: asyncio.Task[None] | None = None
        self._turns_task: asyncio.Task[None] | None = None
        self.runs: RunManager
        self.people: People
        self.turns: Turns | None = None  # the board's queue (a server with a board)
        self.loop: asyncio.AbstractEventLoop | None = None
        self.broker: Broker | None = None  # rigs on other machines and the other replicas (--broker)
        self.queues: dict[str, RigQueue] = {}  # the rig agents' queues (shared by the replicas through Redis)
        self._queues_task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        # the heartbeat to the rig processes must get the GIL within a millisecond or two, not 5 ms turns
        sys.setswitchinterval(0.001)
        self.loop = asyncio.get_running_loop()
        # SQLite in the data directory, or a PostgreSQL that several replicas share (--database)
        self.db = Database(self.settings.database or self.settings.db_path)
        self.storage = Storage(self.db, max_pending_chunks=self.settings.storage_buffer_chunks)
        self.runs = RunManager(RunStore(self.db), board=self.board)
        self.people = await asyncio.to_thread(People, self.db, self.settings.instructor_key, self.clock)
        if self.people.new_key:  # the one time it is shown: only its hash is kept
            print(f"instructor key (shown once; kept hashed in {self.db}; set GANTRY_INSTRUCTOR_KEY "
                  f"to choose your own): {self.people.new_key}", file=sys.stderr, flush=True)
        s = self.settings
        self.bookings = Bookings(self.db, self.clock)
        self.turns = (Turns(self, s.rig_id, s.slot_s, s.turn_timeout_s, self.bookings, grace_s=s.turn_grace_s,
                            clock=self.clock)
                      if s.backend == "quanser" else None)
        self.twin_link = self._link("sim")  # twin sessions share one rig process, started now (imports take ~2 s)
        if s.broker:
            self.broker = await asyncio.to_thread(Broker, s.broker, self._dispatch, s.replica_id or None)
            self.broker.watched = lambda: [x.id for x in self.live() if x.rig_id is not None]
        self._reaper = asyncio.create_task(self._expire_idle())
        if self.turns is not None:
            self._turns_task = asyncio.create_task(self._tick_turns())
        if self.broker is not None:
            self._queues_task = asyncio.create_task(self._tick_queues())

    @property
    def board(self) -> str:
        """The board this server drives, as its commissioning runs name it."""
        s = self.settings
        return f"{s.quanser_board}:{s.quanser_board_id}" + (" (emulated)" if s.quanser_sdk == "emulated" else "")

    async def commissioned(self, session: Session) -> dict[str, Any] | None:
        """Tell a new board session what the rig's last commissioning found (until it passed, no law)."""
        last = await self.runs.latest_commission(session.board_key or self.board)
        if last and last["result"].get("passed"):
            await session.command({"type": "commissioned", "passed": True})
        return last

    def rig(self) -> RigConfig:
        """The rig's own limits: the server's owner sets them (flags, environment), never a client."""
        return self.settings.rig()

    def _link(self, kind: str, name: str = "twin-rig") -> RigLink:
        cfg = self.settings.worker_config(kind, server_pid=os.getpid())
        return RigLink(cfg, self._dispatch, name=name, start_method=self.settings.start_method)

    def _dispatch(self, msg: dict[str, Any]) -> None:
        """From a rig process's reader thread: to the session it concerns."""
        if msg.get("type") == "rig_lost":
            for x in list(self.sessions.values()):
                if x.state is not State.CLOSED and not x.link.alive:
                    x.on_rig_lost()
            return
        s = self.sessions.get(msg.get("sid", ""))
        if s is not None and msg.get("type") == "gone":  # the broker: its rig closed it while we did not hear
            if s.state is not State.CLOSED:
                s.on_rig_lost(str(msg["why"]), kind="session_lost")
        elif s is not None:
            s.on_message(msg)

    def live(self) -> list[Session]:
        return [x for x in self.sessions.values() if x.state is not State.CLOSED]

    async def create(self, backend: str, pendulum: str, cart_weight: bool, owner: str,
                     rig: str | None = None, signed_in: bool = True, imperfect: bool = False, kind: str = "ip02_spg",
                     alpha0_deg: float | None = None) -> Session:
        """A session on this server's twin or board, or (``rig``) on a rig agent's rig through the broker: a
        board there is for someone ``signed_in`` (a student or the instructor). ``imperfect``: this server's twin
        drawn within the rig's tolerances, seeded (gantry_core.twin.imperfect). ``kind`` "ip02_sip": the inverted
        pendulum (gantry_core.sip), on the twin held up by hand at ``alpha0_deg`` from upright."""
        s = self.settings
        if backend == "quanser":
            kind = s.board_kind  # what is mounted on the board (a queue's turn opens it as it is)
        reg = await asyncio.to_thread(self.broker.rig, rig) if rig is not None and self.broker is not None else None
        if reg is not None and reg["kind"] == "quanser" and not signed_in:
            raise NotSignedIn(f"the rig {rig!r} is a board: it is operated by a student of the class or the "
                              "instructor (POST /api/auth/join {code, name}, then Authorization: Bearer <token>)",
                              headers={"WWW-Authenticate": "Bearer"})
        live = [x for x in self.live() if not x.mirror]  # another replica's sessions count there
        if len(live) >= s.max_sessions:
            raise SessionStateError(f"this server runs at most {s.max_sessions} sessions; close one first")
        mine = [x for x in live if x.owner == owner]
        if len(mine) >= s.max_sessions_per_client:
            raise SessionStateError(f"you already have {len(mine)} open session(s) (at most "
                                    f"{s.max_sessions_per_client} per client): close one first")
        if rig is not None:
            remote = await self._create_remote(rig, reg, pendulum, cart_weight, owner)
            await self._own(remote)
            return remote
        if backend == "quanser":
            if s.backend != "quanser":
                raise unprocessable("backend", "this server has no Quanser board (start it with --backend quanser)")
            if any(x.on_board for x in live):
                raise SessionStateError("the rig already has a session and an operator: one operator per rig")
        sid = uuid.uuid4().hex[:12]
        if backend == "quanser":
            link = self._link("quanser", name=f"board-{sid}")  # a board gets a rig process of its own
            self.board_links[sid] = link
        else:
            assert self.twin_link is not None
            if not self.twin_link.alive:
                self.twin_link = self._link("sim")
            link = self.twin_link
        assert self.loop is not None and self.storage is not None
        # on a twin the pendulum preset is the rig's physical make-up; a client's overrides never reach the rig
        if backend == "quanser":  # the board's accepted calibration is its model (for predictions and pre-checks)
            cal = await asyncio.to_thread(self.runs.store.calibration, self.board)
            fitted = {k: v for k, v in (cal or {}).get("fitted", {}).items() if k != "gain"}
            rig_params = (sip_params(**fitted) if kind == "ip02_sip" else GantryParams(**fitted) if fitted else None)
            plant_params = None
        else:
            rig_params = GantryParams.preset(pendulum, cart_weight)  # type: ignore[arg-type]
            plant_params = GantryParams.preset(pendulum, cart_weight, **s.twin_overrides)  # type: ignore[arg-type]
        try:
            seed = secrets.randbelow(2**31) if imperfect and backend == "sim" else None
            reply = await link.request({"op": "open", "sid": sid, "params": rig_params, "plant_params": plant_params,
                                        "imperfection_seed": seed, "kind": kind, "alpha0_deg": alpha0_deg},
                                       timeout_s=60.0)
        except Refused as exc:
            if backend == "quanser":
                await asyncio.to_thread(self.board_links.pop(sid).close)
            raise_refused(exc)
        session = Session(sid, secrets.token_urlsafe(24), link, Hub(self.loop), self.storage, owner, reply["session"],
                          params=rig_params or GantryParams(), rig=sip_rig(self.rig()) if kind == "ip02_sip" else self.rig(),
                          speed=s.twin_speed if backend == "sim" else 1.0, clock=self.clock)
        self.sessions[sid] = session
        self._prune()
        await self._own(session)
        if backend == "quanser":  # a rig that cannot be told keeps its gate shut: no law (safe), and no dead session
            with contextlib.suppress(LabError):
                await self.commissioned(session)
        return session

    def _prune(self, keep: int = 100) -> None:
        """Closed sessions are forgotten, the oldest first, beyond the newest ``keep``."""
        closed = [x for x in self.sessions.values() if x.state is State.CLOSED]
        for x in closed[: max(0, len(closed) - keep)]:
            self.sessions.pop(x.id, None)

    async def _create_remote(self, rig_id: str, reg: dict[str, Any] | None, pendulum: str, cart_weight: bool,
                             owner: str) -> Session:
        """A session on a rig agent's rig (``reg``, its registration), through the broker: one at a time on each
        rig, whichever replica."""
        if self.broker is None:
            raise unprocessable("rig", "this server has no broker: start it with --broker redis://HOST:PORT to reach "
                                       "rigs on other machines (or leave rig out for its own)")
        if reg is None:
            raise unprocessable("rig", f"no rig {rig_id!r} on the broker (GET /api/rigs lists them)")
        if not reg["alive"]:
            raise SessionStateError(f"the rig {rig_id!r} is offline: its agent is not running")
        sid = uuid.uuid4().hex[:12]
        if not await asyncio.to_thread(self.broker.hold, rig_id, sid):
            raise SessionStateError(f"the rig {rig_id!r} already has a session and an operator: one operator per rig")
        link = self.broker.link(rig_id)
        rig = RigConfig(**reg["rig"])
        params = GantryParams.preset(pendulum, cart_weight) if reg["backend"] == "sim" else None  # type: ignore[arg-type]
        try:
            reply = await link.request({"op": "open", "sid": sid, "params": params, "plant_params": None,
                                        "home": self.broker.replica_id}, timeout_s=10.0)
        except Refused as exc:
            self.broker.release(rig_id, sid)
            raise_refused(exc)
        assert self.loop is not None and self.storage is not None
        session = Session(sid, secrets.token_urlsafe(24), link, Hub(self.loop), self.storage, owner, reply["session"],
                          params=params or GantryParams(), rig=rig, rig_id=rig_id, clock=self.clock)
        self.sessions[sid] = session
        self.broker.publish_session(sid, {"rig": rig_id, "owner": owner, "token_sha256": session.token_sha256,
                                          "home": self.broker.replica_id, "described": reply["session"],
                                          "params": session.params, "limits": reg["rig"]},
                                    live=lambda: session.state is not State.CLOSED)
        self._prune()
        if session.board_key:  # an agent's board: its own commissioning record opens its gate (or keeps it shut)
            with contextlib.suppress(LabError):
                await self.commissioned(session)
        return session

    def find(self, sid: str) -> Session | None:
        """This server's session, or (with a broker) one another replica opened, served here as a mirror."""
        session = self.sessions.get(sid)
        if session is not None or self.broker is None or self.loop is None or self.storage is None:
            return session
        rec = self.broker.session(sid)
        if rec is None:
            return None
        session = Session(sid, "", self.broker.link(rec["rig"]), Hub(self.loop), self.storage, rec["owner"],
                          rec["described"], params=rec["params"], rig=RigConfig(**rec["limits"]), rig_id=rec["rig"],
                          mirror=True, token_sha256=rec["token_sha256"], clock=self.clock)
        broker = self.broker
        session.on_operated = lambda: broker.operated(sid)
        self.sessions[sid] = session
        self._prune()
        return session

    def get(self, sid: str) -> Session:
        session = self.find(sid)
        if session is None:
            why = self.broker.closed_why(sid) if self.broker is not None else ""
            raise NotFound(f"no session {sid!r}" + (f": it was closed ({why})" if why else ""))
        return session

    async def _own(self, session: Session) -> None:
        """Record whose the session's runs and recordings are (backend/lab/access.py), for a signed-in person only:
        anonymous practice is open whatever is recorded, so a twin for anyone opens with the database down (#31:
        what needs no database goes on). A record that cannot be written closes the session again (its client is
        told 503, and no session they were never given keeps a rig)."""
        if not private(session.owner):
            return
        try:
            await asyncio.to_thread(self.runs.store.own, session.id, session.owner)
        except BaseException:
            await self.close(session)
            raise

    async def close(self, session: Session, ticketed: bool = True) -> None:
        """Motor off and close; a session that is a student's turn on the board ends the turn (the hand-over)."""
        t = self.turns.holder if self.turns is not None else None
        if ticketed and t is not None and t.session is session:
            await self.turns.leave(t)  # type: ignore[union-attr]
            return
        if ticketed and session.rig_id is not None and self.broker is not None:  # a turn of an agent's rig's queue
            q = self.queue(session.rig_id)
            with contextlib.suppress(LabError):
                h = q.holder
                if h is not None and h.session_id == session.id:
                    await q.leave(h)
                    return
        await session.close()
        link = self.board_links.pop(session.id, None)
        if link is not None:
            await asyncio.to_thread(link.close)

    async def _expire_idle(self) -> None:
        while True:
            await asyncio.sleep(1.0)
            now = self.clock.now()
            for session in list(self.sessions.values()):
                if session.state is State.CLOSED or session.mirror:  # a mirror's own replica expires it
                    continue
                if session.operator_sockets == 0 and now - session.last_activity > self.settings.idle_timeout_s:
                    log.info("session %s expired after %.0f s idle", session.id, self.settings.idle_timeout_s)
                    await self.close(session)

    async def _tick_turns(self) -> None:
        """The board queue's clock, in a task of its own: a hand-over (tens of seconds) delays nothing else."""
        assert self.turns is not None
        while True:
            await asyncio.sleep(0.5)
            try:
                await self.turns.advance()
            except Exception:  # the queue's clock must keep going
                log.exception("the board's queue could not advance")

    def queue(self, rig_id: str) -> RigQueue:
        q = self.queues.get(rig_id)
        if q is None:
            q = self.queues[rig_id] = RigQueue(self, rig_id, self.clock)
        return q

    async def _tick_queues(self) -> None:
        """The agents' queues' clock: each rig with a queue or a turn, in a task of its own (a hand-over takes
        tens of seconds)."""
        assert self.broker is not None
        running: dict[str, asyncio.Task[None]] = {}
        while True:
            await asyncio.sleep(0.5)
            commissioning = [x.rig_id for x in self.live() if x.rig_id and not x.mirror
                             and (self.runs.active.get(x.id) or ({},))[0].get("plan") == "commission"]
            if commissioning:  # the registry's state for every replica
                await asyncio.to_thread(self.broker.commissioning, [str(r) for r in commissioning])
            try:  # in a thread: the loop never waits on Redis
                regs = await asyncio.to_thread(self.broker.rigs)
            except LabError:
                continue  # Redis does not answer: the log says so once
            for reg in regs:
                busy = running.get(reg["id"])
                if (reg["queue_length"] or reg["turn"]) and (busy is None or busy.done()):
                    running[reg["id"]] = asyncio.create_task(self._advance_queue(reg))

    async def _advance_queue(self, reg: dict[str, Any]) -> None:
        try:
            await self.queue(reg["id"]).advance(reg)
        except Exception:  # the queue's clock must keep going
            log.exception("the queue of rig %s could not advance", reg["id"])

    def stopping(self) -> None:
        """The server was asked to stop: a request still waiting for a rig process (one warming up answers only
        once warm) is answered 503 now, so that it does not hold up the server's exit."""
        for link in [*self.board_links.values(), *([self.twin_link] if self.twin_link else [])]:
            if not link.ready:  # a rig that is warm answers within its reply timeout: as it always does
                link.interrupt("the server is stopping")

    async def shutdown(self) -> None:
        await self.runs.shutdown()  # each run turns its motor off as it ends
        for task in (self._reaper, self._turns_task, self._queues_task):
            if task:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        await asyncio.gather(*(self.close(s, ticketed=False) for s in self.sessions.values() if not s.mirror),
                             return_exceptions=True)
        if self.broker is not None:
            await asyncio.to_thread(self.broker.close)
        links = [*self.board_links.values(), *([self.twin_link] if self.twin_link else [])]
        await asyncio.gather(*(asyncio.to_thread(link.close) for link in links))
        if self.storage:
            await asyncio.to_thread(self.storage.close)
        if getattr(self, "db", None) is not None:
            await asyncio.to_thread(self.db.close)
