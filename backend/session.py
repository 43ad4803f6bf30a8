"""A live lab session: one rig, one operator, a real-time loop thread, a state machine as data."""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from enum import StrEnum
from typing import Any

import numpy as np

from gantry_core import GantryParams
from gantry_core.twin import (
    ControllerSpec,
    DigitalController,
    IntegralTracker,
    Regulator,
    RigConfig,
    Scenario,
    SineVoltage,
    ZeroVoltage,
    simulate,
)

from .errors import SessionStateError, unprocessable
from .hub import Hub
from .plants import Plant, PlantError
from .storage import Storage

log = logging.getLogger("gantry.session")


class State(StrEnum):
    IDLE = "idle"  # loop running, motor off
    RUNNING = "running"  # motor driven by a law
    TRIPPED = "tripped"  # a safety stop: motor off until a reset
    CLOSED = "closed"


TRANSITIONS: dict[State, frozenset[State]] = {
    State.IDLE: frozenset({State.RUNNING, State.TRIPPED, State.CLOSED}),
    State.RUNNING: frozenset({State.IDLE, State.TRIPPED, State.CLOSED}),
    State.TRIPPED: frozenset({State.IDLE, State.CLOSED}),
    State.CLOSED: frozenset(),
}
DRIVE = frozenset({"free_swing", "release", "sine", "regulate", "track", "tap"})
ALLOWED: dict[State, frozenset[str]] = {
    State.IDLE: DRIVE | {"stop", "reset", "record", "record_stop"},
    State.RUNNING: DRIVE | {"stop", "reset", "record", "record_stop"},
    State.TRIPPED: frozenset({"stop", "reset", "record", "record_stop"}),
    State.CLOSED: frozenset(),
}
STREAM_SAMPLES_HZ = 250.0  # decimated from the loop rate for the browsers; SQLite keeps every sample


