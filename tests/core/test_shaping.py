"""Input shapers (crane anti-sway): the formulas against the papers' closed forms and python-control, and the
twin's moves against the residual vibration the shapers predict."""

import math

import control as ct
import numpy as np
import pytest

from gantry_core import GantryParams, LinearModel, ParameterError
from gantry_core.shaping import Shaper, design_shaper, ei, residual_vibration, sensitivity, zv, zvd
from gantry_core.twin.moves import crane_mode, simulate_move

LONG, MEDIUM = GantryParams.preset("long"), GantryParams.preset("medium")
W_LONG, Z_LONG = crane_mode(LinearModel.from_params(LONG))
W_MED, Z_MED = crane_mode(LinearModel.from_params(MEDIUM))


def swing_left(shaper: Shaper, omega: float, zeta: float) -> float:
    """The amplitude of the swing a shaped unit step leaves on omega^2 / (s^2 + 2 zeta omega s + omega^2), by
    python-control's forced_response (independent of the shapers' phasor sums), over an unshaped step's."""
    sys = ct.tf([omega**2], [1, 2 * zeta * omega, omega**2])
    t = np.arange(0.0, shaper.duration_s + 4 * 2 * math.pi / omega, 1e-3)

    def amplitude(steps: list[tuple[float, float]]) -> float:
        u = np.zeros_like(t)
        for at, level in steps:
            u[t >= at - 1e-9] = level
        y = ct.forced_response(sys, t, u).outputs
        last = steps[-1][0]
        after = t >= last
        # the swing about 1 after the last step, its decay undone to that step: eq. (3) compares the shaped
        # move with one unshaped step at the shaped move's last impulse
        e = (y[after] - 1.0) * np.exp(zeta * omega * (t[after] - last))
        return float(np.max(np.abs(e)))

    return amplitude(shaper.reference(1.0)) / amplitude([(0.0, 1.0)])


@pytest.mark.parametrize("zeta", [0.0, 0.0226, 0.1])
@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
def test_each_shaper_sums_to_one_starts_at_zero_and_leaves_what_eq_3_says(kind, zeta):
    s = design_shaper(kind, W_LONG, zeta)
    assert math.isclose(sum(s.amplitudes), 1.0, abs_tol=1e-12) and s.times_s[0] == 0.0
    assert all(a > 0 for a in s.amplitudes) and list(s.times_s) == sorted(s.times_s)
    at_design = 0.05 if kind == "ei" else 0.0
    assert residual_vibration(s, W_LONG) == pytest.approx(at_design, abs=1e-9)
    for ratio in (0.8, 1.0, 1.25):  # and python-control's simulation agrees, off the design frequency too
        assert swing_left(s, ratio * W_LONG, zeta) == pytest.approx(residual_vibration(s, ratio * W_LONG), abs=0.004)


def test_the_undamped_shapers_are_the_papers_closed_forms():
    half = math.pi / W_LONG
    assert zv(W_LONG).amplitudes == (0.5, 0.5) and zv(W_LONG).times_s == pytest.approx((0, half))
    assert zvd(W_LONG).amplitudes == (0.25, 0.5, 0.25) and zvd(W_LONG).times_s == pytest.approx((0, half, 2 * half))
    assert ei(W_LONG, 0.0, 0.05).amplitudes == pytest.approx((1.05 / 4, 0.95 / 2, 1.05 / 4), abs=1e-12)
    # damped ZV: K = exp(-zeta pi / sqrt(1 - zeta^2)), the second impulse half a damped period on
    K = math.exp(-0.1 * math.pi / math.sqrt(1 - 0.01))
    assert zv(W_LONG, 0.1).amplitudes == pytest.approx((1 / (1 + K), K / (1 + K)), abs=1e-12)
    assert zv(W_LONG, 0.1).times_s[1] == pytest.approx(math.pi / (W_LONG * math.sqrt(0.99)), abs=1e-12)


