"""Runs: one at a time per session, carried out by the server, stored as they go, told on the stream.

A second run on a session that has one is refused (409), not queued: a queued
experiment would start later from a state nobody chose; a sweep is the way to
automate many points. Aborting turns the motor off and measures nothing.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import dataclasses
import logging
import time
import uuid
from collections.abc import Awaitable
from typing import Any

from gantry_core import LinearModel
from gantry_core.twin import check_gains

from ..errors import LabError, NotFound, SessionStateError, unprocessable
from ..store.db import Error as DbError
from ..store.runs import RunStore
from .context import RunContext, RunFailedError, RunInterruptedError
from .plans import expected_length_s, run_plan
from .port import RunSession, State

log = logging.getLogger("gantry.runs")
FINAL = ("done", "interrupted", "failed")
# a run that has not ended after this (wall clock) fails, whatever it waits for: 3 x its length in the session's
# clock (with its re-centrings) at the session's speed, plus a minute; a run never stays "running" for ever
BUDGET_FACTOR, BUDGET_MARGIN_S = 3.0, 60.0
FINAL_STEP_S = 20.0  # each step of a run's end (motor off, recording stopped), at most
STORE_WAIT_S = 20.0  # and its last write: past it the run ends from a kept copy, stored later


class RunManager:
    def __init__(self, store: RunStore, board: str | None = None) -> None:
        self.store = store
        self.board = board  # the server's Quanser board ("q2_usb:0"), whose commissioning runs are its record
        self.active: dict[str, tuple[dict[str, Any], asyncio.Task[None]]] = {}  # by session id
        # runs the database did not take yet (an outage), by id: (which write, the copy), retried until taken
        self.unsaved: dict[str, tuple[int, dict[str, Any]]] = {}
        self._seq = 0
        self._ending: set[str] = set()  # runs whose end has begun: an abort then waits for it, never cuts it short
        # one write of a run at a time, in the order asked, each of the run as it is then: a sweep's save after
        # its last point (progress 100 %, "running") raced the run's final write in the thread pool, and when
        # it landed second the stored run stayed "running" for good (CI saw it twice)
        self._writing: dict[str, asyncio.Lock] = {}
        n = store.interrupt_unfinished("the server stopped while the run was in progress")
        if n:
            log.warning("%d run(s) left unfinished by an earlier server marked interrupted", n)

    @staticmethod
    def _public(run: dict[str, Any]) -> dict[str, Any]:
        return dict(run)

    async def _save(self, run: dict[str, Any], must: bool = False) -> None:
        """The run stored; a database that does not answer now raises only if ``must`` (the run's first write:
        the request is then a 503); otherwise the copy is kept and retried, with backoff, until it is taken."""
        async with self._writing.setdefault(run["id"], asyncio.Lock()):
            # a deep copy, made here in the event loop once it is this write's turn: the run goes on filling its
            # result while the copy is written, and a later write never carries an older state
            snapshot = copy.deepcopy(run)
            self._seq += 1
            seq = self._seq
            try:
                await asyncio.to_thread(self.store.save, snapshot)
            except DbError as exc:
                if must:
                    raise
                log.warning("run %s could not be stored now (%s): kept, and tried again", run["id"], exc)
                self._keep(run["id"], seq, snapshot)
                return
        pending = self.unsaved.get(run["id"])
        if pending is not None and pending[0] < seq:  # an older copy waiting: this newer one is stored
            self.unsaved.pop(run["id"], None)

    @staticmethod
    async def _bounded(run: dict[str, Any], what: str, step: Awaitable[Any], within_s: float) -> bool:
        """One step of a run's end, given within_s (wall): False, and logged, if it did not end in time."""
        try:
            await asyncio.wait_for(step, within_s)
            return True
        except TimeoutError:
            log.error("run %s: %s took over %g s; the run ends without waiting for it", run["id"], what, within_s)
            return False

    def _keep(self, rid: str, seq: int, snapshot: dict[str, Any]) -> None:
        """Write ``seq``'s copy of the run later (readers get it meanwhile), unless a newer one waits already."""
        pending = self.unsaved.get(rid)
        if pending is None or pending[0] < seq:
            self.unsaved[rid] = (seq, snapshot)
        if pending is None:
            asyncio.get_running_loop().create_task(self._save_later(rid))

    async def _save_later(self, rid: str) -> None:
        delay_s = 0.5
        while (pending := self.unsaved.get(rid)) is not None:
            await asyncio.sleep(delay_s)
            pending = self.unsaved.get(rid)
            if pending is None:
                return
            try:
                async with self._writing.setdefault(rid, asyncio.Lock()):  # after any write still going
                    await asyncio.to_thread(self.store.save, pending[1])
            except DbError:
                delay_s = min(5.0, delay_s * 2)
                continue
            if self.unsaved.get(rid) is pending:  # not replaced by a newer copy meanwhile
                self.unsaved.pop(rid, None)
                log.info("run %s stored after all", rid)
        if self.session_of(rid) is None:  # over, every write of it done (a live run's later writes keep the lock)
            self._writing.pop(rid, None)

    def _tell(self, session: RunSession, run: dict[str, Any]) -> None:
        session.hub.publish_threadsafe({"type": "run", "id": run["id"], "state": run["state"],
                                        "progress": run["progress"], "plan": run["plan"],
                                        "notebook_id": run["notebook_id"], "step": run.get("step")})

    async def start(self, session: RunSession, plan: Any) -> dict[str, Any]:
        if session.id in self.active and self.active[session.id][0]["state"] in FINAL:
            # told "done" a moment ago, its last write still going: that run is over, wait for it (not a 409)
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.shield(self.active[session.id][1]), 10.0)
        if session.id in self.active:
            other = self.active[session.id][0]
            raise SessionStateError(f"run {other['id']} ({other['plan']}) is still {other['state']} on this session: "
                                    "wait for it, or abort it (DELETE /api/runs/{id}); runs are not queued")
        if session.state is State.TRIPPED:
            raise SessionStateError("the session is tripped: send a reset first")
        if session.state is State.CLOSED:
            raise SessionStateError(f"session {session.id} is closed")
        if plan.unattended and session.backend != "sim":
            raise unprocessable("unattended", "a real rig needs its operator present: send heartbeats while the run "
                                              "lasts (the page does), or watch it from the page")
        if getattr(plan, "K", None) is not None:
            try:  # the rig's own bound on gains, checked before the run moves the cart (the rig checks it again)
                check_gains(plan.K, session.rig)
            except ValueError as exc:
                raise unprocessable("K", str(exc)) from None
        nid = plan.notebook_id
        if nid is not None and await asyncio.to_thread(self.store.notebook, nid) is None:
            raise unprocessable("notebook_id", f"no notebook {nid!r}: create one with POST /api/notebooks")
        params = plan.model_dump(exclude={"plan", "notebook_id", "unattended"})
        run: dict[str, Any] = {
            "id": uuid.uuid4().hex[:12], "session_id": session.id, "notebook_id": nid, "plan": plan.plan,
            "params": params, "state": "queued", "progress": 0.0, "t_start_s": None, "t_stimulus_s": None,
            "t_end_s": None, "prediction": None, "result": None, "recording_id": None, "reason": None,
            "created_at": time.time(), "backend": session.backend, "rig_params": dataclasses.asdict(session.params),
            "step": "queued",
        }
        try:
            await self._save(run, must=True)
        except BaseException:
            self._writing.pop(run["id"], None)  # never started: nothing of it to keep in order
            raise
        task = asyncio.create_task(self._execute(session, plan, run), name=f"run-{run['id']}")
        self.active[session.id] = (run, task)
        return self._public(run)

    async def _execute(self, session: RunSession, plan: Any, run: dict[str, Any]) -> None:
        told = {"p": -1.0}

        def progress(p: float) -> None:
            run["progress"] = round(p, 3)
            if run["progress"] - told["p"] >= 0.01:
                told["p"] = run["progress"]
                self._tell(session, run)

        def save() -> None:
            with contextlib.suppress(RuntimeError):
                asyncio.get_running_loop().create_task(self._save(run))

        def step(what: str) -> None:
            run["step"] = what
            if run["state"] == "running":
                self._tell(session, run)

        ctx = RunContext(session, progress, save, on_step=step)
        keeper = asyncio.create_task(self._keep_alive(session)) if plan.unattended else None
        # the run's end (state, reason) is told only when the motor is off and everything is stored: until then
        # it is "running", and the session takes no other run (a new one must not meet this one's STOP)
        end: tuple[str, str | None] = ("failed", None)
        try:
            run["state"], run["t_start_s"] = "running", ctx.t_s
            self._tell(session, run)
            await self._save(run)
            length = expected_length_s(plan, LinearModel.from_params(session.params))
            reply = await ctx.command(type="record", label=f"{plan.plan} (run {run['id']})", duration_s=length,
                                      plan={"plan": plan.plan, "run_id": run["id"], **run["params"]})
            run["recording_id"] = (reply["session"].get("recording") or {}).get("id")
            budget_s = BUDGET_FACTOR * length / session.speed + BUDGET_MARGIN_S
            try:
                async with asyncio.timeout(budget_s):
                    await run_plan(ctx, plan, run)
                if plan.plan == "commission" and session.backend == "quanser":
                    run["result"]["board"] = session.board_key or self.board  # an agent's board: by its rig
            except TimeoutError:
                log.warning("run %s overran its %.0f s while %s", run["id"], budget_s, ctx.step, exc_info=True)
                raise RunFailedError(f"the run did not end within {budget_s:.3g} s (it was {ctx.step}): "
                                     "motor off") from None
            run["progress"] = 1.0
            imperfection = session.describe().get("imperfection")
            if imperfection and isinstance(run["result"], dict):  # an imperfect twin: its seed and spread, for the report
                run["result"]["imperfection"] = imperfection
            end = ("done", "; ".join(ctx.notes) if ctx.notes else None)
        except asyncio.CancelledError:
            end = ("interrupted", "aborted by the operator: motor off, nothing measured")
            self._drop_partial(run)
        except RunInterruptedError as exc:
            end = ("interrupted", str(exc))
            self._drop_partial(run)
        except RunFailedError as exc:
            end = ("failed", str(exc))
        except Exception as exc:  # a bug must not leave a run "running" or the motor on
            log.exception("run %s failed", run["id"])
            end = ("failed", f"the run failed on the server: {exc!r}")
        finally:
            self._ending.add(run["id"])
            if keeper:
                keeper.cancel()
            # each step of the end is bounded: a run must never stay "running" after its plan (CI saw one at
            # 100 % for minutes; these say which step it was, in the log)
            await self._bounded(run, "turning the motor off", ctx.motor_off(), FINAL_STEP_S)
            if session.state is not State.CLOSED and session.recording and \
                    session.recording.get("id") == run["recording_id"]:
                with contextlib.suppress(LabError):
                    await self._bounded(run, "stopping its recording", session.command({"type": "record_stop"}),
                                        FINAL_STEP_S)
            run["t_end_s"] = ctx.t_s
            run["state"], run["reason"], run["step"] = *end, None
            # stored before it stops being the live copy: no reader sees a stale state
            if not await self._bounded(run, "storing it", self._save(run), STORE_WAIT_S):
                self._seq += 1
                self._keep(run["id"], self._seq, copy.deepcopy(run))  # readers get this copy meanwhile
            self.active.pop(session.id, None)
            self._ending.discard(run["id"])
            if run["id"] not in self.unsaved:  # every write of it done (the last waited for those before it)
                self._writing.pop(run["id"], None)
            self._tell(session, run)

    @staticmethod
    async def _keep_alive(session: RunSession) -> None:
        """An unattended run on the twin: the server stands in for the operator while the run lasts. Each beat
        is a 2 s lease, so a loaded server's late beat does not stop the twin (the rig honours leases only on
        the twin); the lease lapses 2 s after the run."""
        while True:
            session.heartbeat(lease_s=2.0)
            await asyncio.sleep(0.2)

    @staticmethod
    def _drop_partial(run: dict[str, Any]) -> None:
        """Nothing is measured from a partial window; a sweep keeps the points it completed."""
        if run["plan"] == "bode_sweep" and run["result"]:
            run["result"] = {"points": run["result"].get("points", []), "complete": False}
        else:
            run["result"] = None
        run["prediction"] = None

    async def get(self, rid: str) -> dict[str, Any]:
        for run, _ in self.active.values():
            if run["id"] == rid:
                return self._public(run)
        if rid in self.unsaved:
            return self._public(self.unsaved[rid][1])
        found = await asyncio.to_thread(self.store.run, rid)
        if found is None:
            raise NotFound(f"no run {rid!r}")
        return self._public(found)

    async def latest_commission(self, board: str) -> dict[str, Any] | None:
        """The board's last finished commissioning run, a copy whose write is still to land included: a run
        ended from its kept copy (the database busy or out) already opens or shuts the rig's gate."""
        stored = await asyncio.to_thread(self.store.latest_commission, board)
        kept = [run for _, run in self.unsaved.values() if run["plan"] == "commission" and run["state"] == "done"
                and run["backend"] == "quanser" and (run["result"] or {}).get("board") == board]
        return max(kept + ([stored] if stored else []), key=lambda run: run["created_at"], default=None)

    async def list(self, session_id: str | None, notebook_id: str | None) -> list[dict[str, Any]]:
        stored = await asyncio.to_thread(self.store.runs, session_id, notebook_id)
        live = {rid: run for rid, (_, run) in self.unsaved.items()} | {run["id"]: run for run, _ in self.active.values()}
        return [self._public(live.get(r["id"], r)) for r in stored]

    def session_of(self, rid: str) -> str | None:
        return next((sid for sid, (run, _) in self.active.items() if run["id"] == rid), None)

    async def abort(self, rid: str) -> dict[str, Any]:
        sid = self.session_of(rid)
        if sid is None:
            run = await self.get(rid)  # 404 if it never was
            raise SessionStateError(f"run {rid} is {run['state']} already: there is nothing to abort")
        run, task = self.active[sid]
        if run["id"] in self._ending:  # its end has begun (motor off first): wait for it, do not cut it short
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.shield(task), 3 * FINAL_STEP_S)
            return self._public(run)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        return self._public(run)

    async def shutdown(self) -> None:
        for _, task in list(self.active.values()):
            task.cancel()
        await asyncio.gather(*(t for _, t in list(self.active.values())), return_exceptions=True)
