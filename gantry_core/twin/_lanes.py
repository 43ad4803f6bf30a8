"""The twin's batch kernel with the designs across SIMD lanes (struct of arrays): the same sampled-data loop as
``_kernel.advance``, one sample of every design in a block at a time, the loop over designs innermost.

Why a second kernel: ``advance_batch`` runs one design's 8,000 samples after another, scalar code full of
branches, and about half of each sample went to the C library's ``sin`` and ``cos`` (four calls each per
RK4 step). Here a block's state is one array, a row a quantity and a column a design (``S[X0, d]``,
``S[X1, d]``, ...), the branches are selects, and ``sin``/``cos`` are a polynomial (:func:`_sincos`), so LLVM
turns each loop over the designs into AVX2 code, four designs per instruction. It covers what the design
maps run (the regulator and the integral controller, noiseless encoders, the cart free); :func:`lanes_fit`
says when, and ``simulate_batch`` uses ``advance_batch`` otherwise. Checked against ``advance`` in
``tests/core/test_twin_lanes.py`` (the same metrics and events on designs that trip, saturate and hit a stop).

The arrays are ``_kernel``'s, one row a design (``X`` (N, 4), ``CS`` (N, 8), ``ST`` (N, 8), ``CTRL``
(N, 11), ``OUT`` (N, R, 7)); :func:`advance_lanes` runs the rows ``d0:d1`` and writes them back, so
threads may run disjoint blocks of the same arrays at once.
"""

from __future__ import annotations

import math

import llvmlite.binding as llvm  # type: ignore[import-untyped]
import numpy as np
from numba import njit

from . import _kernel as kn

# Every quantity of a block is a row of one array, and LLVM cannot tell that two rows never overlap: it
# vectorises a loop only behind a run-time check of each pair of rows it reads and writes, and by default gives
# up past 8 such checks (the control step has ~300). The checks cost a few compares per block and sample; the
# scalar loop cost 2.5 times as much (148 against 60 ns a design and sample, one thread). (llvmlite's
# documented way to set an LLVM option; it holds for the process, and only lets more loops vectorise.)
llvm.set_option("", "-runtime-memory-check-threshold=1024")
llvm.set_option("", "-vectorize-memory-check-threshold=1024")

# Cody-Waite reduction by pi/2 in two parts (fdlibm's pio2_1, 33 bits, so k * PIO2_1 is exact for |k| < 2^20,
# and pio2_1t = pi/2 - pio2_1), and fdlibm's minimax polynomials of sin and cos on [-pi/4, pi/4]
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00
_PIO2_1T = 6.07710050650619224932e-11
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _sincos(x):
    """(sin x, cos x) to within an ulp or two for |x| < 1e5 rad (the twin's angles stay within tens).

    Why not ``math.sin``: a call into the C library stops LLVM vectorising the loop around it (numba has no
    vector ``sin`` without Intel's SVML). Branch-free (the quadrant is chosen by selects) so that it
    vectorises; NaN and inf give NaN, as ``math.sin`` does. Checked against ``math.sin``/``math.cos`` in
    ``tests/core/test_twin_lanes.py``.
    """
    k = np.floor(x * _INV_PIO2 + 0.5)  # np.floor: a float (math.floor gives an int, and garbage for inf)
    r = (x - k * _PIO2_1) - k * _PIO2_1T
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6))))))
    q = k - 4.0 * np.floor(0.25 * k)  # the quadrant, 0 to 3
    odd = (q == 1.0) | (q == 3.0)
    sn = c if odd else s
    cs = s if odd else c
    sn = -sn if q >= 2.0 else sn
    cs = -cs if (q == 1.0) | (q == 2.0) else cs
    return sn, cs


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _d(x1, x2, x3, v, M, m, l, I, B_eq, B_p, g, a, b):
    """Report eq. (1), as ``_kernel._d`` writes it (the same operations in the same order), sin and cos
    from :func:`_sincos`."""
    s, c = _sincos(x1)
    F = a * v - b * x2
    den = (M + m) * I + M * m * l * l + m * m * l * l * s * s
    xdd = (-(I + m * l * l) * B_eq * x2 + m * l * B_p * c * x3 + (m * m * l * l * l + I * m * l) * s * x3 * x3
           + (I + m * l * l) * F + m * m * l * l * g * c * s) / den
    add = (m * l * c * B_eq * x2 - (M + m) * B_p * x3 - (M + m) * m * g * l * s
           - m * m * l * l * s * c * x3 * x3 - m * l * c * F) / den
    return xdd, add


