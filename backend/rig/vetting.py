"""Command vetting as a table: for each command, what the rig checks before a volt (``Refused`` 409/422 with
the reason and a way out), and what the loop then does between two samples.

``vet(s, cmd)`` checks what every command must pass (the state allows it, the loop is alive, a board has
passed commissioning, the inverted pendulum's own refusals), then hands it to its entry in ``VET``. An
entry returns a ``Vetted``: the action the loop thread runs (through the mailbox), the warnings, and what
else the reply says.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

from gantry_core import GantryParams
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

from ..plants import Capabilities, Plant
from . import balance as bal
from . import envelope as env
from .errors import state_error, unprocessable
from .states import ALLOWED, BEFORE_COMMISSIONING, State

__all__ = ["VET", "Vetted", "controller_dict", "vet"]
X0 = tuple[float, float, float, float]  # the present state: x_c, alpha, their rates


class Loop(Protocol):
    """What vetting reads of its session and schedules in its loop (``loop.RigSession`` is one)."""

    plant: Plant
    caps: Capabilities
    rig: RigConfig
    params: GantryParams
    kind: str
    mode: str
    backend: str
    state: State
    t_s: float
    commissioned: bool
    tap_limit_rad_s: float
    pulse_end_s: float | None
    controller: DigitalController
    shadow: ShadowTwin
    events: deque[dict[str, Any]]

    def loop_alive(self) -> bool: ...
    def operator_beat(self, lease_s: float = 0.0) -> None: ...
    def present_state(self) -> X0: ...
    def describe(self) -> dict[str, Any]: ...
    def publish(self, msg: dict[str, Any]) -> None: ...
    def drive(self, mode: str, spec: ControllerSpec, driven: bool = True, tap_limit: float = 0.0,
              window_guard: bool = True, then: IntegralTracker | None = None,
              steps: list[tuple[float, Regulator]] | None = None) -> None: ...
    def motor_off(self) -> None: ...
    def reset(self) -> None: ...
    def record(self, label: str, duration_s: float | None, pre_s: float, plan: dict[str, Any] | None = None) -> None: ...
    def record_stop(self) -> None: ...


@dataclass
class Vetted:
    action: Callable[[], None] | None  # run in the loop thread between two samples (None: nothing to run)
    warnings: list[str] = field(default_factory=list)
    extra_s: float = 0.0  # more time for the loop to take it than the command's deadline
    reply: dict[str, Any] = field(default_factory=dict)  # more for the reply, filled in by the action


class Command(NamedTuple):
    s: Loop
    cmd: dict[str, Any]
    x0: X0


def vet(s: Loop, cmd: dict[str, Any]) -> Vetted:
    """The command vetted against the state machine and the envelope (Refused otherwise)."""
    kind = cmd["type"]
    if kind not in ALLOWED[s.state]:
        hint = " (send a reset first)" if s.state is State.TRIPPED else ""
        raise state_error(f"'{kind}' is not allowed while the session is {s.state.value}{hint}")
    if not s.loop_alive() and kind not in ("stop", "record_stop"):
        # the plant failed (a board whose watchdog expired is closed): no reset brings this loop back
        last = next((e for e in reversed(s.events) if e["kind"] in ("watchdog", "plant_error")), None)
        why = f" ({last['detail']})" if last else ""
        raise state_error(f"the control loop has ended{why}: close this session and open a new one")
    if not s.commissioned and kind not in BEFORE_COMMISSIONING:
        raise state_error(f"'{kind}' is refused: this rig has not passed commissioning. Run the commissioning "
                          "check first (a run with plan 'commission': small open-loop pulses check the motor's "
                          "direction, the encoders and the watchdog); until it passes the rig takes only "
                          "pulses and motor off")
    if kind == "commissioned":  # from the server: the rig's stored commissioning result
        s.commissioned = bool(cmd.get("passed")) or s.backend != "quanser"
        return Vetted(None)
    s.operator_beat()
    x0 = s.present_state()
    bal.refuse_off_kind(kind, s.kind)
    if s.caps.held_up:
        bal.refuse_while_held(kind)
    if s.kind == "ip02_sip":
        bal.refuse_gantry_law(kind, s.mode, x0[1])
    return VET[kind](Command(s, cmd, x0))


def _law(c: Command) -> Vetted:
    s, cmd, x0, kind = c.s, c.cmd, c.x0, c.cmd["type"]
    # the regulator holds the cart where it is engaged (rounded to 1 mm), not at the start position
    spec: ControllerSpec = (Regulator(tuple(cmd["K"]), round(x0[0], 3)) if kind == "regulate"
                            else IntegralTracker(tuple(cmd["K"]), cmd["target_m"]))
    if kind == "track":
        lo, hi = s.rig.window_m
        if not lo < cmd["target_m"] < hi:
            raise unprocessable("target_m", f"the target must lie inside {env.window_text(s.rig)}, "
                                            f"got {cmd['target_m']:g} m")
    warnings = env.vet_law(spec, x0, s.params, s.rig)  # type: ignore[arg-type]
    # on a board the tap is a student's finger: the same room must be there
    room = env.tap_room(spec, x0, s.params, s.rig)
    if kind == "regulate" and room < env.LAB_TAP_RAD_S:
        raise unprocessable("K", f"refused: from x_c {x0[0]:+.3f} m these gains leave room inside "
                                 f"{env.window_text(s.rig)} for taps of only +/-{room:.3g} rad/s, less "
                                 f"than the lab's pi/2 rad/s; {env.WAY_OUT}")
    if room < env.TAP_STEPS_RAD_S[0]:
        warnings.append(f"from here the travel window leaves room for taps up to +/-{room:.3g} rad/s")
    return Vetted(lambda: s.drive(kind, spec, tap_limit=room), warnings)


def _move(c: Command) -> Vetted:
    s, cmd = c.s, c.cmd
    laws, warnings = env.vet_move(list(cmd["cart_gains"]), [(float(t), float(d)) for t, d in cmd["steps"]],
                                  c.x0, s.params, s.rig)
    return Vetted(lambda: s.drive("move", laws[0][1], steps=laws[1:]), warnings)


def _balance(c: Command) -> Vetted:
    s = c.s
    hand = s.caps.hand
    balance, warnings = bal.vet_balance(list(c.cmd["K"]), c.x0, s.params, s.rig, hand is not None)

    def engage() -> None:  # the law and the hand's letting go at the same sample (the twin)
        held = hand is not None and hand.held_up
        s.drive("balance", balance)
        if hand is not None and held:  # let go at rest: the filters start there (they may still read the hand's move)
            hand.hold_up(None)
            s.controller.restart_filters()
    return Vetted(engage, warnings)


def _raise(c: Command) -> Vetted:
    s, cmd = c.s, c.cmd
    hand = s.caps.hand
    if hand is None:
        raise unprocessable("type", "on the real rig, bring the pendulum up by hand: an armed 'balance' "
                                    "engages when it is within the window of upright")
    up = bal.raise_angle(float(cmd["alpha_deg"]), s.mode)
    at = bal.slide_to(cmd.get("at_m"), s.rig)

    def hold() -> None:
        hand.hold_up(up, at)
        s.controller.restart_filters()  # the hand moved the rig in one sample: not a speed
        s.publish({"type": "state", **s.describe()})
    return Vetted(hold)


def _sine(c: Command) -> Vetted:
    s, cmd = c.s, c.cmd
    env.vet_sine(cmd["amplitude_v"], cmd["omega_rad_s"], 0.0, c.x0, s.params, s.rig,
                 float(cmd.get("horizon_s") or env.SINE_HORIZON_S))
    return Vetted(lambda: s.drive("sine", SineVoltage(cmd["amplitude_v"], cmd["omega_rad_s"], s.t_s)))


def _centre(c: Command) -> Vetted:
    s = c.s
    first, then = env.vet_centre(c.x0, s.params, s.rig, c.cmd.get("to_m"))
    warnings = []
    if then is not None:
        warnings.append(f"the cart is brought back inside {env.window_text(s.rig)} first, slowly "
                        f"(to {first.target_m:+.3f} m, the window's guard off, the end stops vetted)")
    return Vetted(lambda: s.drive("centre", first, window_guard=then is None, then=then), warnings)


def _swing(c: Command) -> Vetted:
    s, cmd, kind = c.s, c.cmd, c.cmd["type"]
    hand, cart = s.caps.release, s.caps.hold_cart
    if kind == "release" and hand is None:
        raise unprocessable("type", "on the real rig, hold the pendulum at an angle and let go ('free_swing')")

    def swing() -> None:
        s.drive("free_swing", ZeroVoltage(), driven=False)
        if cart is not None:
            cart.hold_cart(True)
        if kind == "release" and hand is not None:
            hand.release(math.radians(cmd["alpha0_deg"]))
    return Vetted(swing)


def _tap(c: Command) -> Vetted:
    s, x0 = c.s, c.x0
    finger = s.caps.tap
    if finger is None:
        raise unprocessable("type", "a real pendulum is tapped by hand; 'tap' is for the digital twin")
    if s.mode == "move":
        raise unprocessable("alpha_dot_rad_s", "a move is under way: its path was vetted without a tap; tap "
                                               "after it, or stop first")
    tap = float(c.cmd["alpha_dot_rad_s"])
    law = bal.live_law(s.controller.controller, s.controller.engaged_at_m)
    held = s.mode == "free_swing" and s.caps.hold_cart is not None
    if s.mode not in ("regulate", "track"):
        # the motor off (the cart coasting, a pendulum swinging it) or an open-loop drive: the room is
        # the cart's predicted path from now, and the limit reported is this one
        s.tap_limit_rad_s = env.tap_room(law, x0, s.params, s.rig, held, bisect=True)
    if abs(tap) > s.tap_limit_rad_s:
        space = (f"room for taps up to +/-{s.tap_limit_rad_s:.3g} rad/s" if s.tap_limit_rad_s
                 else f"no room for a tap inside {env.window_text(s.rig)}")
        raise unprocessable("alpha_dot_rad_s", f"refused: from here (x_c {x0[0]:+.3f} m) the rig has "
                                               f"{space}; {env.WAY_OUT}")
    env.vet_tap(law, tap, x0, s.params, s.rig, held)

    def tapped() -> None:
        finger.tap(tap)
        s.shadow.tap(tap)  # the twin's own tap is known: the shadow gets it too
    return Vetted(tapped)


def _pulse(c: Command) -> Vetted:
    s = c.s
    v, d = float(c.cmd["voltage_v"]), float(c.cmd["duration_s"])
    env.vet_pulse(v, d, c.x0[0], s.rig)

    def pulse() -> None:
        s.drive("pulse", ConstantVoltage(v))
        s.pulse_end_s = s.t_s + d
    return Vetted(pulse)


def _watchdog_test(c: Command) -> Vetted:
    board = c.s.caps.watchdog
    if board is None:
        raise unprocessable("type", "the digital twin has no board watchdog to test")
    found: dict[str, Any] = {}
    return Vetted(lambda: found.update(board.watchdog_test()), extra_s=1.0, reply={"watchdog": found})


def _record(c: Command) -> Vetted:
    s, cmd = c.s, c.cmd
    return Vetted(lambda: s.record(cmd.get("label") or "recording", cmd.get("duration_s"),
                                   float(cmd.get("pre_s") or 0.0), cmd.get("plan")))


VET: dict[str, Callable[[Command], Vetted]] = {
    "regulate": _law,
    "track": _law,
    "move": _move,
    "balance": _balance,
    "raise": _raise,
    "sine": _sine,
    "centre": _centre,
    "free_swing": _swing,
    "release": _swing,
    "tap": _tap,
    "pulse": _pulse,
    "watchdog_test": _watchdog_test,
    "stop": lambda c: Vetted(c.s.motor_off),
    "reset": lambda c: Vetted(c.s.reset),
    "record": _record,
    "record_stop": lambda c: Vetted(c.s.record_stop),
}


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
