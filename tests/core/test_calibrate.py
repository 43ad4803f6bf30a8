"""Calibration recovers a rig's friction from its own records, and its predictions get better for it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gantry_core.calibrate import Record, fit
from gantry_core.commission import replay
from gantry_core.params import GantryParams
from gantry_core.twin import Regulator, RigConfig, Scenario, simulate

RIG = RigConfig()
TABLE5 = (40.13, -63.95, 19.30, 2.16)


def recorded(volts, x0, true: GantryParams, hold_cart=False, seed=0) -> Record:
    """What the rig would record: its true response, read by the encoders (quantised), with sensor noise."""
    rng = np.random.default_rng(seed)
    r = replay(volts, x0, true, RIG, hold_cart=hold_cart)  # quantised as the encoders count
    x = r[:, 0] + rng.normal(0, 0.05e-3, len(volts))
    a = r[:, 1] + rng.normal(0, math.radians(0.05), len(volts))
    return Record.of(volts, x, a, x0, hold_cart)


def sweep_volts(seconds=60.0, amplitude=1.0) -> np.ndarray:
    """A 60 s sine sweep, 2 to 8 rad/s (the band around the coupled mode), as part (ii) would drive it."""
    t = np.arange(int(seconds * RIG.sample_rate_hz)) / RIG.sample_rate_hz
    w0, w1 = 2.0, 8.0
    phase = w0 * t + (w1 - w0) * t**2 / (2 * seconds)
    return amplitude * np.sin(phase)


@pytest.mark.parametrize(("beq", "bp"), [(1.3, 0.7), (0.7, 1.3)], ids=["B_eq +30 %, B_p -30 %", "B_eq -30 %, B_p +30 %"])
def test_b_eq_and_b_p_moved_by_30_percent_are_recovered_within_5_percent(beq, bp, capsys):
    model = GantryParams()
    true = dataclasses.replace(model, B_eq=model.B_eq * beq, B_p=model.B_p * bp)
    records = [recorded(sweep_volts(), (0, 0, 0, 0), true, seed=1),
               recorded(np.zeros(20_000), (0, math.radians(10), 0, 0), true, hold_cart=True, seed=2)]
    cal = fit(records, model, RIG)
    assert cal.fitted["B_eq"] == pytest.approx(true.B_eq, rel=0.05)
    assert cal.fitted["B_p"] == pytest.approx(true.B_p, rel=0.05)
    assert cal.gain == pytest.approx(1.0, rel=0.05)
    # each standard error is honest: small, and the truth within three of them
    for name, want in (("B_eq", true.B_eq), ("B_p", true.B_p)):
        assert 0 < cal.std[name] < 0.05 * want and abs(cal.fitted[name] - want) < 3 * cal.std[name] + 0.01 * want
    assert cal.rms_after["alpha_rad"] < cal.rms_before["alpha_rad"] / 2
    # the tap response of part (iii), predicted with the model's values and with the fitted ones, against the rig
    tap = Scenario(8.0, tap_alpha_dot_rad_s=math.pi / 2)
    rig_run = simulate(Regulator(TABLE5), tap, true, RIG).alpha_rad
    err = {k: float(np.sqrt(np.mean((simulate(Regulator(TABLE5), tap, p, RIG).alpha_rad - rig_run) ** 2)))
           for k, p in (("model", model), ("calibrated", cal.params))}
    ratio = err["model"] / err["calibrated"]
    with capsys.disabled():
        print(f"\ncalibration ({beq:g} B_eq, {bp:g} B_p): B_eq {cal.fitted['B_eq']:.3f} +/- {cal.std['B_eq']:.3f} "
              f"(true {true.B_eq:.3f}), B_p {cal.fitted['B_p']:.5f} +/- {cal.std['B_p']:.5f} (true {true.B_p:.5f}), "
              f"gain {cal.gain:.3f}; tap response RMS alpha error {math.degrees(err['model']):.3f} deg -> "
              f"{math.degrees(err['calibrated']):.4f} deg, {ratio:.0f}x smaller ({cal.evaluations} twin runs)")
    assert ratio > 5


def test_an_actuator_gain_is_fitted_and_an_unknown_name_is_refused():
    model = GantryParams()
    volts = sweep_volts(30.0)
    rec = recorded(0.8 * volts, (0, 0, 0, 0), model, seed=3)  # an amplifier at 0.8: the rig gets 0.8 x the volts
    rec = Record.of(volts, rec.x_m, rec.alpha_rad, rec.x0)  # ... but the record says what was written
    cal = fit([rec], model, RIG)
    assert cal.gain == pytest.approx(0.8, rel=0.03)
    from gantry_core.errors import AnalysisError

    with pytest.raises(AnalysisError, match="cannot fit"):
        fit([rec], model, RIG, names=("B_eq", "friction"))
