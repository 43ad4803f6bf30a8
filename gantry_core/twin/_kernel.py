"""Compiled (numba) primitives of the digital twin: plant step, measurement, controller.

Why hand-written and compiled: a 1 kHz sampled-data loop is 30,000 ZOH
intervals for 30 s; calling scipy's ``solve_ivp`` per interval, or numpy on
4-element arrays, costs tens of microseconds per sample. These scalar kernels
take well under a microsecond and are checked in ``tests/core/test_twin.py``
against python-control and scipy. The same functions serve the offline
simulation, the batch evaluation and the live session (one sample at a time).

Array layouts (float64, all documented here once):

``phys``  M_c, M_p, l_p, I_p, B_eq, B_p, g, force_per_volt, back_emf_damping
``rig``   dt, res_x, res_a, v_max, window_hi, stop_left, stop_right, noise_x, noise_a,
          seed, use_filter, linear, hold_cart, substeps, coast_time_s (0: no coasting guard), window_lo,
          v_absurd, then 16 coasting rows (config.coast_rows: rest, fast, coupled re, coupled im)
``filt``  Ad00, Ad01, Ad10, Ad11, Bd0, Bd1, Cd0, Cd1, Dd, ss0, ss1 (steady state per unit input)
``ctrl``  mode, constant_v, amplitude_v, omega_rad_s, t0_s, target_m, K0..K4; for the balance (mode 5),
          slots 1 and 2 are its engage and fall angles from upright (rad), slot 5 the cart's reference (NaN:
          where it engages)
``cs``    xf0, xf1, af0, af1 (filter states), x5 (integral; the balance: engaged, 0 or 1), tripped (1 position,
          2 coasting prediction, 3 a non-finite or absurd command, 4 the balanced pendulum fell), initialised,
          the cart's position where the balance engaged
``st``    peak_abs_v, max_abs_x, n_saturated, first_saturation_t, trip_t, end_stop_t, end_stop_side,
          trip_kind
``out``   rows of t, x, alpha, x_meas, alpha_meas, v_cmd, v_applied
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

MODE_ZERO, MODE_CONSTANT, MODE_SINE, MODE_REGULATOR, MODE_INTEGRAL, MODE_BALANCE = 0, 1, 2, 3, 4, 5
N_CS, N_ST, N_OUT = 8, 8, 7
BALANCE_LOOKAHEAD_S = 0.07  # the balance's window trips where the cart would be this far on (s): a cart cut at
# speed v brakes over about v tau, tau = 1 / |A[2,2]| = 0.063 s on the SIP's cart (back-EMF and B_eq); longer
# trips a pi/2 rad/s tap that the balance recovers (the cart runs at 1.37 m/s then)


@njit(cache=True, nogil=True)
def _d(x0, x1, x2, x3, v, phys, linear, A, B, hold_cart):
    """State derivative, nonlinear (report eq. 1) or linear (eq. 2), of the state (x0..x3), as a tuple."""
    M, m, l, I, B_eq, B_p, g, a, b = phys[0], phys[1], phys[2], phys[3], phys[4], phys[5], phys[6], phys[7], phys[8]
    if hold_cart:
        J = I + m * l * l
        if linear:
            return 0.0, x3, 0.0, -(m * g * l * x1 + B_p * x3) / J
        return 0.0, x3, 0.0, -(m * g * l * math.sin(x1) + B_p * x3) / J
    if linear:
        return (B[0] * v + A[0, 0] * x0 + A[0, 1] * x1 + A[0, 2] * x2 + A[0, 3] * x3,
                B[1] * v + A[1, 0] * x0 + A[1, 1] * x1 + A[1, 2] * x2 + A[1, 3] * x3,
                B[2] * v + A[2, 0] * x0 + A[2, 1] * x1 + A[2, 2] * x2 + A[2, 3] * x3,
                B[3] * v + A[3, 0] * x0 + A[3, 1] * x1 + A[3, 2] * x2 + A[3, 3] * x3)
    s, c = math.sin(x1), math.cos(x1)
    F = a * v - b * x2
    den = (M + m) * I + M * m * l * l + m * m * l * l * s * s
    xdd = (-(I + m * l * l) * B_eq * x2 + m * l * B_p * c * x3 + (m * m * l * l * l + I * m * l) * s * x3 * x3
           + (I + m * l * l) * F + m * m * l * l * g * c * s) / den
    add = (m * l * c * B_eq * x2 - (M + m) * B_p * x3 - (M + m) * m * g * l * s
           - m * m * l * l * s * c * x3 * x3 - m * l * c * F) / den
    return x2, x3, xdd, add


@njit(cache=True, nogil=True)
def plant_step(x, v, phys, rig, A, B):
    """Advance the plant state ``x`` in place by one sample with ``v`` held (RK4 substeps).

    Returns 0, or -1 / +1 when the cart hit the left / right end stop. The stages are scalars (``_d``
    returns a tuple): writing them to scratch arrays made a sample 2.1 times slower, the same numbers.
    """
    dt, linear, hold, n_sub = rig[0], rig[11] != 0.0, rig[12] != 0.0, int(rig[13])
    h = dt / n_sub
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    for _ in range(n_sub):
        a0, a1, a2, a3 = _d(x0, x1, x2, x3, v, phys, linear, A, B, hold)
        b0, b1, b2, b3 = _d(x0 + 0.5 * h * a0, x1 + 0.5 * h * a1, x2 + 0.5 * h * a2, x3 + 0.5 * h * a3,
                            v, phys, linear, A, B, hold)
        c0, c1, c2, c3 = _d(x0 + 0.5 * h * b0, x1 + 0.5 * h * b1, x2 + 0.5 * h * b2, x3 + 0.5 * h * b3,
                            v, phys, linear, A, B, hold)
        d0, d1, d2, d3 = _d(x0 + h * c0, x1 + h * c1, x2 + h * c2, x3 + h * c3, v, phys, linear, A, B, hold)
        x0 += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x1 += h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x2 += h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x3 += h / 6.0 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
    x[0], x[1], x[2], x[3] = x0, x1, x2, x3
    # the track's end stops: an inelastic stop of the cart
    if x[0] < rig[5]:
        x[0] = rig[5]
        x[2] = max(x[2], 0.0)
        return -1
    if x[0] > rig[6]:
        x[0] = rig[6]
        x[2] = min(x[2], 0.0)
        return 1
    return 0


@njit(cache=True, nogil=True)
def replay(x, volts, phys, rig, A, B, out):
    """The plant driven by a recorded voltage series from state ``x`` (in place): out[k] = (x_c, alpha) before
    sample k's voltage is applied, as the rig reads its encoders before it writes. Commissioning and
    calibration compare a rig with its model through this."""
    for k in range(volts.size):
        out[k, 0] = x[0]
        out[k, 1] = x[1]
        plant_step(x, volts[k], phys, rig, A, B)


@njit(cache=True, nogil=True)
def _gauss(seed, stream, k, channel):
    """A standard normal from a counter-based hash (splitmix64 + Box-Muller).

    Counter-based so that a live session and an offline run with the same seed
    see the same noise at the same sample, whatever the chunking.
    """
    mask = np.uint64(0xFFFFFFFFFFFFFFFF)
    z = (np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(stream) * np.uint64(0xBF58476D1CE4E5B9)
         + np.uint64(k) * np.uint64(4) + np.uint64(channel)) & mask
    us = np.empty(2)
    for r in range(2):
        z = (z + np.uint64(0x9E3779B97F4A7C15)) & mask
        y = z
        y = ((y ^ (y >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & mask
        y = ((y ^ (y >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & mask
        y = y ^ (y >> np.uint64(31))
        us[r] = (float(y >> np.uint64(11)) + 0.5) / 9007199254740992.0
    return math.sqrt(-2.0 * math.log(us[0])) * math.cos(2.0 * math.pi * us[1])


@njit(cache=True, nogil=True)
def measure(x, rig, stream, k, meas):
    """Encoder readings of cart position and angle: optional noise, then quantisation."""
    xm, am = x[0], x[1]
    seed = int(rig[9])
    if rig[7] > 0.0:
        xm += rig[7] * _gauss(seed, stream, k, 0)
    if rig[8] > 0.0:
        am += rig[8] * _gauss(seed, stream, k, 1)
    if rig[1] > 0.0:
        xm = math.floor(xm / rig[1] + 0.5) * rig[1]
    if rig[2] > 0.0:
        am = math.floor(am / rig[2] + 0.5) * rig[2]
    meas[0] = xm
    meas[1] = am


@njit(cache=True, nogil=True)
def _filter(u, f, cs, i0):
    """One step of the discrete derivative filter on state cs[i0:i0+2]; returns the estimate."""
    x0, x1 = cs[i0], cs[i0 + 1]
    y = f[6] * x0 + f[7] * x1 + f[8] * u
    n0 = f[0] * x0 + f[1] * x1 + f[4] * u
    n1 = f[2] * x0 + f[3] * x1 + f[5] * u
    # A reading that stays at 0 (an encoder at rest: quantised, it is exactly 0) makes the states decay
    # ~56 e-folds a second into subnormal numbers after ~13 s, and arithmetic on those is ~100 times
    # slower: a 30 s run cost 18 ms instead of 12. Below 1e-200 (of m or rad) a state is 0.
    cs[i0] = n0 if abs(n0) > 1e-200 else 0.0
    cs[i0 + 1] = n1 if abs(n1) > 1e-200 else 0.0
    return y


@njit(cache=True, nogil=True)
def control(xm, am, xd_true, ad_true, t, ctrl, cs, filt, rig, res):
    """Controller step at time t from measurements: velocity estimates, law, clamp, X_MAX.

    Writes ``res = [v_cmd, v_applied, xd_hat, ad_hat]``; updates ``cs`` in place.
    With ``use_filter`` off the true velocities are used (an ideal estimator).
    """
    if cs[6] == 0.0:  # start the filters at rest on the first measurement
        cs[0], cs[1] = filt[9] * xm, filt[10] * xm
        cs[2], cs[3] = filt[9] * am, filt[10] * am
        cs[6] = 1.0
    if rig[10] != 0.0:
        xd_hat = _filter(xm, filt, cs, 0)
        ad_hat = _filter(am, filt, cs, 2)
    else:
        xd_hat, ad_hat = xd_true, ad_true
    mode = int(ctrl[0])
    v = 0.0
    if mode == MODE_CONSTANT:
        v = ctrl[1]
    elif mode == MODE_SINE:
        v = ctrl[2] * math.sin(ctrl[3] * (t - ctrl[4]))
    elif mode == MODE_REGULATOR:
        # about the cart's reference position ctrl[5] (0, the start, unless the rig engaged it elsewhere)
        v = -(ctrl[6] * (xm - ctrl[5]) + ctrl[7] * am + ctrl[8] * xd_hat + ctrl[9] * ad_hat)
    elif mode == MODE_INTEGRAL:
        v = -(ctrl[6] * xm + ctrl[7] * am + ctrl[8] * xd_hat + ctrl[9] * ad_hat + ctrl[10] * cs[4])
        cs[4] += rig[0] * (ctrl[5] - xm)  # report eq. (18): x5' = u - x_c (forward Euler)
    elif mode == MODE_BALANCE:
        # the inverted pendulum (gantry_core.sip): the angle from upright, wrapped; 0 V until the pendulum is
        # within the engage angle, then v = -K [x_c - x_engaged, alpha_up, xdot, alphadot]; a fall beyond the
        # fall angle after that trips (kind 4)
        e = am - math.pi
        e -= 2.0 * math.pi * math.floor((e + math.pi) / (2.0 * math.pi))
        if cs[4] == 0.0 and abs(e) <= ctrl[1]:
            cs[4], cs[7] = 1.0, (xm if math.isnan(ctrl[5]) else ctrl[5])
        if cs[4] != 0.0:
            v = -(ctrl[6] * (xm - cs[7]) + ctrl[7] * e + ctrl[8] * xd_hat + ctrl[9] * ad_hat)
            if abs(e) > ctrl[2] and cs[5] == 0.0:
                cs[5] = 4.0
    if cs[5] == 0.0:
        # The travel window [window_lo, window_hi], latched until a reset. At 0 V the cart
        # still coasts (back-EMF braking and B_eq give a time constant of ~0.1 s: from 1 m/s
        # it runs ~0.1 m on) and a swinging pendulum pushes it to and fro. So the window also
        # trips when the cart, were the motor cut now, could leave it: its rest position, plus
        # the fast mode's way there, plus the envelope of the coupled mode (linear model).
        if xm > rig[4] or xm < rig[15]:
            cs[5] = 1.0
        elif mode == MODE_BALANCE and (xm + BALANCE_LOOKAHEAD_S * xd_hat > rig[4]
                                       or xm + BALANCE_LOOKAHEAD_S * xd_hat < rig[15]):
            # the balance has no coasting model (the inverted pendulum's would fall with the motor cut): the
            # window is judged where the braking cart would stop, so a cart running at its edge stops before it
            cs[5] = 2.0
        elif rig[14] != 0.0 and mode != MODE_BALANCE:  # its modes are the hanging pendulum's
            r, f, pre, pim = 0.0, 0.0, 0.0, 0.0
            for j in range(4):
                s_j = xm if j == 0 else (am if j == 1 else (xd_hat if j == 2 else ad_hat))
                r += rig[17 + j] * s_j
                f += rig[21 + j] * s_j
                pre += rig[25 + j] * s_j
                pim += rig[29 + j] * s_j
            osc = 2.0 * math.sqrt(pre * pre + pim * pim)
            if r + max(0.0, f) + osc > rig[4] or r + min(0.0, f) - osc < rig[15]:
                cs[5] = 2.0
        if cs[5] == 0.0 and not abs(v) <= rig[16]:  # NaN fails every comparison: a broken law trips, never -v_max
            cs[5] = 3.0
    vmax = rig[3]
    va = min(vmax, max(-vmax, v))
    if cs[5] != 0.0 or not abs(v) <= rig[16]:
        va = 0.0
    res[0], res[1], res[2], res[3] = v, va, xd_hat, ad_hat


@njit(cache=True, nogil=True)
def advance(n, k0, x, cs, st, ctrl, phys, rig, filt, A, B, k_tap, tap, stream, rec_every, out):
    """Run plant and controller for n samples from sample k0; record every rec_every-th."""
    dt = rig[0]
    meas = np.empty(2)
    res = np.empty(4)
    r = 0
    for j in range(n):
        k = k0 + j
        t = k * dt
        if k == k_tap:
            x[3] += tap
        measure(x, rig, stream, k, meas)
        control(meas[0], meas[1], x[2], x[3], t, ctrl, cs, filt, rig, res)
        va = res[1]
        if j % rec_every == 0 and r < out.shape[0]:
            out[r, 0], out[r, 1], out[r, 2], out[r, 3] = t, x[0], x[1], meas[0]
            out[r, 4], out[r, 5], out[r, 6] = meas[1], res[0], va
            r += 1
        if abs(va) > st[0]:
            st[0] = abs(va)
        if abs(res[0]) > rig[3]:
            st[2] += 1.0
            if math.isnan(st[3]):
                st[3] = t
        if cs[5] != 0.0 and math.isnan(st[4]):
            st[4] = t
            st[7] = cs[5]
        hit = plant_step(x, va, phys, rig, A, B)
        if abs(x[0]) > st[1]:
            st[1] = abs(x[0])
        if hit != 0 and math.isnan(st[5]):
            st[5] = t + dt
            st[6] = hit
    return r


@njit(cache=True, nogil=True, parallel=True)
def advance_batch(n, X, CS, ST, CTRL, phys, rig, filt, A, B, k_tap, tap, rec_every, OUT):
    """advance() for many designs at once, one design per row, spread over the cores."""
    for d in prange(X.shape[0]):
        advance(n, 0, X[d], CS[d], ST[d], CTRL[d], phys, rig, filt, A, B, k_tap, tap, d, rec_every, OUT[d])