def lanes_fit(ctrl_rows, rig_vector) -> bool:
    """Whether :func:`advance_lanes` covers these runs: regulator or integral laws, the nonlinear plant with the
    cart free, the velocity filter, noiseless encoders."""
    modes = ctrl_rows[:, 0]
    return bool(np.all((modes == kn.MODE_REGULATOR) | (modes == kn.MODE_INTEGRAL))
                and rig_vector[7] == 0.0 and rig_vector[8] == 0.0 and rig_vector[10] != 0.0
                and rig_vector[11] == 0.0 and rig_vector[12] == 0.0)


# the rows of a block's state S (rows, designs): one row a quantity, one column a design
X0, X1, X2, X3, FX0, FX1, FA0, FA1, X5, TRIP, STARTED = range(11)  # plant, filters, integral, latch (kn: x, cs)
K0, K1, K2, K3, K4, REF, TARGET, INTEG = range(11, 19)  # the law (see _control)
XM, AM, V, VA = range(19, 23)  # this sample's readings and voltages
PEAK, MAXX, NSAT, TSAT, TTRIP, TSTOP, SIDE, KIND = range(23, 31)  # kn's st
DA2, DA3, DB2, DB3, DC2, DC3 = range(31, 37)  # the RK4 stages' accelerations (see _rk4)
XD, AD = 37, 38  # the velocity estimates
ROWS = 39


@njit(cache=True, nogil=True, error_model="numpy")
def _control(S, t, dt, res_x, res_a, hi, lo, vmax, v_absurd, coast, filt, cr):
    """Measure and control every design of the block at time t (kn.measure, kn.control, kn.advance's stats).

    v = -(K0 (xm - ref) + K1 am + K2 xd + K3 ad + K4 x5) and x5 += integ dt (target - xm): the regulator is
    ref = its x_ref with K4 = integ = 0 (adding 0 * 0 changes no bit of v), the integral law ref = 0, integ = 1.
    """
    f0, f1, f2, f3, f4, f5, f6, f7, f8 = filt[0], filt[1], filt[2], filt[3], filt[4], filt[5], filt[6], filt[7], filt[8]
    g0, g1 = filt[9], filt[10]
    c0, c1, c2, c3, c4, c5, c6, c7 = cr[0], cr[1], cr[2], cr[3], cr[4], cr[5], cr[6], cr[7]
    c8, c9, c10, c11, c12, c13, c14, c15 = cr[8], cr[9], cr[10], cr[11], cr[12], cr[13], cr[14], cr[15]
    for d in range(S.shape[1]):
        # the encoders, quantised (noiseless: lanes_fit)
        xm = np.floor(S[X0, d] / res_x + 0.5) * res_x if res_x > 0.0 else S[X0, d]
        am = np.floor(S[X1, d] / res_a + 0.5) * res_a if res_a > 0.0 else S[X1, d]
        # the velocity filters, started at rest on the first measurement
        first = S[STARTED, d] == 0.0
        S[STARTED, d] = 1.0
        s0, s1 = (g0 * xm, g1 * xm) if first else (S[FX0, d], S[FX1, d])
        xd = f6 * s0 + f7 * s1 + f8 * xm
        n0, n1 = f0 * s0 + f1 * s1 + f4 * xm, f2 * s0 + f3 * s1 + f5 * xm
        S[FX0, d] = n0 if abs(n0) > 1e-200 else 0.0  # as kn._filter: no subnormal numbers
        S[FX1, d] = n1 if abs(n1) > 1e-200 else 0.0
        s0, s1 = (g0 * am, g1 * am) if first else (S[FA0, d], S[FA1, d])
        ad = f6 * s0 + f7 * s1 + f8 * am
        n0, n1 = f0 * s0 + f1 * s1 + f4 * am, f2 * s0 + f3 * s1 + f5 * am
        S[FA0, d] = n0 if abs(n0) > 1e-200 else 0.0
        S[FA1, d] = n1 if abs(n1) > 1e-200 else 0.0
        v = -(S[K0, d] * (xm - S[REF, d]) + S[K1, d] * am + S[K2, d] * xd + S[K3, d] * ad + S[K4, d] * S[X5, d])
        S[X5, d] += S[INTEG, d] * (dt * (S[TARGET, d] - xm))  # report eq. (18), forward Euler
        S[XM, d], S[AM, d], S[XD, d], S[AD, d], S[V, d] = xm, am, xd, ad, v
    for d in range(S.shape[1]):  # a second loop: see _rk4
        xm, am, xd, ad, v = S[XM, d], S[AM, d], S[XD, d], S[AD, d], S[V, d]
        # the travel window and the coasting cart's prediction, latched (kn.control)
        rr = c0 * xm + c1 * am + c2 * xd + c3 * ad
        ff = c4 * xm + c5 * am + c6 * xd + c7 * ad
        pre = c8 * xm + c9 * am + c10 * xd + c11 * ad
        pim = c12 * xm + c13 * am + c14 * xd + c15 * ad
        osc = 2.0 * math.sqrt(pre * pre + pim * pim)
        coasts = coast & ((rr + max(0.0, ff) + osc > hi) | (rr + min(0.0, ff) - osc < lo))
        bad = not abs(v) <= v_absurd  # NaN too
        new = 1.0 if ((xm > hi) | (xm < lo)) else (2.0 if coasts else (3.0 if bad else 0.0))
        tr = S[TRIP, d] if S[TRIP, d] != 0.0 else new
        S[TRIP, d] = tr
        va = 0.0 if ((tr != 0.0) | bad) else min(vmax, max(-vmax, v))
        S[VA, d] = va
        # the statistics (kn.advance)
        S[PEAK, d] = abs(va) if abs(va) > S[PEAK, d] else S[PEAK, d]
        sat = abs(v) > vmax
        S[NSAT, d] += 1.0 if sat else 0.0
        S[TSAT, d] = t if (sat & math.isnan(S[TSAT, d])) else S[TSAT, d]
        now = (tr != 0.0) & math.isnan(S[TTRIP, d])
        S[KIND, d] = tr if now else S[KIND, d]
        S[TTRIP, d] = t if now else S[TTRIP, d]