class Session:
    """Owns a plant and runs its loop; every method but the loop is called from the server's threads."""

    def __init__(self, sid: str, token: str, plant: Plant, rig: RigConfig, params: GantryParams, hub: Hub,
                 storage: Storage, stream_rate_hz: float, liveness_timeout_s: float, recording_default_s: float) -> None:
        self.id, self.token, self.plant, self.rig, self.params = sid, token, plant, rig, params
        self.hub, self.storage = hub, storage
        self.backend = plant.kind
        self.controller = DigitalController(rig, ZeroVoltage(), params)
        self.mode = "off"
        self.state = State.IDLE
        self.created_at = time.time()
        self.events: deque[dict[str, Any]] = deque(maxlen=100)
        self.liveness_timeout_s = liveness_timeout_s
        self.recording_default_s = recording_default_s
        self.operator_sockets = 0
        self.last_heartbeat = time.monotonic()
        self.last_activity = time.monotonic()
        self.t_s = 0.0
        self.recording: dict[str, Any] | None = None
        self.lag_s = 0.0
        self._lock = threading.RLock()
        self._commands: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._operator_lost = False
        self._saturating = False
        self._per_message = max(1, round(plant.sample_rate_hz / stream_rate_hz))
        self._decimate = max(1, round(plant.sample_rate_hz / STREAM_SAMPLES_HZ))
        self._thread = threading.Thread(target=self._run, name=f"gantry-loop-{sid}", daemon=True)
        self._thread.start()

    # ---- state machine ----------------------------------------------------------------------

    def _to(self, new: State) -> None:
        with self._lock:
            if new == self.state:
                return
            if new not in TRANSITIONS[self.state]:
                raise SessionStateError(f"session {self.id} cannot go from {self.state.value} to {new.value}")
            self.state = new
        self.hub.publish_threadsafe({"type": "state", **self.describe()})

    def _event(self, kind: str, detail: str = "", **extra: Any) -> None:
        ev = {"type": "event", "kind": kind, "t_s": self.t_s, "detail": detail, **extra}
        self.events.append(ev)
        self.hub.publish_threadsafe(ev)

    def _trip(self, kind: str, detail: str) -> None:
        """Motor off now (called in the loop thread), record why, and wait for a reset."""
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        self._event(kind, detail)
        if self.state in (State.IDLE, State.RUNNING):
            self._to(State.TRIPPED)

    def describe(self) -> dict[str, Any]:
        c = self.controller.controller
        return {"id": self.id, "backend": self.backend, "state": self.state.value, "mode": self.mode,
                "t_s": self.t_s, "sample_rate_hz": self.plant.sample_rate_hz, "v_max": self.rig.v_max,
                "x_max_m": self.rig.x_max_m, "operator_connected": self.operator_sockets > 0,
                "observers": self.hub.count, "controller": controller_dict(c),
                "recording": dict(self.recording) if self.recording else None,
                "created_at": self.created_at, "lag_s": self.lag_s}

    # ---- liveness ----------------------------------------------------------------------------

    def heartbeat(self) -> None:
        self.last_heartbeat = self.last_activity = time.monotonic()

    def operator_connected(self) -> None:
        with self._lock:
            self.operator_sockets += 1
            self._operator_lost = False
        self.heartbeat()

    def operator_disconnected(self) -> None:
        with self._lock:
            self.operator_sockets -= 1
            if self.operator_sockets == 0:
                self._operator_lost = True  # the loop trips at once if the motor is driven

    def _operator_alive(self, now: float) -> bool:
        if self._operator_lost:
            return False
        return self.operator_sockets > 0 or now - self.last_heartbeat <= self.liveness_timeout_s

    # ---- commands (server threads) -----------------------------------------------------------

    def command(self, cmd: dict[str, Any]) -> dict[str, Any]:
        """Validate, predict if needed, then hand to the loop. Raises 409 / 422."""
        kind = cmd["type"]
        with self._lock:
            if kind not in ALLOWED[self.state]:
                hint = " (send a reset first)" if self.state is State.TRIPPED else ""
                raise SessionStateError(f"'{kind}' is not allowed while the session is {self.state.value}{hint}")
        self.heartbeat()
        self._operator_lost = False
        warnings: list[str] = []
        if kind == "tap" and not hasattr(self.plant, "tap"):
            raise unprocessable("type", "a real pendulum is tapped by hand; 'tap' is for the digital twin")
        if kind == "release" and not hasattr(self.plant, "release"):
            raise unprocessable("type", "on the real rig, hold the pendulum at an angle and let go ('free_swing')")
        if kind in ("regulate", "track"):
            spec: ControllerSpec = (Regulator(tuple(cmd["K"])) if kind == "regulate"
                                    else IntegralTracker(tuple(cmd["K"]), cmd["target_m"]))
            warnings = self._predict(spec)
            self._apply(lambda: self._drive(kind, spec))
        elif kind == "sine":
            self._apply(lambda: self._drive("sine", SineVoltage(cmd["amplitude_v"], cmd["omega_rad_s"], self.t_s)))
        elif kind in ("free_swing", "release"):
            def swing() -> None:
                self._drive("free_swing", ZeroVoltage(), driven=False)
                if hasattr(self.plant, "hold_cart"):
                    self.plant.hold_cart(True)
                if kind == "release":
                    self.plant.release(math.radians(cmd["alpha0_deg"]))  # type: ignore[attr-defined]
            self._apply(swing)
        elif kind == "tap":
            self._apply(lambda: self.plant.tap(cmd["alpha_dot_rad_s"]))  # type: ignore[attr-defined]
        elif kind == "stop":
            self._apply(self._motor_off)
        elif kind == "reset":
            self._apply(self._reset)
        elif kind == "record":
            self._apply(lambda: self._record(cmd.get("label") or "recording", cmd.get("duration_s")))
        elif kind == "record_stop":
            self._apply(self._record_stop)
        return {"accepted": kind, "warnings": warnings, "session": self.describe()}

    def _apply(self, fn: Callable[[], None], timeout_s: float = 2.0) -> None:
        """Run fn in the loop thread between two samples, and wait until it has run."""
        done = threading.Event()
        error: list[BaseException] = []

        def wrapped() -> None:
            try:
                fn()
            except BaseException as exc:  # handed back to the caller's thread
                error.append(exc)
            finally:
                done.set()

        self._commands.put(wrapped)
        if not done.wait(timeout_s):
            raise SessionStateError("the control loop did not take the command in time")
        if error:
            raise error[0]

    def _predict(self, spec: ControllerSpec) -> list[str]:
        """The twin's prediction of a law from the present state: refuse a crash, warn of saturation."""
        if hasattr(self.plant, "state"):
            x0 = self.plant.state()
        else:
            xd, ad = self.controller.velocity_estimates
            x0 = (self._last[1], self._last[2], xd, ad)
        r = simulate(spec, Scenario(10.0, initial_state=x0), self.params, self.rig, output_rate_hz=50.0)
        bad = [e for e in r.events if e.kind in ("x_limit", "end_stop")]
        if bad:
            what = "; ".join(f"{e.kind.replace('_', ' ')} at {e.t_s:.2f} s ({e.detail})" for e in bad)
            raise unprocessable("K", f"refused: the twin predicts that these gains, from the present state, give {what}")
        return [f"the twin predicts voltage saturation from {e.t_s:.2f} s ({e.detail})"
                for e in r.events if e.kind == "voltage_saturation"]

    # ---- applied in the loop thread ----------------------------------------------------------

    def _drive(self, mode: str, spec: ControllerSpec, driven: bool = True) -> None:
        if hasattr(self.plant, "hold_cart"):
            self.plant.hold_cart(False)
        self.controller.set_controller(spec)
        self.mode = mode
        self._to(State.RUNNING if driven else State.IDLE)
        self.hub.publish_threadsafe({"type": "state", **self.describe()})

    def _motor_off(self) -> None:
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        if self.state is State.RUNNING:
            self._to(State.IDLE)
        self.hub.publish_threadsafe({"type": "state", **self.describe()})

    def _reset(self) -> None:
        self.controller.reset_trip()
        if hasattr(self.plant, "hold_cart"):
            self.plant.hold_cart(False)
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        self._to(State.IDLE)
        self.hub.publish_threadsafe({"type": "state", **self.describe()})

    def _record(self, label: str, duration_s: float | None) -> None:
        if self.recording:
            self._record_stop()
        duration = float(duration_s or self.recording_default_s)
        rid = self.storage.start_recording(self.id, label, self.backend, self.plant.sample_rate_hz, self.t_s,
                                           controller_dict(self.controller.controller) | {"mode": self.mode})
        self.recording = {"id": rid, "label": label, "t_start_s": self.t_s, "t_end_s": self.t_s + duration}
        self.hub.publish_threadsafe({"type": "recording", "state": "started", **self.recording})

    def _record_stop(self) -> None:
        if not self.recording:
            return
        rec, self.recording = self.recording, None
        end = min(self.t_s, rec["t_end_s"])
        self.storage.stop_recording(rec["id"], end)
        self.hub.publish_threadsafe({"type": "recording", "state": "stopped", **rec, "t_end_s": end})

    # ---- the loop ---------------------------------------------------------------------------

    def _run(self) -> None:
        n, dec = self._per_message, self._decimate
        buf = np.zeros((n, 4))
        self._last = (0.0, 0.0, 0.0, 0.0)
        i = 0
        plant, ctrl, vmax = self.plant, self.controller, self.rig.v_max
        try:
            while not self._stop.is_set():
                s = plant.read()
                self.t_s = s.t_s
                while not self._commands.empty():
                    self._commands.get_nowait()()
                v_cmd, v = ctrl.step(s.x_m, s.alpha_rad, s.t_s)
                if self.state is State.RUNNING:
                    if ctrl.tripped:
                        v = 0.0
                        self._trip("x_limit", f"cart at {s.x_m:+.3f} m: X_MAX +/-{self.rig.x_max_m:g} m (or the coasting "
                                              "cart would cross it); motor cut to 0 V")
                    elif not self._operator_alive(time.monotonic()):
                        v = 0.0
                        self._trip("operator_lost", "the operator's connection was lost while the motor was driven")
                    elif abs(v_cmd) > vmax and not self._saturating:
                        self._event("voltage_saturation", f"command {v_cmd:+.2f} V clamped to +/-{vmax:g} V")
                    self._saturating = abs(v_cmd) > vmax
                else:
                    v = 0.0
                plant.write(v)
                hit = getattr(plant, "end_stop", 0)
                if hit:
                    plant.end_stop = 0  # type: ignore[attr-defined]
                    self._trip("end_stop", "right" if hit > 0 else "left")
                self._last = (s.t_s, s.x_m, s.alpha_rad, v)
                buf[i] = self._last
                i += 1
                if i == n:
                    i = 0
                    self._flush(buf, dec)
                if self.recording and s.t_s >= self.recording["t_end_s"]:
                    self._record_stop()
        except PlantError as exc:
            kind = "watchdog" if "watchdog" in str(exc) else "plant_error"
            self._trip(kind, str(exc))
            log.error("session %s: %s", self.id, exc)
        except Exception:  # the motor must go off whatever happened
            log.exception("session %s: control loop failed", self.id)
            self._trip("plant_error", "the control loop failed; motor off")
        finally:
            self._safe_off()
            if i:
                self._flush(buf[:i], dec)

    def _flush(self, rows: np.ndarray, dec: int) -> None:
        self.storage.put_samples(self.id, rows.copy())
        if hasattr(self.plant, "lag_s"):
            self.lag_s = float(self.plant.lag_s)
        d = rows[::dec]
        self.hub.publish_threadsafe({"type": "samples", "t_s": d[:, 0].tolist(), "x_m": d[:, 1].tolist(),
                                     "alpha_rad": d[:, 2].tolist(), "voltage_v": d[:, 3].tolist(),
                                     "wall_time_s": time.time()})

    def _safe_off(self) -> None:
        try:
            self.plant.write(0.0)
        except Exception:
            log.exception("session %s: could not write 0 V", self.id)
        finally:
            self.plant.close()

    def close(self) -> None:
        """Motor off first, then stop the loop and close the plant."""
        if self.state is State.CLOSED:
            return
        if self._thread.is_alive():
            try:
                self._apply(self._motor_off, timeout_s=1.0)
                self._apply(self._record_stop, timeout_s=1.0)
            except SessionStateError:
                pass
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            self.state = State.CLOSED
        self.hub.publish_threadsafe({"type": "state", **self.describe()})


def controller_dict(c: ControllerSpec) -> dict[str, Any]:
    if isinstance(c, Regulator):
        return {"type": "regulate", "K": list(c.K)}
    if isinstance(c, IntegralTracker):
        return {"type": "track", "K": list(c.K), "target_m": c.target_m}
    if isinstance(c, SineVoltage):
        return {"type": "sine", "amplitude_v": c.amplitude_v, "omega_rad_s": c.omega_rad_s}
    return {"type": "off"}
