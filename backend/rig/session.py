"""One session on one rig, inside the rig process: the 1 kHz loop, the state machine as data, the envelope.

The loop takes commands between two samples. A command that the loop has not
taken by its deadline is cancelled, never run later: the answer the server
gives is the truth. The loop never touches storage or a socket: samples go to
the outbox, which drops (and the loop marks a gap) rather than wait.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import os
import queue
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from gantry_core import GantryParams
from gantry_core.commission import LATE_MS
from gantry_core.twin import (
    Balance,
    ConstantVoltage,
    ControllerSpec,
    DigitalController,
    IntegralTracker,
    Regulator,
    RigConfig,
    SineVoltage,
    ZeroVoltage,
)
from gantry_core.twin.shadow import ShadowTwin

from ..clock import REAL, Clock
from ..plants import Plant, PlantError
from . import balance as bal
from . import envelope as env
from .errors import Refused, state_error, unprocessable
from .hold import Holdable, OperatorHold
from .outbox import Outbox

log = logging.getLogger("gantry.rig")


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
DRIVE = frozenset({"free_swing", "release", "sine", "regulate", "track", "move", "tap", "centre", "pulse", "balance",
                   "raise"})
ALLOWED: dict[State, frozenset[str]] = {
    State.IDLE: DRIVE | {"stop", "reset", "record", "record_stop", "watchdog_test", "commissioned"},
    State.RUNNING: DRIVE | {"stop", "reset", "record", "record_stop", "commissioned"},
    State.TRIPPED: frozenset({"stop", "reset", "record", "record_stop", "commissioned"}),
    State.CLOSED: frozenset(),
}
# what a board takes before it has passed commissioning: open-loop pulses (bounded here) and motor off; a law
# (or a centring, or a sine) on a rig whose motor or encoder is wired the other way drives the cart into a stop
BEFORE_COMMISSIONING = frozenset({"pulse", "free_swing", "stop", "reset", "record", "record_stop", "watchdog_test",
                                  "commissioned"})
LATE_S = LATE_MS / 1e3  # a sample handled more than this after its due time counts as late (commissioning)
COMMAND_DEADLINE_S = 1.5  # the server waits 2 s: what the loop has not taken by 1.5 s is cancelled


class ServerWatch:
    """Is the web server there? The loops stop a driven motor the sample after it is not.

    Three ways to tell, fastest first: its channel closed (it died: at once); its process stopped
    (frozen by SIGSTOP, a debugger, a suspended VM: seen within 5 ms from the OS's process table, on
    Linux); its heartbeats (every 10 ms) silent for ``timeout_s`` (hung while running). The last is
    deliberately generous: a server at full load can leave its heartbeat thread without the GIL for
    a quarter of a second (measured, benchmarks/safety.py), and a hung event loop also silences the
    operator's heartbeats, which stop the motor after 0.5 s.
    """

    def __init__(self, timeout_s: float, pid: int | None = None, clock: Clock = REAL) -> None:
        self.timeout_s = timeout_s
        self._clock = clock
        self.last = clock.now()
        self.gone = ""
        self.frozen = ""
        self.max_gap_s = 0.0  # the longest silence so far (reported with the loop's lateness)
        self._stat = f"/proc/{pid}/stat" if pid else ""
        if self._stat and os.path.exists(self._stat):  # Linux; elsewhere the channel and the heartbeat tell
            threading.Thread(target=self._watch_process, name="gantry-rig-server-watch", daemon=True).start()

    def _watch_process(self) -> None:
        while not self.gone:
            try:
                with open(self._stat) as f:
                    state = f.read().rsplit(")", 1)[1].split()[0]
            except (OSError, IndexError):
                state = "X"
            self.frozen = "" if state not in "TtZX" else (
                "the web server's process is stopped (frozen)" if state in "Tt" else "the web server's process is gone")
            time.sleep(0.005)

    def beat(self) -> None:
        now = self._clock.now()
        self.max_gap_s = max(self.max_gap_s, now - self.last)
        self.last = now

    def lost(self, now: float) -> str:
        if self.gone or self.frozen:
            return self.gone or self.frozen
        if now - self.last > self.timeout_s:
            return f"the web server has not spoken for {1000 * (now - self.last):.0f} ms"
        return ""


@dataclass
class Liveness:
    timeout_s: float
    last_s: float
    socket_closed: bool = False
    lease_until_s: float = 0.0  # an unattended run on the twin: the server stands in for the operator until then


LEASE_MAX_S = 5.0  # the longest an unattended twin run's lease reaches ahead (renewed every 0.2 s)


def raise_this_thread() -> None:
    """The loop's thread ahead of every other thread and process, where the OS lets us (on Linux nice is per
    thread). In a rig process it already has the process's -10; a session run in another process (the tests'
    in-process sessions on the board double) gets it too, or a busy machine starves the loop past the watchdog."""
    if hasattr(os, "setpriority"):
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)


class RigSession:
    """Owns a plant and runs its loop thread; ``command`` is called from the rig process's worker threads."""

    def __init__(self, sid: str, plant: Plant, rig: RigConfig, params: GantryParams, out: Outbox,
                 server: ServerWatch, stream_rate_hz: float, liveness_timeout_s: float, clock: Clock = REAL,
                 imperfection: dict[str, Any] | None = None, kind: str = "ip02_spg") -> None:
        self.kind = kind  # the rig's make-up: "ip02_spg" (the gantry's hanging pendulum) or "ip02_sip" (inverted)
        self.clock = clock  # the liveness's (the operator's heartbeats, the server's); the loop is paced by its plant
        self.id, self.plant, self.rig, self.params, self.out, self.server = sid, plant, rig, params, out, server
        self.backend = plant.kind
        self.controller = DigitalController(rig, ZeroVoltage(), params)
        self.mode = "off"
        self.state = State.IDLE
        self.t_s = 0.0
        self.lag_s = 0.0
        self.tap_limit_rad_s = 0.0
        self.recording: dict[str, Any] | None = None
        self.events: deque[dict[str, Any]] = deque(maxlen=100)
        self.live = Liveness(liveness_timeout_s, clock.now())
        self.stall = env.StallWatch()
        self._lock = threading.RLock()
        self._commands: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._saturating = False
        self._gap_from: float | None = None
        self._per_message = max(1, round(plant.sample_rate_hz / stream_rate_hz))
        self._last = (0.0, 0.0, 0.0, 0.0)
        self._late = np.zeros(10_000)  # lateness of the last 10 s of samples (1 kHz), s
        self._n_late = 0
        self.loop_stats: dict[str, float] = {}
        self._snapshots = itertools.count(1)  # each describe() is numbered: the server keeps only the newest
        self._tls = threading.local()
        self._still = 0  # samples the cart has been at its centre target and at rest
        self._engaged_told = False  # a balance's engagement told (its event and state), once per balance
        # a board takes no law until the server says it passed commissioning (the twin is always ready)
        self.commissioned = plant.kind != "quanser"
        self._pulse_end: float | None = None
        self._then: IntegralTracker | None = None  # the centring that follows a slow move back into the window
        # a crane move's later steps: (sample time s, the cart loop to that reference), applied to the sample while
        # the mode is "move" (every other mode, a trip or a stop leaves them inert, and the next drive drops them)
        self._steps: deque[tuple[float, Regulator]] = deque()
        self.n_late = 0  # samples handled more than LATE_S after their due time, since the session began
        # while a law runs: the model fed with the same volts beside the rig (its residual on the stream)
        self.shadow = ShadowTwin(params, rig)
        self.shadow_trip = False  # trip (not only tell) on a residual beyond the bounds
        # the twin holds for a lost operator instead of tripping (backend.rig.hold); a board never does
        self.hold = OperatorHold(clock=clock) if plant.kind == "sim" and isinstance(plant, Holdable) else None
        self.imperfection = imperfection  # how this twin differs from its model (seed, spreads), None: it does not
        self._thread = threading.Thread(target=self._run, name=f"gantry-loop-{sid}", daemon=True)
        self._thread.start()

    # ---- state machine and messages ---------------------------------------------------------

    def _publish(self, msg: dict[str, Any]) -> None:
        self.out.control({"sid": self.id, **msg})

    def _to(self, new: State) -> None:
        with self._lock:
            if new == self.state:
                return
            if new not in TRANSITIONS[self.state]:
                raise state_error(f"session {self.id} cannot go from {self.state.value} to {new.value}")
            self.state = new
        self._publish({"type": "state", **self.describe()})

    def _event(self, kind: str, detail: str = "", **extra: Any) -> None:
        ev = {"type": "event", "kind": kind, "t_s": self.t_s, "detail": detail, **extra}
        self.events.append(ev)
        self._publish(ev)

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
                "recording": dict(self.recording) if self.recording else None, "lag_s": self.lag_s,
                "loop": self.loop_stats, "commissioned": self.commissioned,
                "samples": self._n_late, "samples_late": self.n_late,
                "lockstep": bool(getattr(self.plant, "lockstep", False)),
                "hold": self.hold.describe() if self.hold is not None else None, "imperfection": self.imperfection,
                "kind": self.kind,
                **(bal.describe_sip(self.present_state()[1], self.controller.engaged_at_m,
                                    bool(getattr(self.plant, "held_up", False)))
                   if self.kind == "ip02_sip" else {})}

    # ---- liveness (rig process's reader thread) ----------------------------------------------

    def operator_beat(self, lease_s: float = 0.0) -> None:
        """A sign of the operator; lease_s (the twin only, at most LEASE_MAX_S) excuses their absence for that
        long: an unattended run on the twin, whose server may be too loaded to beat every 0.5 s. The rig decides
        whether to honour a lease, never the server: a real motor always needs its operator."""
        now = self.clock.now()
        self.live.last_s = now
        self.live.socket_closed = False
        if lease_s > 0 and self.backend == "sim":
            self.live.lease_until_s = now + min(float(lease_s), LEASE_MAX_S)

    def operator_gone(self) -> None:
        self.live.socket_closed = True  # the loop trips at once if the motor is driven

    def _operator_lost(self, now: float) -> str:
        if now < self.live.lease_until_s:
            return ""
        if self.live.socket_closed:
            return "the operator's connection closed while the motor was driven"
        if now - self.live.last_s > self.live.timeout_s:
            return (f"no sign of the operator for {now - self.live.last_s:.2f} s "
                    f"(heartbeats are due every {self.live.timeout_s:g} s) while the motor was driven")
        return ""

    # ---- commands (worker threads) -----------------------------------------------------------

    def present_state(self) -> tuple[float, float, float, float]:
        if hasattr(self.plant, "state"):
            return self.plant.state()
        xd, ad = self.controller.velocity_estimates
        return (self._last[1], self._last[2], xd, ad)

    def command(self, cmd: dict[str, Any], deadline: float) -> dict[str, Any]:
        """Vet against the envelope, then hand to the loop; Refused(409 / 422) otherwise."""
        kind = cmd["type"]
        self._tls.applied = {}
        with self._lock:
            if kind not in ALLOWED[self.state]:
                hint = " (send a reset first)" if self.state is State.TRIPPED else ""
                raise state_error(f"'{kind}' is not allowed while the session is {self.state.value}{hint}")
        if not self._thread.is_alive() and kind not in ("stop", "record_stop"):
            # the plant failed (a board whose watchdog expired is closed): no reset brings this loop back
            last = next((e for e in reversed(self.events) if e["kind"] in ("watchdog", "plant_error")), None)
            why = f" ({last['detail']})" if last else ""
            raise state_error(f"the control loop has ended{why}: close this session and open a new one")
        if not self.commissioned and kind not in BEFORE_COMMISSIONING:
            raise state_error(f"'{kind}' is refused: this rig has not passed commissioning. Run the commissioning "
                              "check first (a run with plan 'commission': small open-loop pulses check the motor's "
                              "direction, the encoders and the watchdog); until it passes the rig takes only "
                              "pulses and motor off")
        if kind == "commissioned":  # from the server: the rig's stored commissioning result
            self.commissioned = bool(cmd.get("passed")) or self.backend != "quanser"
            return {"accepted": kind, "warnings": [], "session": self.describe()}
        self.operator_beat()
        warnings: list[str] = []
        x0 = self.present_state()
        bal.refuse_off_kind(kind, self.kind)
        if getattr(self.plant, "held_up", False):
            bal.refuse_while_held(kind)
        if self.kind == "ip02_sip":
            bal.refuse_gantry_law(kind, self.mode, x0[1])
        if kind == "tap" and not hasattr(self.plant, "tap"):
            raise unprocessable("type", "a real pendulum is tapped by hand; 'tap' is for the digital twin")
        if kind == "release" and not hasattr(self.plant, "release"):
            raise unprocessable("type", "on the real rig, hold the pendulum at an angle and let go ('free_swing')")
        if kind in ("regulate", "track"):
            # the regulator holds the cart where it is engaged (rounded to 1 mm), not at the start position
            spec: ControllerSpec = (Regulator(tuple(cmd["K"]), round(x0[0], 3)) if kind == "regulate"
                                    else IntegralTracker(tuple(cmd["K"]), cmd["target_m"]))
            if kind == "track":
                lo, hi = self.rig.window_m
                if not lo < cmd["target_m"] < hi:
                    raise unprocessable("target_m", f"the target must lie inside {env.window_text(self.rig)}, "
                                                    f"got {cmd['target_m']:g} m")
            warnings = env.vet_law(spec, x0, self.params, self.rig)  # type: ignore[arg-type]
            # on a board the tap is a student's finger: the same room must be there
            room = env.tap_room(spec, x0, self.params, self.rig)
            if kind == "regulate" and room < env.LAB_TAP_RAD_S:
                raise unprocessable("K", f"refused: from x_c {x0[0]:+.3f} m these gains leave room inside "
                                         f"{env.window_text(self.rig)} for taps of only +/-{room:.3g} rad/s, less "
                                         f"than the lab's pi/2 rad/s; {env.WAY_OUT}")
            if room < env.TAP_STEPS_RAD_S[0]:
                warnings.append(f"from here the travel window leaves room for taps up to +/-{room:.3g} rad/s")
            self._apply(lambda: self._drive(kind, spec, tap_limit=room), deadline)
        elif kind == "move":
            laws, warnings = env.vet_move(list(cmd["cart_gains"]), [(float(t), float(d)) for t, d in cmd["steps"]],
                                          x0, self.params, self.rig)
            self._apply(lambda: self._drive("move", laws[0][1], steps=laws[1:]), deadline)
        elif kind == "balance":
            balance, warnings = bal.vet_balance(list(cmd["K"]), x0, self.params, self.rig,
                                                hasattr(self.plant, "hold_up"))

            def engage() -> None:  # the law and the hand's letting go at the same sample (the twin)
                held = bool(getattr(self.plant, "held_up", False))
                self._drive("balance", balance)
                if held:  # let go at rest: the filters start there (they may still read the hand's move)
                    self.plant.hold_up(None)  # type: ignore[attr-defined]
                    self.controller.restart_filters()
            self._apply(engage, deadline)
        elif kind == "raise":
            if not hasattr(self.plant, "hold_up"):
                raise unprocessable("type", "on the real rig, bring the pendulum up by hand: an armed 'balance' "
                                            "engages when it is within the window of upright")
            up = bal.raise_angle(float(cmd["alpha_deg"]), self.mode)
            at = bal.slide_to(cmd.get("at_m"), self.rig)

            def hold() -> None:
                self.plant.hold_up(up, at)  # type: ignore[attr-defined]
                self.controller.restart_filters()  # the hand moved the rig in one sample: not a speed
                self._publish({"type": "state", **self.describe()})
            self._apply(hold, deadline)
        elif kind == "sine":
            env.vet_sine(cmd["amplitude_v"], cmd["omega_rad_s"], 0.0, x0, self.params, self.rig,
                         float(cmd.get("horizon_s") or env.SINE_HORIZON_S))
            self._apply(lambda: self._drive("sine", SineVoltage(cmd["amplitude_v"], cmd["omega_rad_s"], self.t_s)),
                        deadline)
        elif kind == "centre":
            first, then = env.vet_centre(x0, self.params, self.rig, cmd.get("to_m"))
            if then is not None:
                warnings.append(f"the cart is brought back inside {env.window_text(self.rig)} first, slowly "
                                f"(to {first.target_m:+.3f} m, the window's guard off, the end stops vetted)")
            self._apply(lambda: self._drive("centre", first, window_guard=then is None, then=then), deadline)
        elif kind in ("free_swing", "release"):
            def swing() -> None:
                self._drive("free_swing", ZeroVoltage(), driven=False)
                if hasattr(self.plant, "hold_cart"):
                    self.plant.hold_cart(True)
                if kind == "release":
                    self.plant.release(math.radians(cmd["alpha0_deg"]))  # type: ignore[attr-defined]
            self._apply(swing, deadline)
        elif kind == "tap" and self.mode == "move":
            raise unprocessable("alpha_dot_rad_s", "a move is under way: its path was vetted without a tap; tap "
                                                   "after it, or stop first")
        elif kind == "tap":
            tap = float(cmd["alpha_dot_rad_s"])
            law = bal.live_law(self.controller.controller, self.controller.engaged_at_m)
            held = self.mode == "free_swing" and hasattr(self.plant, "hold_cart")
            if self.mode not in ("regulate", "track"):
                # the motor off (the cart coasting, a pendulum swinging it) or an open-loop drive: the room is
                # the cart's predicted path from now, and the limit reported is this one
                self.tap_limit_rad_s = env.tap_room(law, x0, self.params, self.rig, held, bisect=True)
            if abs(tap) > self.tap_limit_rad_s:
                space = (f"room for taps up to +/-{self.tap_limit_rad_s:.3g} rad/s" if self.tap_limit_rad_s
                         else f"no room for a tap inside {env.window_text(self.rig)}")
                raise unprocessable("alpha_dot_rad_s", f"refused: from here (x_c {x0[0]:+.3f} m) the rig has "
                                                       f"{space}; {env.WAY_OUT}")
            env.vet_tap(law, tap, x0, self.params, self.rig, held)
            def tapped() -> None:
                self.plant.tap(tap)  # type: ignore[attr-defined]
                self.shadow.tap(tap)  # the twin's own tap is known: the shadow gets it too
            self._apply(tapped, deadline)
        elif kind == "pulse":
            v, d = float(cmd["voltage_v"]), float(cmd["duration_s"])
            env.vet_pulse(v, d, x0[0], self.rig)

            def pulse() -> None:
                self._drive("pulse", ConstantVoltage(v))
                self._pulse_end = self.t_s + d
            self._apply(pulse, deadline)
        elif kind == "watchdog_test":
            test = getattr(self.plant, "watchdog_test", None)
            if test is None:
                raise unprocessable("type", "the digital twin has no board watchdog to test")
            found: dict[str, Any] = {}
            self._apply(lambda: found.update(test()), deadline + 1.0)
            return {"accepted": kind, "warnings": [], "session": self.describe(), "watchdog": found}
        elif kind == "stop":
            self._apply(self._motor_off, deadline)
        elif kind == "reset":
            self._apply(self._reset, deadline)
        elif kind == "record":
            self._apply(lambda: self._record(cmd.get("label") or "recording", cmd.get("duration_s"),
                                             float(cmd.get("pre_s") or 0.0), cmd.get("plan")), deadline)
        elif kind == "record_stop":
            self._apply(self._record_stop, deadline)
        return {"accepted": kind, "warnings": warnings, "session": self.describe(), **self._tls.applied}

    def _apply(self, fn: Callable[[], None], deadline: float) -> None:
        """Run fn in the loop thread between two samples; cancelled (never run later) if not taken by deadline.

        The sample it took effect at and the state just after it come back with the reply (a run's exact
        stimulus: a tap changes the velocity at that sample, a sine starts at 0 V there)."""
        if not self._thread.is_alive():  # the loop has ended (its plant failed): nothing to race with, and no
            fn()                         # one to take it; only a stop or a record_stop gets here (see command)
            return
        done = threading.Event()
        gate = threading.Lock()
        status = {"taken": False, "cancelled": False}
        error: list[BaseException] = []
        got: dict[str, Any] = {}

        def wrapped() -> None:
            with gate:
                if status["cancelled"]:
                    return
                status["taken"] = True
            try:
                fn()
                got["t_applied_s"], got["state_applied"] = self.t_s, list(self.present_state())
            except BaseException as exc:  # handed back to the caller's thread
                error.append(exc)
            finally:
                done.set()

        self._commands.put(wrapped)
        if not done.wait(max(0.0, deadline - time.monotonic())):
            with gate:
                if not status["taken"]:
                    status["cancelled"] = True
                    raise state_error("the control loop did not take the command in time: it was not run")
            done.wait()
        if error:
            raise error[0]
        self._tls.applied = got  # per calling thread: two commands at once each get their own sample

    # ---- applied in the loop thread ----------------------------------------------------------

    def _drive(self, mode: str, spec: ControllerSpec, driven: bool = True, tap_limit: float = 0.0,
               window_guard: bool = True, then: IntegralTracker | None = None,
               steps: list[tuple[float, Regulator]] | None = None) -> None:
        self._still = 0
        self._engaged_told = False
        self._steps = deque((self.t_s + t, law) for t, law in steps or ())  # from this sample
        if hasattr(self.plant, "hold_cart"):
            self.plant.hold_cart(False)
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
        self._publish({"type": "state", **self.describe()})

    def _motor_off(self) -> None:
        if self.mode == "free_swing" and hasattr(self.plant, "hold_cart"):
            self.plant.hold_cart(False)  # the free swing is over: let go of the cart
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        self._then = None
        self.tap_limit_rad_s = 0.0  # with the motor off the room is worked out at each tap, from the cart's path
        if self.state is State.RUNNING:
            self._to(State.IDLE)
        self._publish({"type": "state", **self.describe()})

    def _reset(self) -> None:
        self.controller.reset_trip()
        self.controller.rearm()
        self._then = None
        self.tap_limit_rad_s = 0.0
        if hasattr(self.plant, "hold_cart"):
            self.plant.hold_cart(False)
        self.controller.set_controller(ZeroVoltage())
        self.mode = "off"
        self._to(State.IDLE)
        self._publish({"type": "state", **self.describe()})

    def _record(self, label: str, duration_s: float | None, pre_s: float, plan: dict[str, Any] | None = None) -> None:
        if self.recording:
            self._record_stop()
        start = max(0.0, self.t_s - pre_s)
        self.recording = {"id": uuid.uuid4().hex[:12], "label": label, "t_start_s": start,
                          "t_end_s": self.t_s + float(duration_s or 30.0), "backend": self.backend,
                          "sample_rate_hz": self.plant.sample_rate_hz,
                          "controller": controller_dict(self.controller.controller) | {"mode": self.mode},
                          "plan": plan}
        self._publish({"type": "recording", "state": "started", **self.recording})

    def _record_stop(self) -> None:
        if not self.recording:
            return
        rec, self.recording = self.recording, None
        self._publish({"type": "recording", "state": "stopped", **rec, "t_end_s": min(self.t_s, rec["t_end_s"])})

    # ---- the loop ---------------------------------------------------------------------------

    def _guard(self) -> str:
        """Why the motor must stop now ('' if it may be driven): the envelope, checked every sample."""
        ctrl = self.controller
        if ctrl.tripped:
            return ctrl.trip_kind
        now = self.clock.now()
        if self._operator_lost(now):
            return "operator_lost"
        if self.server.lost(now):
            return "server_lost"
        return ""

    def _run(self) -> None:
        raise_this_thread()
        n = self._per_message
        buf = np.zeros((n, 4))
        i = 0
        plant, ctrl, vmax = self.plant, self.controller, self.rig.v_max
        late, n_late, t_wall0 = self._late, len(self._late), 0.0
        speed = float(getattr(plant, "speed", 1.0))
        try:
            while not self._stop.is_set():
                if self.hold is not None and self.hold.held:
                    t_wall0 += self._holding()  # the pause is no lateness
                    continue
                s = plant.read()
                now = time.monotonic()
                if self._n_late == 0:
                    t_wall0 = now - s.t_s / speed
                behind = now - t_wall0 - s.t_s / speed  # behind the sample's due time
                late[self._n_late % n_late] = behind
                self._n_late += 1
                if behind > LATE_S:
                    self.n_late += 1
                self.t_s = s.t_s
                while not self._commands.empty():
                    self._commands.get_nowait()()
                if self._steps and self.mode == "move" and s.t_s >= self._steps[0][0] - 1e-9:
                    ctrl.set_controller(self._steps.popleft()[1])  # the move's next reference, to the sample
                if self.mode == "pulse" and self._pulse_end is not None and s.t_s >= self._pulse_end:
                    self._pulse_end = None
                    self._motor_off()  # the rig ends its own pulses, to the sample
                v_cmd, v = ctrl.step(s.x_m, s.alpha_rad, s.t_s)
                if self.mode == "balance" and not self._engaged_told and ctrl.engaged:
                    self._engaged_told = True  # the armed balance took the pendulum: told, and the state with it
                    self._event("balance_engaged", f"within {bal.ENGAGE_DEG:g} deg of upright "
                                                   f"({math.degrees(bal.from_upright(s.alpha_rad)):+.1f} deg): "
                                                   f"holding the cart at {ctrl.engaged_at_m:+.3f} m")
                    self._publish({"type": "state", **self.describe()})
                if self.state is State.RUNNING:
                    why = self._guard()
                    if why == "operator_lost" and self.hold is not None:
                        self._begin_hold()  # this sample is applied as ever; the clock stops after it
                        why = ""
                    if why:
                        v = 0.0
                        self._trip(why, self._detail(why, s.x_m, v_cmd))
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
                                self._motor_off()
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
                hit = getattr(plant, "end_stop", 0)
                if hit:
                    plant.end_stop = 0  # type: ignore[attr-defined]
                    if self.state is not State.TRIPPED or self.events[-1]["kind"] != "end_stop":
                        self._trip("end_stop", "right" if hit > 0 else "left")  # once, not every pinned sample
                self._last = (s.t_s, s.x_m, s.alpha_rad, v)
                buf[i] = self._last
                i += 1
                if i == n or (i and self.hold is not None and self.hold.held):  # all of it out before a hold
                    self._flush(buf[:i])
                    i = 0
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
                self._flush(buf[:i])

    def _back_in(self, x_m: float) -> None:
        """The slow move back is done (inside the window, at rest): the window's guard on, and on to the target."""
        then, self._then = self._then, None
        if then is None:
            return
        self.controller.rearm()
        self.controller.set_controller(then, x_m=x_m)
        self._still = 0
        self._event("back_in_window", f"the cart is at {x_m:+.3f} m, inside {env.window_text(self.rig)}, at rest; "
                                      f"on to {then.target_m:+.3f} m")
        self._publish({"type": "state", **self.describe()})

    def _begin_hold(self) -> None:
        """The twin's operator is lost: its clock stops after this sample (the loop holds until they are back)."""
        assert self.hold is not None
        self.hold.begin(self._operator_lost(self.clock.now()), self.t_s)
        self.plant.hold()  # type: ignore[attr-defined]
        self._event("held", self.hold.begin_text())
        self._publish({"type": "state", **self.describe()})

    def _holding(self) -> float:
        """One turn of the loop while the twin holds: commands, then resume, trip or wait 5 ms. The hold's
        length (wall seconds) when it ends, else 0."""
        assert self.hold is not None
        while not self._commands.empty():
            self._commands.get_nowait()()
        now = self.clock.now()
        lost, gone = self._operator_lost(now), self.server.lost(now)
        if self.state is State.RUNNING and lost and not gone and not self.hold.expired():
            time.sleep(0.005)
            return 0.0
        held_s = self.hold.end()
        self.plant.resume()  # type: ignore[attr-defined]
        if self.state is not State.RUNNING:  # stopped, reset or closed meanwhile: nothing to hold for
            self._event("resumed", f"the motor was stopped after {held_s:.1f} s held; the twin's clock goes on")
        elif gone:
            self._trip("server_lost", f"{gone} while the twin held; motor cut to 0 V")
        elif lost:
            self._trip("operator_lost", f"{lost}; the twin held {held_s:.0f} s for its operator, who did not "
                                        "come back: motor cut to 0 V")
        else:
            self._event("resumed", f"the operator is back after {held_s:.1f} s: the twin goes on where it held")
        self._publish({"type": "state", **self.describe()})
        return held_s

    def _shadowed(self, t_s: float, x_m: float, alpha_rad: float, v: float) -> None:
        detail = self.shadow.alarm(t_s, *self.shadow.step(x_m, alpha_rad, v, self.present_state))
        if detail:
            (self._trip if self.shadow_trip else self._event)("shadow_residual", detail)

    def _detail(self, why: str, x_m: float, v_cmd: float) -> str:
        if why == "x_limit":
            return (f"cart at {x_m:+.3f} m: {env.window_text(self.rig)} left (or the coasting cart would leave it); "
                    "motor cut to 0 V")
        if why == "bad_command":
            return f"the law asked for {v_cmd} V (non-finite or absurd): motor cut to 0 V"
        if why == "fall":
            return (f"the pendulum fell beyond {bal.FALL_DEG:g} deg from upright (cart at {x_m:+.3f} m): "
                    "motor cut to 0 V")
        if why == "operator_lost":
            return self._operator_lost(self.clock.now()) or "the operator was lost"
        return (self.server.lost(self.clock.now()) or "the web server was lost") + "; motor cut to 0 V"

    def _centred(self, x_m: float) -> bool:
        """At the target and at rest for 0.25 s: one encoder count of alpha read through the velocity
        filter is a spike of ~0.1 rad/s, so a single sample's estimate can flicker for a long time."""
        xd, ad = self.controller.velocity_estimates
        law = self.controller.controller
        target = law.target_m if isinstance(law, IntegralTracker) else env.centre_target(self.rig)
        if abs(x_m - target) < 0.003 and abs(xd) < 0.005 and abs(ad) < 0.15:
            self._still += 1
        else:
            self._still = 0
        return self._still >= 0.25 * self.plant.sample_rate_hz

    def _flush(self, rows: np.ndarray) -> None:
        if hasattr(self.plant, "lag_s"):
            self.lag_s = float(self.plant.lag_s)
        t0 = float(rows[0, 0])
        # wall_s: when the newest row left the loop (a client's sample-to-screen latency starts here)
        msg = {"sid": self.id, "type": "rows", "rows": rows.tobytes(), "lag_s": self.lag_s, "wall_s": time.time()}
        if self._n_late % 1000 < len(rows):  # once a second: how late the loop's samples were, over the last 10 s
            w = self._late[: min(self._n_late, len(self._late))]
            self.loop_stats = {"late_p50_ms": 1e3 * float(np.percentile(w, 50)),
                               "late_p99_ms": 1e3 * float(np.percentile(w, 99)), "late_max_ms": 1e3 * float(w.max()),
                               "server_gap_max_ms": 1e3 * self.server.max_gap_s}
            msg["loop"] = self.loop_stats
        if self.shadow.active:  # the residual with the samples it belongs to (the page plots it)
            t, rx, ra = self.shadow.last
            self._publish({"type": "shadow", "t_s": t, "x_res_m": rx, "alpha_res_rad": ra})
        if self.out.rows(msg):
            if self._gap_from is not None:
                self._publish({"type": "gap", "t0_s": self._gap_from, "t1_s": t0})
                self._gap_from = None
        elif self._gap_from is None:
            self._gap_from = t0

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
                self._apply(self._motor_off, time.monotonic() + 1.0)
                self._apply(self._record_stop, time.monotonic() + 1.0)
            except Refused:
                pass
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            self.state = State.CLOSED
        self._publish({"type": "state", **self.describe()})


def controller_dict(c: ControllerSpec) -> dict[str, Any]:
    if isinstance(c, Regulator):
        return {"type": "regulate", "K": list(c.K), "x_ref_m": c.x_ref_m}
    if isinstance(c, IntegralTracker):
        return {"type": "track", "K": list(c.K), "target_m": c.target_m}
    if isinstance(c, SineVoltage):
        return {"type": "sine", "amplitude_v": c.amplitude_v, "omega_rad_s": c.omega_rad_s}
    if isinstance(c, Balance):
        return {"type": "balance", "K": list(c.K), "engage_deg": c.engage_deg, "fall_deg": c.fall_deg}
    return {"type": "off"}
