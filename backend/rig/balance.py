"""The inverted pendulum's commands on the rig (a session of kind ``ip02_sip``): ``raise`` and ``balance``.

* ``raise`` (the twin only): a hand holds the twin's pendulum still at an angle from upright, the cart at rest,
  the motor off. On a board the student brings the pendulum up by hand.
* ``balance``: the courseware's law (``gantry_core.sip``), vetted by the twin before a volt is applied. On the
  twin the pendulum must be within the balance's window of upright (10 degrees): the law engages at once, at
  the sample the hand lets go. On a board, away from upright, the law is armed: 0 V until the student brings
  the pendulum within the window, then it engages; it is vetted from both edges of that window. A fall beyond
  20 degrees, or the travel window, trips the motor off with an event.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from gantry_core import GantryParams, ParameterError
from gantry_core.sip import ENGAGE_DEG, FALL_DEG, from_upright
from gantry_core.twin import Balance, RigConfig, Scenario, simulate
from gantry_core.twin.simulate import window_text

from .envelope import LAW_HORIZON_S, check_K
from .errors import Refused, unprocessable

BALANCE_KINDS = ("balance", "raise")  # the commands of a session of kind ip02_sip
WHILE_HELD = ("balance", "raise", "release", "stop", "reset", "record", "record_stop", "commissioned")


def refuse_off_kind(kind: str, session_kind: str) -> None:
    """The SIP's commands on a gantry session, and the gantry's pendulum commands while the twin's hand holds the
    inverted pendulum up, are refused with the way on."""
    if kind in BALANCE_KINDS and session_kind != "ip02_sip":
        raise unprocessable("type", f"'{kind}' is for the inverted pendulum: open a session of kind 'ip02_sip'")


def refuse_while_held(kind: str) -> None:
    if kind not in WHILE_HELD:
        raise unprocessable("type", f"'{kind}' is refused while the twin's hand holds the pendulum up: 'balance' "
                                    "engages the balance from there; 'release' puts it at an angle from hanging "
                                    "and lets go")


GANTRY_LAWS = ("sine", "regulate", "track", "move", "centre", "pulse", "free_swing")
HANGING_DEG = 30.0  # the gantry's laws and their coasting guard model a pendulum hanging within this of down


def refuse_gantry_law(kind: str, mode: str, alpha_rad: float) -> None:
    """On the inverted pendulum's rig the gantry's laws are for its pendulum hanging (fallen, at rest below the
    cart): their vetting and the coasting guard model it there. While a balance runs, or with the pendulum up,
    they are refused."""
    if kind not in GANTRY_LAWS:
        return
    if mode == "balance":
        raise Refused(409, f"'{kind}' is refused while the balance holds the pendulum up: 'stop' first (the "
                           "pendulum then falls)")
    down = abs(math.degrees(from_upright(alpha_rad))) - 180.0
    if abs(down) > HANGING_DEG:
        raise Refused(409, f"'{kind}' is for the pendulum hanging below the cart (the gantry's laws model it "
                           f"there); it is {180.0 - abs(down):.0f} deg from upright: let it come to rest hanging, "
                           "or 'balance' it")


def raise_angle(alpha_deg: float, mode: str) -> float:
    """The twin's hand raises the pendulum to alpha_deg from upright: the angle of eq. (1) (pi is upright)."""
    if mode != "off":
        raise Refused(409, f"the motor is driven ({mode}): stop first, then raise the pendulum")
    return math.pi + math.radians(alpha_deg)


def slide_to(at_m: float | None, rig: RigConfig) -> float | None:
    """Where the twin's hand slides the cart as it raises the pendulum: inside the travel window, or 422."""
    lo, hi = rig.window_m
    if at_m is not None and not lo <= at_m <= hi:
        raise unprocessable("at_m", f"the cart can be slid within {window_text(rig)}, got {at_m:g} m")
    return at_m