def test_zvd_is_flat_where_zv_is_not_and_ei_spreads_widest():
    """Singer and Seering's Fig. 4 in numbers: at +/-20 % frequency error ZV leaves 31 %, ZVD 9.5 %
    (cos^2 of ZV's), EI keeps under 5 % widest."""
    ratios = [0.8, 1.2]
    assert sensitivity(zv(W_LONG), ratios) == pytest.approx([abs(math.cos(math.pi * r / 2)) for r in ratios], abs=1e-9)
    assert sensitivity(zvd(W_LONG), ratios) == pytest.approx([math.cos(math.pi * r / 2) ** 2 for r in ratios],
                                                             abs=1e-9)
    grid = np.linspace(0.5, 1.5, 2001)

    def width_below(s: Shaper, v: float) -> float:
        return float(np.ptp(grid[np.array(sensitivity(s, list(grid))) <= v]))

    assert width_below(ei(W_LONG), 0.05) > 1.3 * width_below(zvd(W_LONG), 0.05) > 1.3 * width_below(zv(W_LONG), 0.05)


@pytest.mark.parametrize(("args", "match"), [
    (("zv", 0.0, 0.0), "omega_rad_s must be a finite frequency > 0"), (("zvd", 4.7, 1.0), "zeta must be"),
    (("ei", 4.7, math.nan), "zeta must be"), (("pulse", 4.7, 0.0), "kind must be one of zv, zvd, ei"),
])
def test_a_shaper_that_cannot_be_says_why(args, match):
    with pytest.raises(ParameterError, match=match):
        design_shaper(*args)
    with pytest.raises(ParameterError, match="insensitivity must be"):
        ei(4.7, 0.0, 0.7)


def test_on_the_twin_a_zv_move_leaves_a_tenth_of_an_unshaped_steps_sway_and_of_a_ramp_as_long():
    """The crane's question on the twin (quantised, filtered, saturated, nonlinear): 0.5 m under the cart loop,
    its reference stepped at once, ramped over as long as the ZV move takes, or ZV-shaped."""
    shaper = zv(W_LONG, Z_LONG)
    step, shaped = simulate_move(0.5, None, params=LONG), simulate_move(0.5, shaper, params=LONG)
    n = 100
    ramp = Shaper("ramp", tuple(np.linspace(0, shaper.duration_s, n)), (1 / n,) * n, W_LONG, 0.0)
    ramped = simulate_move(0.5, ramp, params=LONG)
    assert math.degrees(step.residual_sway_rad) == pytest.approx(21.0, abs=1.5)  # a hard step: the amplifier saturates
    assert shaped.residual_sway_rad <= step.residual_sway_rad / 10
    assert shaped.residual_sway_rad <= ramped.residual_sway_rad / 10
    assert shaped.peak_voltage_v < 10.0 and not shaped.events  # the shaped move stays inside the amplifier
    assert shaped.x_m[-1] == pytest.approx(0.5, abs=0.002) and shaped.move_time_s < 3.0


def test_shaped_for_the_long_pendulum_on_the_medium_one_the_twin_leaves_what_eq_3_predicts():
    """The medium pendulum swings 37 % faster than the long one a shaper was designed for: far outside ZV's
    and ZVD's robust band (ZVD/ZV is then cos(pi r / 2), 0.5, not a third). The twin's sway over an unshaped
    step's is the residual vibration at the medium pendulum's frequency."""
    step = simulate_move(0.5, None, params=MEDIUM)
    for kind in ("zv", "zvd", "ei"):
        s = design_shaper(kind, W_LONG, Z_LONG)
        measured = simulate_move(0.5, s, params=MEDIUM).residual_sway_rad / step.residual_sway_rad
        assert measured == pytest.approx(residual_vibration(s, W_MED, Z_MED), abs=0.05), kind


@pytest.mark.parametrize("length_error", [-0.3, -0.2, 0.2, 0.3])
def test_with_the_medium_pendulums_length_wrong_by_up_to_30_percent_zvd_leaves_a_third_of_zvs_sway(length_error):
    """The robustness sweep: shapers designed from the medium pendulum's model, the twin's pendulum longer or
    shorter than the model says."""
    actual = MEDIUM.with_overrides(l_p=MEDIUM.l_p * (1 + length_error), L_p=MEDIUM.L_p * (1 + length_error))
    zv_sway = simulate_move(0.5, zv(W_MED, Z_MED), params=actual).residual_sway_rad
    zvd_sway = simulate_move(0.5, zvd(W_MED, Z_MED), params=actual).residual_sway_rad
    ei_sway = simulate_move(0.5, ei(W_MED, Z_MED), params=actual).residual_sway_rad
    assert zvd_sway <= zv_sway / 3
    assert ei_sway <= zv_sway / 3
