"""Commissioning a rig: is it wired and scaled as the model assumes? (pure: arrays in, verdicts out)

A commissioning run (backend/runs/commission.py) records the pendulum at rest with the motor off, then a small
open-loop voltage pulse and the coast after it. Each record is compared with the twin driven by the very
voltages the rig applied, from the state the rig measured before the pulse, so a healthy rig matches its
prediction closely and each wiring fault leaves its own signature:

==============================  ===============================  ==========================================
fault                           cart x (measured vs predicted)    pendulum alpha
==============================  ===============================  ==========================================
motor leads reversed            opposite                          opposite
cart encoder reversed           opposite                          as predicted
pendulum encoder reversed       as predicted                      opposite
counts per metre off by s       s times as far                    as predicted
amplifier gain g (not 1)        g times as far                    g times the swing
motor disconnected              no motion                         no motion
a stuck encoder                 that encoder's counts constant    (or the other's)
==============================  ===============================  ==========================================

Every check says what to fix in one sentence. The thresholds are the module's constants.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import GantryError
from .experiment import free_swing
from .params import GantryParams
from .twin import RigConfig
from .twin import _kernel as kn
from .twin.simulate import _plant_args

REST_DEG = 0.5  # the pendulum must read 0 +/- this at rest, deg
SWING_DEG = 1.0  # a pendulum moving more than this at "rest" was still swinging
SCALE_TOL = 0.15  # the cart's travel within 15 % of the prediction
SWING_TOL = 0.20  # the pendulum's swing within 20 %
OMEGA_TOL = 0.03  # its frequency within 3 %
LATE_SHARE = 0.01  # at most 1 % of the samples more than LATE_MS behind the board's clock (a loop that
LATE_MS = 5.0  # keeps up; a VM's rare stalls pass, a host away 10 ms thirty times a second fails)
MOVED_COUNTS = 8  # an encoder that changed by fewer counts than this over the pulse saw nothing


@dataclass(frozen=True)
class Check:
    """One check: passed (None: not applicable here), the figures, and the sentence."""

    name: str
    passed: bool | None
    message: str
    measured: float | None = None
    expected: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def replay(volts: ArrayLike, x0: Sequence[float], params: GantryParams, rig: RigConfig,
           hold_cart: bool = False, quantise: bool = True) -> NDArray[np.float64]:
    """The twin driven by the voltages the rig applied, sample by sample, from state x0: rows [x_m, alpha_rad]
    as the encoders would read them (a sample's reading comes before its voltage, as on the rig)."""
    phys, rv, _, A, B = _plant_args(params, rig, hold_cart)
    v = np.ascontiguousarray(volts, dtype=float)
    out = np.empty((v.size, 2))
    kn.replay(np.array(x0, dtype=float), v, phys, rv, A, B, out)
    if quantise and rig.K_EC > 0 and rig.K_EP > 0:
        out[:, 0] = np.round(out[:, 0] / rig.K_EC) * rig.K_EC
        out[:, 1] = np.round(out[:, 1] / rig.K_EP) * rig.K_EP
    return out


def rest_check(alpha_rad: ArrayLike) -> Check:
    a = np.degrees(np.asarray(alpha_rad, dtype=float))
    mean, spread = float(np.mean(a)), float(np.ptp(a))
    if spread > SWING_DEG:
        return Check("pendulum at rest", False, f"the pendulum moved {spread:.1f} deg while it should hang still: "
                     "let it come to rest (hold it still a moment) and run the check again", mean, 0.0)
    if abs(mean) > REST_DEG:
        return Check("pendulum at rest", False, f"the pendulum reads {mean:+.2f} deg hanging at rest (within "
                     f"+/-{REST_DEG:g} deg expected): it was not hanging still when its counts were zeroed; let it "
                     "hang still, then close this session and open a new one (the board zeroes the counts as it "
                     "opens)", mean, 0.0)
    return Check("pendulum at rest", True, f"the pendulum reads {mean:+.2f} deg at rest", mean, 0.0)


def _sign(measured: NDArray[np.float64], predicted: NDArray[np.float64]) -> float:
    """+1 if the measured deviation follows the prediction, -1 if it mirrors it."""
    return 1.0 if float(np.dot(measured - measured[0], predicted - predicted[0])) >= 0 else -1.0


def pulse_checks(t: ArrayLike, x: ArrayLike, alpha: ArrayLike, predicted: NDArray[np.float64], pulse_end_s: float,
                 k_ec: float = 22.75e-6, k_ep: float = 2 * math.pi / 4096) -> list[Check]:
    """Direction, encoders, scale and the swing's frequency from one pulse and its coast, against the replay."""
    tt, xm, am = (np.asarray(v, dtype=float) for v in (t, x, alpha))
    xp, ap = predicted[:, 0], predicted[:, 1]
    moved_x = float(np.ptp(xm)) / k_ec >= MOVED_COUNTS
    moved_a = float(np.ptp(am)) / k_ep >= MOVED_COUNTS
    name = "both encoders respond to the pulse"
    if not moved_x and not moved_a:
        return [Check(name, False, "neither encoder saw the pulse move anything: the motor gets no current; check "
                      "its cable to the amplifier, and that the amplifier is switched on")]
    if not moved_x:
        return [Check(name, False, "the pendulum swung but the cart's encoder counted nothing: the cart encoder is "
                      "stuck or unplugged; check its cable (encoder channel 0)")]
    if not moved_a:
        return [Check(name, False, "the cart moved but the pendulum's encoder counted nothing: the pendulum "
                      "encoder is stuck or unplugged; check its cable (encoder channel 1)")]
    out = [Check(name, True, "the cart's and the pendulum's encoders both count")]
    # the direction: the first half second of travel, and of the swing it starts
    early = tt <= min(tt[-1], pulse_end_s + 0.5)
    sx, sa = _sign(xm[early], xp[early]), _sign(am[early], ap[early])
    name = "positive volts move the cart towards +x"
    if sx > 0 and sa > 0:
        out.append(Check(name, True, "positive volts move the cart towards +x and the pendulum swings back, as "
                         "the model says"))
    elif sx < 0 and sa < 0:
        out.append(Check(name, False, "the motor runs backwards (the cart went towards -x and the pendulum swung "
                         "the other way): swap its leads, or set motor_sign = -1 in the rig's configuration "
                         "(GANTRY_QUANSER_MOTOR_SIGN=-1)"))
    elif sx < 0:
        out.append(Check(name, False, "the cart's encoder counts the other way (the pendulum swung as a +x move "
                         "makes it swing, but x_c went negative): swap the encoder's A and B, or set "
                         "cart_encoder_sign = -1 in the rig's configuration (GANTRY_QUANSER_CART_ENCODER_SIGN=-1)"))
    else:
        out.append(Check(name, False, "the pendulum's encoder counts the other way (the cart went towards +x but "
                         "alpha moved as if it had gone -x): set pendulum_encoder_sign = -1 in the rig's "
                         "configuration (GANTRY_QUANSER_PENDULUM_ENCODER_SIGN=-1)"))
    # the scale: the cart's travel and the pendulum's swing, each against the replay (signs corrected)
    rx = float(np.ptp(xm)) / max(float(np.ptp(xp)), 1e-9)
    ra = float(np.ptp(am)) / max(float(np.ptp(ap)), 1e-9)
    name = "the cart's counts per metre and the motor's force"
    ok_x, ok_a = abs(rx - 1) <= SCALE_TOL, abs(ra - 1) <= SWING_TOL
    if ok_x and ok_a:
        out.append(Check(name, True, f"the cart travelled {rx:.2f} x and the pendulum swung {ra:.2f} x what the "
                         "model predicts from the same volts", rx, 1.0))
    elif ok_a:
        out.append(Check(name, False, f"the pendulum swung as predicted but the cart's encoder says it went "
                         f"{rx:.2f} x as far: its counts per metre are off; set the cart's K_EC to "
                         f"{k_ec / rx * 1e6:.3g} um/count in the rig's configuration (GANTRY_QUANSER_K_EC) (the "
                         f"IP02's is 22.75 um/count)", rx, 1.0))
    elif abs(rx - ra) <= SCALE_TOL * max(rx, ra):
        out.append(Check(name, False, f"the cart and the pendulum both moved about {math.sqrt(rx * ra):.2f} x what "
                         "the model predicts from the same volts: the amplifier's gain is not 1; set it to 1, or set "
                         f"amplifier_gain = {math.sqrt(rx * ra):.2g} in the rig's configuration "
                         "(GANTRY_QUANSER_AMPLIFIER_GAIN)", rx, 1.0))
    else:
        out.append(Check(name, False, f"the cart travelled {rx:.2f} x and the pendulum swung {ra:.2f} x the "
                         "prediction: the rig is not the model's (the pendulum's length or mass, or friction); "
                         "check that the pendulum set in part (i) is the one mounted", rx, 1.0))
    # the swing's frequency, over the coast after the pulse
    coast = tt >= pulse_end_s + 0.3
    name = "the pendulum swings at the model's frequency"
    try:
        wm = free_swing(tt[coast], am[coast]).omega_p_rad_s
        wp = free_swing(tt[coast], ap[coast]).omega_p_rad_s
    except GantryError as exc:
        out.append(Check(name, False, f"no swing to measure after the pulse ({exc}): check that the pendulum "
                         "swings freely on its pivot"))
        return out
    err = wm / wp - 1
    if abs(err) <= OMEGA_TOL:
        out.append(Check(name, True, f"the pendulum swings at {wm:.3f} rad/s, {100 * err:+.1f} % from the "
                         f"model's {wp:.3f} rad/s", wm, wp))
    else:
        out.append(Check(name, False, f"the pendulum swings at {wm:.3f} rad/s, {100 * err:+.1f} % from the "
                         f"model's {wp:.3f} rad/s (within {100 * OMEGA_TOL:g} % expected): check that the pendulum "
                         "chosen in part (i) (long or medium) is the one mounted, and that it swings freely", wm, wp))
    return out


def late_check(late: int, samples: int, seconds: float, twin: bool = False, lockstep: bool = False) -> Check:
    """On a board, late samples are late volts; the twin's physics waits for its loop, and so does a board
    double's clock in lockstep, so there the figure (the host's own timing) is shown but not judged."""
    share = late / max(samples, 1)
    name = "the loop keeps the board's clock"
    if lockstep and not twin:
        return Check(name, None, f"not judged in lockstep (the board double's clock waits for the loop): {late} of "
                     f"{samples} samples were more than {LATE_MS:g} ms behind the wall clock", float(late), 0.0)
    if twin:
        return Check(name, None, f"not judged on the digital twin (its physics waits for the loop): {late} of "
                     f"{samples} samples were more than {LATE_MS:g} ms late on this computer", float(late), 0.0)
    if share <= LATE_SHARE:
        return Check(name, True, f"{late} of {samples} samples in {seconds:.0f} s were more than {LATE_MS:g} ms "
                     "late", float(late), 0.0)
    return Check(name, False, f"the loop fell more than {LATE_MS:g} ms behind the board's clock for {late} of "
                 f"{samples} samples ({100 * share:.1f} %) in {seconds:.0f} s: close other programs on this PC, "
                 "plug the board into a USB port of the computer itself (not a hub), and run the check again",
                 float(late), 0.0)


def watchdog_check(result: dict[str, Any] | None) -> Check:
    name = "the board's watchdog cuts the motor"
    if result is None:
        return Check(name, None, "not applicable: the digital twin has no board watchdog")
    if result.get("expired") and result.get("reload_refused"):
        return Check(name, True, f"the watchdog expired {result.get('timeout_s', 0.1):g} s after the loop stopped "
                     "reloading it and held the motor at 0 V until cleared")
    return Check(name, False, "the board's watchdog did not expire when the loop stopped reloading it: the motor "
                 "would keep its last voltage if the PC hung; check the board's firmware and driver version "
                 "(the watchdog needs the Quanser SDK's HIL watchdog support)")