def vet_balance(K: list[float], x0: tuple[float, float, float, float], params: GantryParams, rig: RigConfig,
                twin: bool) -> tuple[Balance, list[str]]:
    """The balance law for K, or Refused before any volt: K beyond the rig's bounds, the pendulum out of the
    window on the twin, or a predicted fall, window or end stop from where it would engage; else its warnings."""
    check_K(list(K), rig)
    try:
        spec = Balance(tuple(K), ENGAGE_DEG, FALL_DEG)
    except ParameterError as exc:
        raise unprocessable("K", str(exc)) from None
    # judged on the angle as the encoder reads it, as the law engages on it (10 deg reads 10.02 deg)
    count = rig.K_EP if rig.K_EP > 0 else 0.0
    read = round(x0[1] / count) * count if count else x0[1]
    up = math.degrees(from_upright(read))
    warnings: list[str] = []
    if abs(up) <= ENGAGE_DEG:
        starts = [x0]
    elif twin:
        raise unprocessable("type", f"refused: the pendulum is {up:+.1f} deg from upright; the balance engages "
                                    f"within +/-{ENGAGE_DEG:g} deg: raise it there first ('raise' with alpha_deg)")
    else:  # a board: armed, it engages when the student brings the pendulum into the window
        # where it engages at the latest: the last encoder count inside the window, either side, at rest
        edge = math.floor(math.radians(ENGAGE_DEG) / count) * count if count else math.radians(ENGAGE_DEG)
        starts = [(x0[0], math.pi + side * edge, 0.0, 0.0) for side in (1.0, -1.0)]
        warnings.append(f"armed: 0 V until you bring the pendulum within +/-{ENGAGE_DEG:g} deg of upright "
                        f"(it is {up:+.1f} deg from upright now); it then engages and holds the cart there")
    for start in starts:
        r = simulate(spec, Scenario(LAW_HORIZON_S, initial_state=start), params, rig, output_rate_hz=50.0)
        bad = [e for e in r.events if e.kind in ("fall", "x_limit", "end_stop", "bad_command")]
        at = f"{math.degrees(from_upright(start[1])):+.1f} deg from upright"
        if not bad and r.metrics["peak_voltage_v"] == 0.0:  # a prediction in which the law never took the pendulum
            raise Refused(409, f"the twin's prediction of the balance engaged {at} never engaged: not sent")
        if bad:
            what = "; ".join(f"{e.kind.replace('_', ' ')} at {e.t_s:.2f} s ({e.detail})" for e in bad)
            raise unprocessable("K", f"refused: the twin predicts that these gains, engaged {at} with the cart at "
                                     f"{start[0]:+.3f} m, give {what}; choose other gains")
        warnings.extend(f"the twin predicts voltage saturation from {e.t_s:.2f} s, engaged {at} ({e.detail})"
                        for e in r.events if e.kind == "voltage_saturation")
        if not (r.x_m.min() >= rig.window_m[0] and r.x_m.max() <= rig.window_m[1]):
            raise unprocessable("K", f"refused: engaged {at} the cart would leave {window_text(rig)}")
    return spec, warnings


def describe_sip(alpha_rad: float, engaged_at_m: float | None, held_up: bool) -> dict[str, Any]:
    """What a SIP session adds to its description: the angle from upright, whether the twin's hand holds the
    pendulum, whether the balance engaged and where (the cart position it holds), and the lab's two angles."""
    return {"alpha_up_deg": round(math.degrees(from_upright(alpha_rad)), 3), "held_up": held_up,
            "balance_engaged": engaged_at_m is not None, "balance_x_ref_m": engaged_at_m,
            "balance_window_deg": ENGAGE_DEG, "fall_deg": FALL_DEG}


def live_law(law: Any, engaged_at_m: float | None) -> Any:
    """The law a prediction from now runs: an engaged balance holds the cart where it engaged, not where the
    prediction starts (a tap's room, vetted from a cart still settling, was once 1 rad/s instead of pi/2)."""
    if isinstance(law, Balance) and engaged_at_m is not None:
        return dataclasses.replace(law, x_ref_m=engaged_at_m)
    return law