@njit(cache=True, nogil=True, error_model="numpy")
def _rk4(S, h, phys):
    """One RK4 step of h with each design's voltage held (kn.plant_step's stages, the same operations).

    A loop a stage, its derivatives kept in rows of S: one design's four stages are a chain of ~400 cycles
    (each waits for the last's sin, cos and division), and a loop of one stage leaves the CPU the next
    designs' stages to run meanwhile (twice as fast as the four stages in one loop, the same numbers).
    """
    M, m, l, I, B_eq, B_p, g, a, b = phys[0], phys[1], phys[2], phys[3], phys[4], phys[5], phys[6], phys[7], phys[8]
    nb = S.shape[1]
    for d in range(nb):
        S[DA2, d], S[DA3, d] = _d(S[X1, d], S[X2, d], S[X3, d], S[VA, d], M, m, l, I, B_eq, B_p, g, a, b)
    for d in range(nb):
        y1, y2, y3 = S[X1, d], S[X2, d], S[X3, d]
        b0, b1 = y2 + 0.5 * h * S[DA2, d], y3 + 0.5 * h * S[DA3, d]
        S[DB2, d], S[DB3, d] = _d(y1 + 0.5 * h * y3, b0, b1, S[VA, d], M, m, l, I, B_eq, B_p, g, a, b)
    for d in range(nb):
        y1, y2, y3 = S[X1, d], S[X2, d], S[X3, d]
        b1 = y3 + 0.5 * h * S[DA3, d]
        c0, c1 = y2 + 0.5 * h * S[DB2, d], y3 + 0.5 * h * S[DB3, d]
        S[DC2, d], S[DC3, d] = _d(y1 + 0.5 * h * b1, c0, c1, S[VA, d], M, m, l, I, B_eq, B_p, g, a, b)
    for d in range(nb):
        y1, y2, y3 = S[X1, d], S[X2, d], S[X3, d]
        a2, a3, b2, b3, c2, c3 = S[DA2, d], S[DA3, d], S[DB2, d], S[DB3, d], S[DC2, d], S[DC3, d]
        a0, a1 = y2, y3
        b0, b1 = y2 + 0.5 * h * a2, y3 + 0.5 * h * a3
        c0, c1 = y2 + 0.5 * h * b2, y3 + 0.5 * h * b3
        e0, e1 = y2 + h * c2, y3 + h * c3
        e2, e3 = _d(y1 + h * c1, e0, e1, S[VA, d], M, m, l, I, B_eq, B_p, g, a, b)
        S[X0, d] += h / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + e0)
        S[X1, d] = y1 + h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
        S[X2, d] = y2 + h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
        S[X3, d] = y3 + h / 6.0 * (a3 + 2.0 * b3 + 2.0 * c3 + e3)


