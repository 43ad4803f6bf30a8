"""The rig process's main: one channel to the web server, the sessions it runs, and the server's heartbeat.

Started by ``link.RigLink`` with the ``spawn`` method (the only one Windows has,
and safe beside the server's threads). It reads requests on its channel in
the main thread; slow ones (a command is simulated on the twin before it may
drive the motor) run on worker threads so that a STOP never waits behind them.
When the channel closes (the server died) or falls silent for longer than the
heartbeat timeout, every driven motor is stopped by its loop within a sample
or two; on a closed channel the process then closes its plants and exits.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import logging
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from gantry_core import GantryParams
from gantry_core.sip import sip_rig
from gantry_core.twin import RigConfig
from gantry_core.twin.imperfect import Imperfection

from ..plants import Plant, PlantError
from .errors import Refused
from .loop import RigSession, ServerWatch
from .outbox import Outbox

log = logging.getLogger("gantry.rig.worker")


@dataclass(frozen=True)
class WorkerConfig:
    """What the server's owner configured for this rig (never a client)."""

    kind: str  # "sim" | "quanser"
    rig: RigConfig = field(default_factory=RigConfig)
    params: GantryParams = field(default_factory=GantryParams)
    stream_rate_hz: float = 25.0
    liveness_timeout_s: float = 0.5
    shadow_trip: bool = False
    server_timeout_s: float = 1.0
    server_pid: int | None = None  # the web server's process, watched through the OS (None: a remote server)
    quanser_board: str = "q2_usb"
    quanser_board_id: str = "0"
    quanser_sdk: str = "installed"  # or "emulated": the package's double of the SDK
    quanser_wiring: dict[str, float] = field(default_factory=dict)  # QuanserPlant's signs, K_EC, amplifier gain
    twin_speed: float = 1.0  # the twin's clock against the wall's (>1: faster than real time)
    twin_ahead: bool = True  # a twin's loop ahead of the machine (Settings.twin_priority "rig"), or level with it

    @property
    def ahead(self) -> bool:
        """The loop ahead of everything else on the machine (nice -10): a board's always, a twin's if so set."""
        return self.kind != "sim" or self.twin_ahead


def _plant(cfg: WorkerConfig, params: GantryParams) -> Plant:
    if cfg.kind == "quanser":
        from ..plants.quanser import QuanserPlant

        return QuanserPlant(cfg.quanser_board, cfg.quanser_board_id, cfg.rig.sample_rate_hz, v_max=cfg.rig.v_max,
                            emulated=cfg.quanser_sdk == "emulated", **cfg.quanser_wiring)
    from ..plants.sim import SimPlant

    return SimPlant(cfg.rig, params, speed=cfg.twin_speed)


def warm_up(cfg: WorkerConfig) -> None:
    """Load the twin's compiled kernels now (a second or two from numba's cache), not in a session's first sample."""
    from gantry_core.twin import DigitalController, Regulator, Scenario, simulate

    DigitalController(cfg.rig, Regulator((1.0, 0.0, 0.0, 0.0)), cfg.params).step(0.0, 0.0, 0.0)
    simulate(Regulator((1.0, 0.0, 0.0, 0.0)), Scenario(0.01), cfg.params, cfg.rig)


def raise_priority() -> None:
    """Ahead of the web server and everything else on the machine, where the OS lets us (POSIX, with the right)."""
    if hasattr(os, "nice"):
        with contextlib.suppress(OSError):
            os.nice(-10)


