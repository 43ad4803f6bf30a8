"""The rig's safety envelope beyond the controller's own travel window: vetting and a stop sensed from the encoders.

Everything here uses the rig's own parameters and limits (never a client's
model): a command is simulated on the twin from the cart's present state
before it may drive the motor.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

from gantry_core import GantryParams
from gantry_core.twin import (
    ControllerSpec,
    IntegralTracker,
    Regulator,
    RigConfig,
    Scenario,
    SineVoltage,
    ZeroVoltage,
    check_gains,
    simulate,
)
from gantry_core.twin.moves import cart_law, simulate_steps
from gantry_core.twin.simulate import window_text

from .errors import Refused, unprocessable

TAP_STEPS_RAD_S = (5.0, 4.0, 3.0, 2.0, math.pi / 2, 1.0, 0.5)  # the page offers taps up to 5 rad/s
LAB_TAP_RAD_S = math.pi / 2  # the report's tap (part iii): a regulator must leave room for at least this
LAW_HORIZON_S = 10.0
TAP_HORIZON_S = 8.0
# with the motor off, a tap's swing takes the cart furthest at its first half-period (0.78 s from rest); the
# swing's own push then only shrinks
COAST_HORIZON_S = 4.0
SINE_HORIZON_S = 30.0  # a sine test settles and measures within this
# Table 8's gains (report): gentle enough for a 0.3 m move (peak ~2 V, no overshoot to speak of)
CENTRE_K = (112.42403, -28.21741, 31.30202, 8.97255, -134.13227)
WAY_OUT = "send 'centre' to bring the cart to mid-track first"
MOVE_STEPS, MOVE_MAX_S = 10, 30.0  # a crane move: its reference's steps, and how far ahead the last may lie
CART_KP_MAX, CART_KD_MAX = 200.0, 50.0  # the crane's cart loop: V/m, V s/m


def cart_gains_problem(kp: float, kd: float) -> str | None:
    """Why gains are no cart loop the rig takes (the server's schema asks the same)."""
    if math.isfinite(kp) and math.isfinite(kd) and 0 < kp <= CART_KP_MAX and 0 <= kd <= CART_KD_MAX:
        return None
    return f"kp must be in (0, {CART_KP_MAX:g}] V/m and kd in [0, {CART_KD_MAX:g}] V s/m, got {kp:g}, {kd:g}"
BACK_IN_M = 0.02  # a cart outside the window (or too close to its edge to centre) is brought this far inside first


def _crash(spec: ControllerSpec, scen: Scenario, params: GantryParams, rig: RigConfig) -> tuple[str, list[str]]:
    """('' or what goes wrong, saturation warnings) for spec from scen's start state."""
    r = simulate(spec, scen, params, rig, output_rate_hz=50.0)
    bad = [e for e in r.events if e.kind in ("x_limit", "end_stop", "bad_command", "fall")]
    what = "; ".join(f"{e.kind.replace('_', ' ')} at {e.t_s:.2f} s ({e.detail})" for e in bad)
    warn = [f"the twin predicts voltage saturation from {e.t_s:.2f} s ({e.detail})"
            for e in r.events if e.kind == "voltage_saturation"]
    return what, warn


def check_K(K: list[float], rig: RigConfig) -> None:
    try:
        check_gains(K, rig)
    except ValueError as exc:
        raise unprocessable("K", str(exc)) from None


def vet_law(spec: Regulator | IntegralTracker, x0: tuple[float, float, float, float], params: GantryParams,
            rig: RigConfig) -> list[str]:
    """Refuse a law that the twin predicts to leave the window from the present state; else its warnings."""
    check_K(list(spec.K), rig)
    what, warn = _crash(spec, Scenario(LAW_HORIZON_S, initial_state=x0), params, rig)
    if what:
        raise unprocessable("K", f"refused: the twin predicts that these gains, from the present state "
                                 f"(x_c {x0[0]:+.3f} m), give {what}; {WAY_OUT}, or choose other gains")
    return warn


def _coast(scen: Scenario, params: GantryParams, rig: RigConfig) -> str:
    """'' or how the cart, the motor off, leaves the window on its predicted path (coasting, the pendulum
    swinging it to and fro) from scen's start: the path itself, not the coasting guard's bound of it."""
    r = simulate(ZeroVoltage(), scen, params, dataclasses.replace(rig, window_guard=False), output_rate_hz=200.0)
    lo, hi = rig.window_m
    stops = [e for e in r.events if e.kind == "end_stop"]
    if stops:
        return f"the {stops[0].detail} end stop at {stops[0].t_s:.2f} s"
    out = (r.x_m < lo) | (r.x_m > hi)
    if out.any():
        k = int(out.argmax())
        return f"the cart at {r.x_m[k]:+.3f} m, outside {window_text(rig)}, at {r.t_s[k]:.2f} s (the motor off)"
    return ""


def _tap_crash(spec: ControllerSpec, x0: tuple[float, float, float, float], tap: float, params: GantryParams,
               rig: RigConfig, held: bool) -> str:
    coasting = isinstance(spec, ZeroVoltage)
    scen = Scenario(COAST_HORIZON_S if coasting else TAP_HORIZON_S,
                    initial_state=(x0[0], x0[1], x0[2], x0[3] + tap), hold_cart=held)
    return _coast(scen, params, rig) if coasting else _crash(spec, scen, params, rig)[0]


def tap_room(spec: ControllerSpec, x0: tuple[float, float, float, float], params: GantryParams,
             rig: RigConfig, held: bool = False, bisect: bool = False) -> float:
    """The largest tap (rad/s, either sign, from TAP_STEPS_RAD_S) after which the twin stays inside the window:
    under the law, or with the motor off (``spec`` ZeroVoltage; ``held``: the cart clamped) on its coasting path.
    A law's room at its engagement tries every step, largest first; at a tap (``bisect``) it bisects them."""
    def fits(tap: float) -> bool:
        return all(not _tap_crash(spec, x0, sign * tap, params, rig, held) for sign in (1.0, -1.0))

    if not (bisect or isinstance(spec, ZeroVoltage)):
        return next((tap for tap in TAP_STEPS_RAD_S if fits(tap)), 0.0)
    # coasting (or ``bisect``: asked at a tap, inside the command's deadline), a bigger tap swings the cart
    # further: bisect the steps, 3 of them instead of up to 7
    steps = sorted(TAP_STEPS_RAD_S)
    lo, hi = -1, len(steps)  # steps[lo] fits (-1: none known), steps[hi] does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if fits(steps[mid]) else (lo, mid)
    return steps[lo] if lo >= 0 else 0.0


def vet_tap(spec: ControllerSpec, tap: float, x0: tuple[float, float, float, float], params: GantryParams,
            rig: RigConfig, held: bool = False) -> None:
    what = _tap_crash(spec, x0, tap, params, rig, held)
    if what:
        raise unprocessable("alpha_dot_rad_s", f"refused: the twin predicts that a tap of {tap:+g} rad/s from the present "
                                               f"state gives {what}; tap more gently, or {WAY_OUT}")


def vet_sine(amplitude_v: float, omega_rad_s: float, t0_s: float, x0: tuple[float, float, float, float],
             params: GantryParams, rig: RigConfig, horizon_s: float = SINE_HORIZON_S) -> tuple[SineVoltage, list[str]]:
    spec = SineVoltage(amplitude_v, omega_rad_s, 0.0)
    r = simulate(spec, Scenario(horizon_s, initial_state=x0), params, rig, output_rate_hz=100.0)
    bad = [e for e in r.events if e.kind in ("x_limit", "end_stop")]
    if bad:
        travel = f"the cart would travel from {r.x_m.min():+.3f} to {r.x_m.max():+.3f} m"
        raise unprocessable("amplitude_v", f"refused: {travel} and leave {window_text(rig)} at {bad[0].t_s:.2f} s; "
                                           f"lower the amplitude, raise the frequency, or {WAY_OUT}")
    return SineVoltage(amplitude_v, omega_rad_s, t0_s), []


def vet_move(cart_gains: list[float], steps: list[tuple[float, float]], x0: tuple[float, float, float, float],
             params: GantryParams, rig: RigConfig) -> tuple[list[tuple[float, Regulator]], list[str]]:
    """The crane's move, simulated whole from the present state: refused if its target lies outside the window
    or the twin predicts it leaves; else each step's law at its time from the start, and the warnings."""
    # the rig trusts no client: the server's schema checks these too, a rig checks them itself
    problem = cart_gains_problem(*cart_gains)
    if problem:
        raise unprocessable("cart_gains", problem)
    times = [t for t, _ in steps]
    if not 1 <= len(steps) <= MOVE_STEPS or not all(math.isfinite(t) and math.isfinite(d) and abs(d) <= 1.0
                                                    for t, d in steps) \
            or times[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(times)) or times[-1] > MOVE_MAX_S:
        raise unprocessable("steps", f"1 to {MOVE_STEPS} steps of finite [t s, offset m], the first at 0 s, times "
                                     f"increasing to at most {MOVE_MAX_S:g} s, offsets within 1 m")
    # each step on the sample it falls on (as the twin's prediction puts it): the loop takes it at that sample
    dt = 1.0 / rig.sample_rate_hz
    steps = [(round(t / dt) * dt, d) for t, d in steps]
    lo, hi = rig.window_m
    target = x0[0] + steps[-1][1]
    if not lo < target < hi:
        raise unprocessable("steps", f"the move would end at {target:+.3f} m, outside {window_text(rig)}; "
                                     f"move less, or {WAY_OUT}")
    r = simulate_steps(steps, cart_gains, params, rig, x0)
    bad = [e for e in r.events if e.kind in ("x_limit", "end_stop", "bad_command")]
    if bad:
        raise unprocessable("steps", "refused: the twin predicts that this move, from the present state (x_c "
                                     f"{x0[0]:+.3f} m), gives {bad[0].kind.replace('_', ' ')} at {bad[0].t_s:.2f} s "
                                     f"({bad[0].detail}); move less, soften the cart loop, or {WAY_OUT}")
    warn = [f"the twin predicts voltage saturation from {e.t_s:.2f} s ({e.detail})"
            for e in r.events if e.kind == "voltage_saturation"]
    return [(t, cart_law(cart_gains, x_ref)) for t, x_ref in r.reference], warn


def centre_target(rig: RigConfig) -> float:
    lo, hi = rig.window_m
    return 0.5 * (lo + hi)


def vet_centre(x0: tuple[float, float, float, float], params: GantryParams, rig: RigConfig,
               to_m: float | None = None) -> tuple[IntegralTracker, IntegralTracker | None]:
    """Table 8's gentle law to mid-window (or to ``to_m``, which must lie inside the window with 1 cm to spare):
    (that law, None). From where it would leave the window (the cart outside it, against an end stop, or a
    swinging pendulum near its edge): (the same law to BACK_IN_M inside the window, run with the window's guard
    off, the end stops vetted; then the move on from there, at rest), so the cart comes back from anywhere on
    the track, slowly (under 1 V from an end stop)."""
    lo, hi = rig.window_m
    if to_m is not None and not lo + 0.01 <= to_m <= hi - 0.01:
        raise unprocessable("to_m", f"the cart can be moved to {lo + 0.01:+.3f} .. {hi - 0.01:+.3f} m "
                                    f"({window_text(rig)} less 1 cm), got {to_m:g} m")
    spec = IntegralTracker(CENTRE_K, centre_target(rig) if to_m is None else float(to_m))
    what, _ = _crash(spec, Scenario(LAW_HORIZON_S, initial_state=x0), params, rig)
    if not what:
        return spec, None
    back = IntegralTracker(CENTRE_K, min(max(x0[0], lo + BACK_IN_M), hi - BACK_IN_M))
    r = simulate(back, Scenario(LAW_HORIZON_S, initial_state=x0), params, dataclasses.replace(rig, window_guard=False),
                 output_rate_hz=50.0)
    stuck = [e for e in r.events if e.kind in ("end_stop", "bad_command")]
    on, _ = _crash(spec, Scenario(LAW_HORIZON_S, initial_state=(back.target_m, 0.0, 0.0, 0.0)), params, rig)
    if stuck or on:
        why = "; ".join(f"{e.kind.replace('_', ' ')} at {e.t_s:.2f} s ({e.detail})" for e in stuck) or on
        raise Refused(409, f"the cart cannot be moved from here ({why}): wait for the pendulum to come to rest")
    return back, spec


class StallWatch:
    """A stop sensed from the encoders: the voltage pushes one way and the cart does not move.

    On the real board nothing reports an end stop; a cart pinned against one reads
    a constant position while the law winds the voltage up. ``PUSH_V`` for
    ``HOLD_S`` with under ``MOVE_M`` of travel trips: a free cart under 2 V
    moves at ~0.25 m/s, so this never fires on a healthy rig.
    """

    PUSH_V, HOLD_S, MOVE_M = 2.0, 0.15, 0.001

    def __init__(self) -> None:
        self._since: float | None = None
        self._x0 = 0.0
        self._sign = 0.0

    def update(self, t_s: float, x_m: float, v: float) -> str:
        sign = math.copysign(1.0, v) if abs(v) >= self.PUSH_V else 0.0
        if sign == 0.0 or sign != self._sign or abs(x_m - self._x0) > self.MOVE_M:
            self._since, self._x0, self._sign = (t_s if sign else None), x_m, sign
            return ""
        if self._since is not None and t_s - self._since >= self.HOLD_S:
            self._since = None
            return (f"the cart has not moved ({x_m:+.4f} m) for {self.HOLD_S:g} s while {v:+.1f} V pushes it: "
                    "an end stop or a jam; motor cut to 0 V")
        return ""


PULSE_MAX_V, PULSE_MAX_S = 1.5, 0.5  # what a board takes before commissioning (and any rig, open loop)
PULSE_ROOM_M = 0.03  # the room a pulse of PULSE_MAX_V for 0.2 s needs (about 2 cm with the coast), and a margin


def vet_pulse(v: float, duration_s: float, x_m: float, rig: RigConfig) -> None:
    """A pulse is small (at most PULSE_MAX_V for PULSE_MAX_S) and has room inside the window on its side."""
    if not (abs(v) <= PULSE_MAX_V and 0 < duration_s <= PULSE_MAX_S):
        raise unprocessable("voltage_v", f"a pulse is at most +/-{PULSE_MAX_V:g} V for {PULSE_MAX_S:g} s")
    lo, hi = rig.window_m
    room = (hi - x_m) if v > 0 else (x_m - lo)
    if room < PULSE_ROOM_M * (abs(v) / PULSE_MAX_V) * (duration_s / 0.2):
        raise unprocessable("voltage_v", f"from x_c {x_m:+.3f} m a {v:+.2g} V pulse for {duration_s:g} s could leave "
                                         f"{window_text(rig)}; move the cart towards the middle by hand (motor off) "
                                         "first")


class RestWatch:
    """At the target and at rest for 0.25 s: one encoder count of alpha read through the velocity filter is a
    spike of ~0.1 rad/s, so a single sample's estimate can flicker for a long time."""

    def __init__(self, sample_rate_hz: float) -> None:
        self.need, self.still = 0.25 * sample_rate_hz, 0

    def reset(self) -> None:
        self.still = 0

    def update(self, off_m: float, x_dot_m_s: float, alpha_dot_rad_s: float) -> bool:
        """One sample, off_m from the target: at rest there for long enough yet?"""
        if abs(off_m) < 0.003 and abs(x_dot_m_s) < 0.005 and abs(alpha_dot_rad_s) < 0.15:
            self.still += 1
        else:
            self.still = 0
        return self.still >= self.need