@njit(cache=True, nogil=True, error_model="numpy")
def _stops(S, t_after, left, right):
    """The track's end stops, inelastic (kn.plant_step), and their statistics (kn.advance)."""
    for d in range(S.shape[1]):
        y0, y2 = S[X0, d], S[X2, d]
        hit = -1.0 if y0 < left else (1.0 if y0 > right else 0.0)
        S[X2, d] = max(y2, 0.0) if hit < 0.0 else (min(y2, 0.0) if hit > 0.0 else y2)
        y0 = left if hit < 0.0 else (right if hit > 0.0 else y0)
        S[X0, d] = y0
        S[MAXX, d] = abs(y0) if abs(y0) > S[MAXX, d] else S[MAXX, d]
        now = (hit != 0.0) & math.isnan(S[TSTOP, d])
        S[SIDE, d] = hit if now else S[SIDE, d]
        S[TSTOP, d] = t_after if now else S[TSTOP, d]


@njit(cache=True, nogil=True, error_model="numpy")
def advance_lanes(n, X, CS, ST, CTRL, phys, rig, filt, k_tap, tap, rec_every, OUT, d0, d1):
    """``advance_batch`` for the rows d0:d1 (see the module's docstring), every run from sample 0; returns the
    rows of OUT written."""
    nb = d1 - d0
    dt, res_x, res_a, vmax, hi, left, right = rig[0], rig[1], rig[2], rig[3], rig[4], rig[5], rig[6]
    n_sub, coast, lo, v_absurd = int(rig[13]), rig[14] != 0.0, rig[15], rig[16]
    cr = rig[17:33].copy()
    h = dt / n_sub
    S = np.zeros((ROWS, nb))
    for d in range(nb):
        i = d0 + d
        S[X0, d], S[X1, d], S[X2, d], S[X3, d] = X[i, 0], X[i, 1], X[i, 2], X[i, 3]
        S[FX0, d], S[FX1, d], S[FA0, d], S[FA1, d] = CS[i, 0], CS[i, 1], CS[i, 2], CS[i, 3]
        S[X5, d], S[TRIP, d], S[STARTED, d] = CS[i, 4], CS[i, 5], CS[i, 6]
        S[K0, d], S[K1, d], S[K2, d], S[K3, d] = CTRL[i, 6], CTRL[i, 7], CTRL[i, 8], CTRL[i, 9]
        if CTRL[i, 0] == kn.MODE_INTEGRAL:
            S[K4, d], S[TARGET, d], S[INTEG, d] = CTRL[i, 10], CTRL[i, 5], 1.0
        else:
            S[REF, d] = CTRL[i, 5]
        S[PEAK, d], S[MAXX, d], S[NSAT, d], S[TSAT, d] = ST[i, 0], ST[i, 1], ST[i, 2], ST[i, 3]
        S[TTRIP, d], S[TSTOP, d], S[SIDE, d], S[KIND, d] = ST[i, 4], ST[i, 5], ST[i, 6], ST[i, 7]
    r = 0
    for k in range(n):
        t = k * dt
        if k == k_tap:
            for d in range(nb):
                S[X3, d] += tap
        _control(S, t, dt, res_x, res_a, hi, lo, vmax, v_absurd, coast, filt, cr)
        if k % rec_every == 0 and r < OUT.shape[1]:
            for d in range(nb):
                o = OUT[d0 + d, r]
                o[0], o[1], o[2], o[3], o[4], o[5], o[6] = t, S[X0, d], S[X1, d], S[XM, d], S[AM, d], S[V, d], S[VA, d]
            r += 1
        for _ in range(n_sub):
            _rk4(S, h, phys)
        _stops(S, t + dt, left, right)
    for d in range(nb):
        i = d0 + d
        X[i, 0], X[i, 1], X[i, 2], X[i, 3] = S[X0, d], S[X1, d], S[X2, d], S[X3, d]
        CS[i, 0], CS[i, 1], CS[i, 2], CS[i, 3] = S[FX0, d], S[FX1, d], S[FA0, d], S[FA1, d]
        CS[i, 4], CS[i, 5], CS[i, 6] = S[X5, d], S[TRIP, d], S[STARTED, d]
        ST[i, 0], ST[i, 1], ST[i, 2], ST[i, 3] = S[PEAK, d], S[MAXX, d], S[NSAT, d], S[TSAT, d]
        ST[i, 4], ST[i, 5], ST[i, 6], ST[i, 7] = S[TTRIP, d], S[TSTOP, d], S[SIDE, d], S[KIND, d]
    return r
