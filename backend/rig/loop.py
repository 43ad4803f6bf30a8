"""One session on one rig, inside the rig process: the 1 kHz loop and what it applies between two samples.

The loop takes commands between two samples (``mailbox``), each vetted first (``vetting``: the table of
commands, against the state machine of ``states`` and the envelope). A command that the loop has not taken
by its deadline is cancelled, never run later: the answer the server gives is the truth. The loop never
touches storage or a socket: samples go to the outbox, which drops (and the loop marks a gap) rather than
wait. ``watch`` says whether the server and the operator are there; ``hold`` lets the twin wait for them.
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from gantry_core import GantryParams
from gantry_core.twin import (
    ControllerSpec,
    DigitalController,
    IntegralTracker,
    Regulator,
    RigConfig,
    ZeroVoltage,
)
from gantry_core.twin.shadow import ShadowTwin

from ..clock import REAL, Clock
from ..plants import Capabilities, Plant, PlantError
from . import balance as bal
from . import envelope as env
from .errors import Refused, state_error
from .hold import Holdable, OperatorHold, begin_hold, holding
from .mailbox import Mailbox
from .outbox import Outbox
from .states import TRANSITIONS, State
from .telemetry import Telemetry
from .vetting import controller_dict, vet
from .watch import Liveness, ServerWatch, raise_this_thread, trip_detail

log = logging.getLogger("gantry.rig")


COMMAND_DEADLINE_S = 1.5  # the server waits 2 s: what the loop has not taken by 1.5 s is cancelled


class RigSession:
    """Owns a plant and runs its loop thread; ``command`` is called from the rig process's worker threads."""

    def __init__(self, sid: str, plant: Plant, rig: RigConfig, params: GantryParams, out: Outbox,
                 server: ServerWatch, stream_rate_hz: float, liveness_timeout_s: float, clock: Clock = REAL,
                 imperfection: dict[str, Any] | None = None, kind: str = "ip02_spg", ahead: bool = True) -> None:
        self.kind = kind  # the rig's make-up: "ip02_spg" (the gantry's hanging pendulum) or "ip02_sip" (inverted)
        self.ahead = ahead  # the loop's thread at the rig's priority (Settings.twin_priority: a twin's may not be)
        self.clock = clock  # the liveness's (the operator's heartbeats, the server's); the loop is paced by its plant
        self.id, self.plant, self.rig, self.params, self.out, self.server = sid, plant, rig, params, out, server
        self.backend = plant.kind
        self.caps = Capabilities.of(plant)  # what this plant can do beyond the protocol, checked once
        self.controller = DigitalController(rig, ZeroVoltage(), params)
        self.mode = "off"
        self.state = State.IDLE
        self.t_s = 0.0
        self.tap_limit_rad_s = 0.0
        self.recording: dict[str, Any] | None = None
        self.events: deque[dict[str, Any]] = deque(maxlen=100)
        self.live = Liveness(liveness_timeout_s, clock.now())
        self.stall = env.StallWatch()
        self._lock = threading.RLock()
        self._commands = Mailbox()
        self._stop = threading.Event()
        self._saturating = False
        self._per_message = max(1, round(plant.sample_rate_hz / stream_rate_hz))
        self._last = (0.0, 0.0, 0.0, 0.0)
        self.telemetry = Telemetry(sid, out, server, self.publish)
        self._snapshots = itertools.count(1)  # each describe() is numbered: the server keeps only the newest
        self._tls = threading.local()
        self.rest = env.RestWatch(plant.sample_rate_hz)  # the cart at its centre target and at rest
        self._engaged_told = False  # a balance's engagement told (its event and state), once per balance
        # a board takes no law until the server says it passed commissioning (the twin is always ready)
        self.commissioned = plant.kind != "quanser"
        self.pulse_end_s: float | None = None
        self._then: IntegralTracker | None = None  # the centring that follows a slow move back into the window
        # a crane move's later steps: (sample time s, the cart loop to that reference), applied to the sample while
        # the mode is "move" (every other mode, a trip or a stop leaves them inert, and the next drive drops them)
        self._steps: deque[tuple[float, Regulator]] = deque()
        # while a law runs: the model fed with the same volts beside the rig (its residual on the stream)
        self.shadow = ShadowTwin(params, rig)
        self.shadow_trip = False  # trip (not only tell) on a residual beyond the bounds
        # the twin holds for a lost operator instead of tripping (backend.rig.hold); a board never does
        self.hold = OperatorHold(clock=clock) if plant.kind == "sim" and isinstance(plant, Holdable) else None
        self.imperfection = imperfection  # how this twin differs from its model (seed, spreads), None: it does not
        self._thread = threading.Thread(target=self._run, name=f"gantry-loop-{sid}", daemon=True)
        self._thread.start()

    # ---- state machine and messages ---------------------------------------------------------

    def publish(self, msg: dict[str, Any]) -> None:
        self.out.control({"sid": self.id, **msg})

    def _to(self, new: State) -> None:
        with self._lock:
            if new == self.state:
                return
            if new not in TRANSITIONS[self.state]:
                raise state_error(f"session {self.id} cannot go from {self.state.value} to {new.value}")
            self.state = new
        self.publish({"type": "state", **self.describe()})

    def _event(self, kind: str, detail: str = "", **extra: Any) -> None:
        ev = {"type": "event", "kind": kind, "t_s": self.t_s, "detail": detail, **extra}
        self.events.append(ev)
        self.publish(ev)

    def _trip(self, kind: str, detail: str) -> None:
        """Motor off now (called in the loop thread), record why, and wait for a reset."""
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        self._then = None
        self.tap_limit_rad_s = 0.0
        self._event(kind, detail)
        if self.state in (State.IDLE, State.RUNNING):
            self._to(State.TRIPPED)

    def describe(self) -> dict[str, Any]:
        lo, hi = self.rig.window_m
        return {"seq": next(self._snapshots), "id": self.id, "backend": self.backend, "state": self.state.value,
                "mode": self.mode,
                "t_s": self.t_s, "sample_rate_hz": self.plant.sample_rate_hz, "v_max": self.rig.v_max,
                "x_max_m": self.rig.x_max_m, "window_m": [lo, hi], "stops_m": list(self.rig.stops_m),
                "tap_limit_rad_s": self.tap_limit_rad_s,
                "controller": controller_dict(self.controller.controller),
                "recording": dict(self.recording) if self.recording else None,
                **self.telemetry.describe(), "commissioned": self.commissioned,
                "lockstep": bool(getattr(self.plant, "lockstep", False)),
                "hold": self.hold.describe() if self.hold is not None else None, "imperfection": self.imperfection,
                "kind": self.kind,
                **(bal.describe_sip(self.present_state()[1], self.controller.engaged_at_m,
                                    self.caps.held_up)
                   if self.kind == "ip02_sip" else {})}

    # ---- liveness (rig process's reader thread) ----------------------------------------------

    def operator_beat(self, lease_s: float = 0.0) -> None:
        """A sign of the operator; lease_s (the twin only, at most LEASE_MAX_S) excuses their absence for that
        long: an unattended run on the twin, whose server may be too loaded to beat every 0.5 s. The rig decides
        whether to honour a lease, never the server: a real motor always needs its operator."""
        self.live.beat(self.clock.now(), lease_s if self.backend == "sim" else 0.0)

    def operator_gone(self) -> None:
        self.live.socket_closed = True  # the loop trips at once if the motor is driven

    # ---- commands (worker threads) -----------------------------------------------------------

    def present_state(self) -> tuple[float, float, float, float]:
        if self.caps.state is not None:
            return self.caps.state.state()
        xd, ad = self.controller.velocity_estimates
        return (self._last[1], self._last[2], xd, ad)

    def command(self, cmd: dict[str, Any], deadline: float) -> dict[str, Any]:
        """Vet against the state machine and the envelope (``vetting.VET``), then hand to the loop; Refused(409 /
        422) otherwise."""
        self._tls.applied = {}
        v = vet(self, cmd)
        if v.action is not None:
            self._apply(v.action, deadline + v.extra_s)
        applied = self._tls.applied if not v.reply else {}  # a reply of its own says what it found instead
        return {"accepted": cmd["type"], "warnings": v.warnings, "session": self.describe(), **v.reply, **applied}

    def loop_alive(self) -> bool:
        return self._thread.is_alive()

    def _apply(self, fn: Callable[[], None], deadline: float) -> None:
        """Run fn in the loop thread between two samples (the mailbox: cancelled, never run later, if not taken
        by the deadline). The sample it took effect at and the state just after it come back with the reply (a
        run's exact stimulus: a tap changes the velocity at that sample, a sine starts at 0 V there)."""
        if not self._thread.is_alive():  # the loop has ended (its plant failed): nothing to race with, and no
            fn()                         # one to take it; only a stop or a record_stop gets here (see vetting)
            return
        # per calling thread: two commands at once each get their own sample
        self._tls.applied = self._commands.send(
            fn, deadline, lambda: {"t_applied_s": self.t_s, "state_applied": list(self.present_state())})

    # ---- applied in the loop thread ----------------------------------------------------------

    def drive(self, mode: str, spec: ControllerSpec, driven: bool = True, tap_limit: float = 0.0,
               window_guard: bool = True, then: IntegralTracker | None = None,
               steps: list[tuple[float, Regulator]] | None = None) -> None:
        self.rest.reset()
        self._engaged_told = False
        self._steps = deque((self.t_s + t, law) for t, law in steps or ())  # from this sample
        if self.caps.hold_cart is not None:
            self.caps.hold_cart.hold_cart(False)
        # a latch set while the motor was off (the cart coasting out) says nothing of this law, vetted from now
        self.controller.rearm(window_guard)
        self._then = then
        self.controller.set_controller(spec, x_m=self._last[1])  # the last measured position
        if mode in ("regulate", "track", "move"):
            self.shadow.start(self.present_state())
        else:
            self.shadow.stop()
        self.mode = mode
        self.tap_limit_rad_s = tap_limit
        self._to(State.RUNNING if driven else State.IDLE)
        self.publish({"type": "state", **self.describe()})

    def motor_off(self) -> None:
        if self.mode == "free_swing" and self.caps.hold_cart is not None:
            self.caps.hold_cart.hold_cart(False)  # the free swing is over: let go of the cart
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        self._then = None
        self.tap_limit_rad_s = 0.0  # with the motor off the room is worked out at each tap, from the cart's path
        if self.state is State.RUNNING:
            self._to(State.IDLE)
        self.publish({"type": "state", **self.describe()})

    def reset(self) -> None:
        self.controller.reset_trip()
        self.controller.rearm()
        self._then = None
        self.tap_limit_rad_s = 0.0
        if self.caps.hold_cart is not None:
            self.caps.hold_cart.hold_cart(False)
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        self._to(State.IDLE)
        self.publish({"type": "state", **self.describe()})

    def record(self, label: str, duration_s: float | None, pre_s: float, plan: dict[str, Any] | None = None) -> None:
        if self.recording:
            self.record_stop()
        start = max(0.0, self.t_s - pre_s)
        self.recording = {"id": uuid.uuid4().hex[:12], "label": label, "t_start_s": start,
                          "t_end_s": self.t_s + float(duration_s or 30.0), "backend": self.backend,
                          "sample_rate_hz": self.plant.sample_rate_hz,
                          "controller": controller_dict(self.controller.controller) | {"mode": self.mode},
                          "plan": plan}
        self.publish({"type": "recording", "state": "started", **self.recording})

    def record_stop(self) -> None:
        if not self.recording:
            return
        rec, self.recording = self.recording, None
        self.publish({"type": "recording", "state": "stopped", **rec, "t_end_s": min(self.t_s, rec["t_end_s"])})

    # ---- the loop ---------------------------------------------------------------------------

    def _guard(self) -> str:
        """Why the motor must stop now ('' if it may be driven): the envelope, checked every sample."""
        ctrl = self.controller
        if ctrl.tripped:
            return ctrl.trip_kind
        now = self.clock.now()
        if self.live.lost(now):
            return "operator_lost"
        if self.server.lost(now):
            return "server_lost"
        return ""

    def _run(self) -> None:
        if self.ahead:
            raise_this_thread()
        n = self._per_message
        buf = np.zeros((n, 4))
        i = 0
        plant, ctrl, vmax = self.plant, self.controller, self.rig.v_max
        tel, t_wall0 = self.telemetry, 0.0
        speed, stops = float(getattr(plant, "speed", 1.0)), self.caps.end_stops  # the twin's pace; its stops
        try:
            while not self._stop.is_set():
                if self.hold is not None and self.hold.held:
                    t_wall0 += holding(self)  # the pause is no lateness
                    continue
                s = plant.read()
                now = time.monotonic()
                if tel.samples == 0:
                    t_wall0 = now - s.t_s / speed
                tel.note(now - t_wall0 - s.t_s / speed)  # behind the sample's due time
                self.t_s = s.t_s
                self._commands.run_pending()
                if self._steps and self.mode == "move" and s.t_s >= self._steps[0][0] - 1e-9:
                    ctrl.set_controller(self._steps.popleft()[1])  # the move's next reference, to the sample
                if self.mode == "pulse" and self.pulse_end_s is not None and s.t_s >= self.pulse_end_s:
                    self.pulse_end_s = None
                    self.motor_off()  # the rig ends its own pulses, to the sample
                v_cmd, v = ctrl.step(s.x_m, s.alpha_rad, s.t_s)
                if self.mode == "balance" and not self._engaged_told and ctrl.engaged:
                    self._engaged_told = True  # the armed balance took the pendulum: told, and the state with it
                    self._event("balance_engaged", f"within {bal.ENGAGE_DEG:g} deg of upright "
                                                   f"({math.degrees(bal.from_upright(s.alpha_rad)):+.1f} deg): "
                                                   f"holding the cart at {ctrl.engaged_at_m:+.3f} m")
                    self.publish({"type": "state", **self.describe()})
                if self.state is State.RUNNING:
                    why = self._guard()
                    if why == "operator_lost" and self.hold is not None:
                        begin_hold(self)  # this sample is applied as ever; the clock stops after it
                        why = ""
                    if why:
                        v = 0.0
                        now = self.clock.now()
                        self._trip(why, trip_detail(why, s.x_m, v_cmd, self.rig, self.live.lost(now), self.server.lost(now)))
                    else:
                        if abs(v_cmd) > vmax and not self._saturating:
                            self._event("voltage_saturation", f"command {v_cmd:+.2f} V clamped to +/-{vmax:g} V")
                        self._saturating = abs(v_cmd) > vmax
                        stalled = self.stall.update(s.t_s, s.x_m, v)
                        if stalled:
                            v = 0.0
                            self._trip("stall", stalled)
                        elif self.mode == "centre" and self._centred(s.x_m):
                            if self._then is not None:  # back inside the window: on to the target
                                self._back_in(s.x_m)
                            else:
                                self.motor_off()
                                self._event("centred", f"the cart is at {s.x_m:+.3f} m and at rest; motor off")
                                v = 0.0
                else:
                    v = 0.0
                if not math.isfinite(v) or abs(v) > vmax:  # belt and braces: never more than v_max, never NaN
                    v = 0.0
                if self.shadow.active:
                    if self.state is State.RUNNING:
                        self._shadowed(s.t_s, s.x_m, s.alpha_rad, v)
                    else:
                        self.shadow.stop()
                plant.write(v)
                hit = stops.end_stop if stops is not None else 0
                if hit:
                    stops.end_stop = 0  # type: ignore[union-attr]
                    if self.state is not State.TRIPPED or self.events[-1]["kind"] != "end_stop":
                        self._trip("end_stop", "right" if hit > 0 else "left")  # once, not every pinned sample
                self._last = (s.t_s, s.x_m, s.alpha_rad, v)
                buf[i] = self._last
                i += 1
                if i == n or (i and self.hold is not None and self.hold.held):  # all of it out before a hold
                    tel.flush(buf[:i], self.plant, self.shadow)
                    i = 0
                if self.recording and s.t_s >= self.recording["t_end_s"]:
                    self.record_stop()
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
                tel.flush(buf[:i], self.plant, self.shadow)

    def _back_in(self, x_m: float) -> None:
        """The slow move back is done (inside the window, at rest): the window's guard on, and on to the target."""
        then, self._then = self._then, None
        if then is None:
            return
        self.controller.rearm()
        self.controller.set_controller(then, x_m=x_m)
        self.rest.reset()
        self._event("back_in_window", f"the cart is at {x_m:+.3f} m, inside {env.window_text(self.rig)}, at rest; "
                                      f"on to {then.target_m:+.3f} m")
        self.publish({"type": "state", **self.describe()})

    def _shadowed(self, t_s: float, x_m: float, alpha_rad: float, v: float) -> None:
        detail = self.shadow.alarm(t_s, *self.shadow.step(x_m, alpha_rad, v, self.present_state))
        if detail:
            (self._trip if self.shadow_trip else self._event)("shadow_residual", detail)

    def _centred(self, x_m: float) -> bool:
        law = self.controller.controller
        target = law.target_m if isinstance(law, IntegralTracker) else env.centre_target(self.rig)
        return self.rest.update(x_m - target, *self.controller.velocity_estimates)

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
                self._apply(self.motor_off, time.monotonic() + 1.0)
                self._apply(self.record_stop, time.monotonic() + 1.0)
            except Refused:
                pass
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            self.state = State.CLOSED
        self.publish({"type": "state", **self.describe()})
