"""The lab: every live session, the storage, idle expiry, and motor-off at shutdown."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import time
import uuid

from gantry_core import GantryParams
from gantry_core.twin import RigConfig

from .errors import SessionStateError, unprocessable
from .hub import Hub
from .plants import Plant, PlantError
from .session import Session, State
from .settings import Settings
from .storage import Storage

log = logging.getLogger("gantry.lab")


class Lab:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.sessions: dict[str, Session] = {}
        self.storage: Storage | None = None
        self._reaper: asyncio.Task[None] | None = None
        self.loop: asyncio.AbstractEventLoop | None = None

    async def start(self) -> None:
        self.loop = asyncio.get_running_loop()
        self.storage = Storage(self.settings.db_path)
        self._reaper = asyncio.create_task(self._expire_idle())

    def rig(self) -> RigConfig:
        s = self.settings
        return RigConfig(sample_rate_hz=s.sample_rate_hz, v_max=s.v_max, x_max_m=s.x_max_m)

    def create(self, backend: str, params: GantryParams) -> Session:
        s = self.settings
        live = [x for x in self.sessions.values() if x.state is not State.CLOSED]
        if len(live) >= s.max_sessions:
            raise SessionStateError(f"this server runs at most {s.max_sessions} sessions; close one first")
        if backend == "quanser":
            if s.backend != "quanser":
                raise unprocessable("backend", "this server has no Quanser board (start it with --backend quanser)")
            if any(x.backend == "quanser" for x in live):
                raise SessionStateError("the rig already has a session and an operator: one operator per rig")
        rig = self.rig()
        plant: Plant
        if backend == "quanser":
            from .plants.quanser import QuanserPlant

            try:
                plant = QuanserPlant(s.quanser_board, s.quanser_board_id, s.sample_rate_hz, v_max=s.v_max)
            except PlantError as exc:
                raise unprocessable("backend", str(exc)) from None
        else:
            from .plants.sim import SimPlant

            plant = SimPlant(rig, params)
        assert self.loop is not None and self.storage is not None
        sid = uuid.uuid4().hex[:12]
        session = Session(sid, secrets.token_urlsafe(24), plant, rig, params, Hub(self.loop), self.storage,
                          s.stream_rate_hz, s.liveness_timeout_s, s.recording_default_s)
        self.sessions[sid] = session
        return session

    def get(self, sid: str) -> Session:
        from fastapi import HTTPException

        session = self.sessions.get(sid)
        if session is None:
            raise HTTPException(404, detail=f"no session {sid!r}")
        return session

    async def close(self, session: Session) -> None:
        await asyncio.to_thread(session.close)

    async def _expire_idle(self) -> None:
        while True:
            await asyncio.sleep(1.0)
            now = time.monotonic()
            for session in list(self.sessions.values()):
                if session.state is State.CLOSED:
                    continue
                if session.operator_sockets == 0 and now - session.last_activity > self.settings.idle_timeout_s:
                    log.info("session %s expired after %.0f s idle", session.id, self.settings.idle_timeout_s)
                    await self.close(session)

    async def shutdown(self) -> None:
        if self._reaper:
            self._reaper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reaper
        await asyncio.gather(*(self.close(s) for s in self.sessions.values()))
        if self.storage:
            await asyncio.to_thread(self.storage.close)