def main(channel: Any, cfg: WorkerConfig) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s rig %(levelname)s %(message)s")
    sys.setswitchinterval(0.001)  # the channel's reader must not wait 5 ms turns behind a loop for the GIL
    if cfg.ahead:
        raise_priority()
    warm_up(cfg)
    # everything imported so far (numpy, numba, the twin's kernels: millions of objects; python-control and
    # scipy.signal are not, and nothing here may import them later, after the freeze: tests/backend/
    # test_rig_imports.py) out of the collector's
    # sight: a full collection that walked them held the GIL for tens of milliseconds, and the board's
    # watchdog cuts the motor after 100 ms of a stalled loop
    gc.collect()
    gc.freeze()
    # 20 s of the wall's samples waiting for a slow or stalled server (500 chunks of 40 at 1 kHz), for a twin run
    # faster than real time too, up to 4x (2,000 chunks at most, as the server's own storage buffer): at 20x, 500
    # chunks were a second of the wall, and a loaded machine's test server once stalled its reader longer
    out = Outbox(channel, max_chunks=int(500 * min(max(cfg.twin_speed, 1.0), 4.0)))
    out.control({"type": "ready"})  # the kernels are loaded: the server may call itself warm
    watch = ServerWatch(cfg.server_timeout_s, cfg.server_pid)
    sessions: dict[str, RigSession] = {}
    pool = ThreadPoolExecutor(4, thread_name_prefix="gantry-rig-cmd")

    def reply(msg: dict[str, Any], body: dict[str, Any]) -> None:
        out.control({"re": msg["re"], **body})

    def run(msg: dict[str, Any]) -> None:
        try:
            reply(msg, {"ok": True, **handle(msg)})
        except Refused as exc:
            reply(msg, exc.wire())
        except Exception as exc:  # a bug must not kill the rig process: say so, keep the motor safe
            log.exception("request %s failed", msg.get("op"))
            reply(msg, {"ok": False, "status": 500, "field": "", "msg": f"the rig failed: {exc}"})

    def session(msg: dict[str, Any]) -> RigSession:
        s = sessions.get(msg["sid"])
        if s is None:
            raise Refused(404, f"no session {msg['sid']!r} on this rig")
        return s

    def handle(msg: dict[str, Any]) -> dict[str, Any]:
        op = msg["op"]
        if op == "open":
            params = msg.get("params") or cfg.params
            kind = msg.get("kind") or "ip02_spg"
            rig_cfg = sip_rig(cfg.rig) if kind == "ip02_sip" else cfg.rig  # the SIP's cart starts at mid-track
            plant_params, plant_cfg, imperfection = msg.get("plant_params") or params, dataclasses.replace(
                cfg, rig=rig_cfg), None
            if msg.get("imperfection_seed") is not None and cfg.kind == "sim":  # a twin as imperfect as a rig
                plant_params, rig, imperfection = Imperfection(int(msg["imperfection_seed"])).draw(plant_params, rig_cfg)
                plant_cfg = dataclasses.replace(cfg, rig=rig)
            try:
                plant = _plant(plant_cfg, plant_params)
            except PlantError as exc:
                raise Refused(422, str(exc), "backend") from None
            if kind == "ip02_sip" and hasattr(plant, "hold_up"):  # the twin's inverted pendulum, held up by hand
                plant.hold_up(math.pi + math.radians(float(msg.get("alpha0_deg") or 0.0)))
            s = RigSession(msg["sid"], plant, rig_cfg, params, out, watch, cfg.stream_rate_hz, cfg.liveness_timeout_s,
                           imperfection=imperfection, kind=kind, ahead=cfg.ahead)
            s.shadow_trip = cfg.shadow_trip
            sessions[s.id] = s
            return {"session": s.describe()}
        if op == "command":
            return session(msg).command(msg["cmd"], msg["deadline"])
        if op == "close":
            s = session(msg)
            s.close()
            sessions.pop(s.id, None)
            return {"session": s.describe()}
        raise Refused(422, f"unknown request {op!r}")

    try:
        while True:
            try:
                msg = channel.recv()
            except (EOFError, OSError):
                watch.gone = "the web server's channel closed"
                break
            watch.beat()
            op = msg.get("op")
            if op == "hb":
                continue
            if op in ("operator", "operator_gone"):
                s = sessions.get(msg["sid"])
                if s is not None:
                    s.operator_beat(float(msg.get("lease_s", 0.0))) if op == "operator" else s.operator_gone()
                continue
            if op == "shutdown":
                break
            if op == "command" and msg["cmd"]["type"] == "stop":
                run(msg)  # at once, in this thread: a STOP never queues behind a vetting simulation
            else:
                pool.submit(run, msg)
    finally:
        # motor off on every rig (the loops see watch.gone within a sample), then close them
        t0 = time.monotonic()
        for s in list(sessions.values()):
            s.close()
        log.info("rig process exits (%s); %d session(s) closed in %.3f s", watch.gone or "shutdown",
                 len(sessions), time.monotonic() - t0)
        pool.shutdown(wait=False, cancel_futures=True)
        out.close()
