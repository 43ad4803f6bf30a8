"""Configuration of the digital twin: the rig's limits and sensors, controllers, scenarios."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DimensionError, ParameterError
from ..params import GantryParams
from . import _kernel as kn


def tustin(A: NDArray[np.float64], B: NDArray[np.float64], C: NDArray[np.float64], D: NDArray[np.float64],
           dt: float) -> tuple[NDArray[np.float64], ...]:
    """``scipy.signal.cont2discrete(..., method="bilinear")``'s four matrices, by its own formulas (the
    generalised bilinear transform at alpha = 1/2). Written here for the rig process's start: importing
    scipy.signal costs about 1.1 s of CPU in every rig process (twice numba's), for a 2 x 2 solve; tested
    against scipy to 1e-12 (tests/core/test_twin.py)."""
    ima = np.eye(A.shape[0]) - 0.5 * dt * A
    Ad = np.linalg.solve(ima, np.eye(A.shape[0]) + 0.5 * dt * A).astype(np.float64)
    Bd = np.linalg.solve(ima, dt * B).astype(np.float64)
    Cd = np.linalg.solve(ima.T, C.T).T.astype(np.float64)
    return Ad, Bd, Cd, (D + 0.5 * C @ Bd).astype(np.float64)


def _positive(name: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ParameterError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, got {value}")


@dataclass(frozen=True)
class RigConfig:
    """The hardware facts the twin reproduces (defaults from ``ip02-spg.md``).

    Parameters
    ----------
    sample_rate_hz : float
        Controller rate (1 kHz QUARC default), Hz.
    v_max : float
        DAC voltage limit, V.
    x_max_m : float
        The report's software limit X_MAX from the start position, m (symmetric).
    track_travel_m, start_from_left_m : float
        Cart travel between the end stops, and where the cart starts from the left stop, m.
    stop_margin_m : float
        The travel window keeps this far from each end stop, m. The window is X_MAX
        intersected with the track less this margin (see :attr:`window_m`): with the
        defaults, -0.05 m to +0.6 m, since the left stop is only 0.1 m from the start.
    K_EC, K_EP : float
        Encoder resolutions, m/count and rad/count (0 turns quantisation off).
    velocity_filter : bool
        Estimate velocities with the lab's second-order filtered derivative (else ideal).
    filter_cutoff_rad_s, filter_damping : float
        That filter's cut-off (2 pi 10 rad/s) and damping (0.9).
    noise_x_m, noise_alpha_rad : float
        Standard deviation of Gaussian sensor noise (seeded).
    plant : {"nonlinear", "linear"}
        Report eq. (1) or its linearisation eq. (2).
    substeps : int
        RK4 steps per sample.
    coast_guard : bool
        Also trip X_MAX when the cart, coasting at 0 V, would stop beyond it.
    window_guard : bool
        Trip when the cart leaves the travel window (or, with ``coast_guard``, would coast out of it). Off
        only for the rig's own slow move back into the window from outside it (the track's end stops stay).
    """

    sample_rate_hz: float = 1000.0
    v_max: float = 10.0
    x_max_m: float = 0.6
    track_travel_m: float = 0.814
    start_from_left_m: float = 0.1
    K_EC: float = 22.75e-6
    K_EP: float = 2 * math.pi / 4096
    velocity_filter: bool = True
    filter_cutoff_rad_s: float = 2 * math.pi * 10
    filter_damping: float = 0.9
    noise_x_m: float = 0.0
    noise_alpha_rad: float = 0.0
    seed: int = 0
    plant: Literal["nonlinear", "linear"] = "nonlinear"
    substeps: int = 1
    coast_guard: bool = True
    stop_margin_m: float = 0.05
    window_guard: bool = True

    def __post_init__(self) -> None:
        _positive("sample_rate_hz", self.sample_rate_hz)
        _positive("v_max", self.v_max)
        _positive("x_max_m", self.x_max_m)
        _positive("track_travel_m", self.track_travel_m)
        _positive("filter_cutoff_rad_s", self.filter_cutoff_rad_s)
        _positive("filter_damping", self.filter_damping)
        for name in ("K_EC", "K_EP", "noise_x_m", "noise_alpha_rad"):
            _positive(name, getattr(self, name), allow_zero=True)
        if not 0 <= self.start_from_left_m <= self.track_travel_m:
            raise ParameterError(
                f"start_from_left_m must lie on the track (0 to {self.track_travel_m} m), got {self.start_from_left_m}"
            )
        _positive("stop_margin_m", self.stop_margin_m, allow_zero=True)
        lo, hi = self.window_m
        if not lo < 0.0 < hi:
            raise ParameterError(
                f"the travel window {lo:+.3f} to {hi:+.3f} m must contain the start position 0: check x_max_m, "
                f"start_from_left_m and stop_margin_m"
            )
        if self.plant not in ("nonlinear", "linear"):
            raise ParameterError(f"plant must be 'nonlinear' or 'linear', got {self.plant!r}")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 100):
            raise ParameterError(f"substeps must be an integer from 1 to 100, got {self.substeps}")

    @property
    def dt_s(self) -> float:
        """Sample time, s."""
        return 1.0 / self.sample_rate_hz

    @property
    def stops_m(self) -> tuple[float, float]:
        """Positions of the left and right end stops relative to the start, m."""
        return -self.start_from_left_m, self.track_travel_m - self.start_from_left_m

    @property
    def window_m(self) -> tuple[float, float]:
        """The travel window (lowest, highest cart position allowed), m, relative to the start."""
        left, right = self.stops_m
        return max(-self.x_max_m, left + self.stop_margin_m), min(self.x_max_m, right - self.stop_margin_m)

    @property
    def v_absurd(self) -> float:
        """A command beyond this (V) is no control law's honest output: 0 V and a trip."""
        return 100.0 * self.v_max

    def filter_vector(self) -> NDArray[np.float64]:
        """The velocity filter ``wc^2 s / (s^2 + 2 zeta wc s + wc^2)`` discretised (Tustin)."""
        wc, z = self.filter_cutoff_rad_s, self.filter_damping
        Ac = np.array([[0.0, 1.0], [-wc * wc, -2 * z * wc]])
        Bc = np.array([[0.0], [1.0]])
        Cc = np.array([[0.0, wc * wc]])
        Ad, Bd, Cd, Dd = tustin(Ac, Bc, Cc, np.zeros((1, 1)), self.dt_s)
        ss = np.linalg.solve(np.eye(2) - Ad, Bd).reshape(-1)  # filter state at rest for a unit input
        return np.concatenate([Ad.reshape(-1), Bd.reshape(-1), Cd.reshape(-1), Dd.reshape(-1), ss])

    def rig_vector(self, params: GantryParams | None = None) -> NDArray[np.float64]:
        left, right = self.stops_m
        lo, hi = self.window_m if self.window_guard else (-math.inf, math.inf)
        coast = self.coast_guard and self.window_guard
        return np.array([
            self.dt_s, self.K_EC, self.K_EP, self.v_max, hi, left, right, self.noise_x_m,
            self.noise_alpha_rad, float(self.seed), float(self.velocity_filter), float(self.plant == "linear"),
            0.0, float(self.substeps), coast_time_s(params or GantryParams()) if coast else 0.0, lo,
            self.v_absurd, *coast_rows(params or GantryParams()).reshape(-1),
        ])


def coast_rows(params: GantryParams) -> NDArray[np.float64]:
    """Where the cart would go if the motor went off now: rows that map ``[x, alpha, xdot, alphadot]`` to the
    modal parts of x(t) at 0 V (report eq. 2): the rest position, the fast real mode, and the real and
    imaginary parts of the pendulum's coupled mode (whose envelope is twice its modulus).

    Returns a (4, 4) array; the rows of the rest position, the fast mode and twice the real part sum to
    ``[1, 0, 0, 0]``: at t = 0 the parts add up to the present position.
    """
    from ..model import state_matrices

    A, _ = state_matrices(params)
    lam, V = np.linalg.eig(A)
    Vinv = np.linalg.inv(V)
    rows = V[0, :, None] * Vinv  # x(t) = sum_i rows[i] @ s * exp(lam_i t)
    i0 = int(np.argmin(np.abs(lam)))
    real = [i for i in range(4) if i != i0 and abs(lam[i].imag) < 1e-9]
    osc = [i for i in range(4) if lam[i].imag > 1e-9]
    if len(real) != 1 or len(osc) != 1:
        raise ParameterError("the cart's coasting guard needs the model's modes: a rest mode, a real and a coupled pair")
    return np.stack([rows[i0].real, rows[real[0]].real, rows[osc[0]].real, rows[osc[0]].imag])


def coast_time_s(params: GantryParams) -> float:
    """Time constant of the cart coasting with the motor at 0 V, s: (M_c + M_p) / (B_eq + back-EMF)."""
    return (params.M_c + params.M_p) / (params.B_eq + params.back_emf_damping)


def phys_vector(params: GantryParams) -> NDArray[np.float64]:
    p = params
    return np.array([p.M_c, p.M_p, p.l_p, p.I_p, p.B_eq, p.B_p, p.g, p.force_per_volt, p.back_emf_damping])


# ---- controllers -----------------------------------------------------------------------------


def _gains(K: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    try:
        Kv = np.asarray(K, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DimensionError(f"{name} K must be a list of {n} numbers") from None
    if Kv.size != n:
        raise DimensionError(f"{name} K must have {n} entries, got {Kv.size}")
    if not np.all(np.isfinite(Kv)):
        raise DimensionError(f"{name} K must hold finite numbers")
    return Kv


@dataclass(frozen=True)
class ZeroVoltage:
    """Motor at 0 V (free swing with the cart free)."""

    def vector(self) -> NDArray[np.float64]:
        return _ctrl(kn.MODE_ZERO)


@dataclass(frozen=True)
class ConstantVoltage:
    """A constant voltage, V."""

    voltage_v: float

    def vector(self) -> NDArray[np.float64]:
        return _ctrl(kn.MODE_CONSTANT, constant_v=self.voltage_v)


@dataclass(frozen=True)
class SineVoltage:
    """``amplitude_v * sin(omega_rad_s * (t - t0_s))`` (report part ii)."""

    amplitude_v: float
    omega_rad_s: float
    t0_s: float = 0.0

    def __post_init__(self) -> None:
        _positive("amplitude_v", self.amplitude_v, allow_zero=True)
        _positive("omega_rad_s", self.omega_rad_s)

    def vector(self) -> NDArray[np.float64]:
        return _ctrl(kn.MODE_SINE, amplitude_v=self.amplitude_v, omega=self.omega_rad_s, t0=self.t0_s)


@dataclass(frozen=True)
class Regulator:
    """State feedback ``v = -K x_hat`` (report part iii), K of 4 gains.

    ``x_ref_m`` is the cart position it holds (0: the start position, as in the
    report); a live rig engages the regulator where the cart is.
    """

    K: tuple[float, ...]
    x_ref_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", tuple(float(k) for k in _gains(self.K, 4, "regulator")))
        if not math.isfinite(self.x_ref_m):
            raise ParameterError(f"x_ref_m must be finite, got {self.x_ref_m}")

    def vector(self) -> NDArray[np.float64]:
        return _ctrl(kn.MODE_REGULATOR, K=self.K, target=self.x_ref_m)


@dataclass(frozen=True)
class IntegralTracker:
    """Integral control to ``target_m`` (report part iv, eq. 18), K of 5 gains."""

    K: tuple[float, ...]
    target_m: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", tuple(float(k) for k in _gains(self.K, 5, "integral")))
        if not math.isfinite(self.target_m):
            raise ParameterError(f"target_m must be finite, got {self.target_m}")

    def vector(self) -> NDArray[np.float64]:
        return _ctrl(kn.MODE_INTEGRAL, K=self.K, target=self.target_m)

    def integral_start(self, x_m: float) -> float:
        """The integrator's value when the law is engaged with the cart at rest at ``x_m``.

        The report's law ``v = -(K1 x_c + K2 alpha + K3 xdot + K4 alphadot + K5 x_5)`` has no
        reference in its proportional part: engaged away from the start position with x_5 = 0, it
        would begin with ``-K1 x_c`` (-31 V from mid-track with Table 8's gains). Starting x_5 at
        ``-K1 x_c / K5`` makes it begin at 0 V, as if it had been holding the cart there (bumpless
        transfer). From the start position (x_c = 0) that is x_5 = 0, as in the report.

        >>> x5 = IntegralTracker((112.4, -28.2, 31.3, 9.0, -134.1)).integral_start(0.275)
        >>> round(x5, 4), abs(round(112.4 * 0.275 - 134.1 * x5, 9))
        (0.2305, 0.0)
        """
        return -self.K[0] * x_m / self.K[4] if self.K[4] != 0.0 else 0.0


@dataclass(frozen=True)
class Balance:
    """The inverted pendulum's balance (``gantry_core.sip``): ``v = -K [x_c - x_engaged, alpha_up, xdot_c,
    alphadot]``, the angle from upright, K of 4 gains.

    0 V until the pendulum is within ``engage_deg`` of upright (brought up by hand on a board); it then
    engages, holding the cart where it was (or at ``x_ref_m``: a prediction of a law engaged earlier), and
    trips (motor off, kind "fall") when the pendulum falls beyond ``fall_deg``.
    """

    K: tuple[float, ...]
    engage_deg: float = 10.0
    fall_deg: float = 20.0
    x_ref_m: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", tuple(float(k) for k in _gains(self.K, 4, "balance")))
        if not (math.isfinite(self.engage_deg) and math.isfinite(self.fall_deg)
                and 0.0 < self.engage_deg < self.fall_deg < 90.0):
            raise ParameterError(f"need 0 < engage_deg < fall_deg < 90, got {self.engage_deg} and {self.fall_deg}")
        if self.x_ref_m is not None and not math.isfinite(self.x_ref_m):
            raise ParameterError(f"x_ref_m must be finite, got {self.x_ref_m}")

    def vector(self) -> NDArray[np.float64]:
        v = _ctrl(kn.MODE_BALANCE, K=self.K, target=math.nan if self.x_ref_m is None else self.x_ref_m)
        v[1], v[2] = math.radians(self.engage_deg), math.radians(self.fall_deg)
        return v


ControllerSpec = ZeroVoltage | ConstantVoltage | SineVoltage | Regulator | IntegralTracker | Balance


def _ctrl(mode: int, constant_v: float = 0.0, amplitude_v: float = 0.0, omega: float = 0.0, t0: float = 0.0,
          target: float = 0.0, K: tuple[float, ...] = ()) -> NDArray[np.float64]:
    v = np.zeros(11)
    v[:6] = (mode, constant_v, amplitude_v, omega, t0, target)
    v[6 : 6 + len(K)] = K
    return v


@dataclass(frozen=True)
class Scenario:
    """What happens in a run: initial angle, optional tap, held cart, duration.

    Parameters
    ----------
    duration_s : float
        Length of the run, s.
    alpha0_rad : float
        Release angle (free swing, part i), rad.
    tap_alpha_dot_rad_s : float
        Impulse added to alphadot by a tap (part iii), rad/s; 0 for none.
    tap_at_s : float
        When the tap happens, s.
    hold_cart : bool
        Cart clamped to the track (part i's free swing).
    initial_state : tuple of 4 floats, optional
        Start from this state instead (e.g. the live rig's, to predict a command); overrides alpha0_rad.
    """

    duration_s: float = 10.0
    alpha0_rad: float = 0.0
    tap_alpha_dot_rad_s: float = 0.0
    tap_at_s: float = 0.0
    hold_cart: bool = False
    initial_state: tuple[float, float, float, float] | None = None

    def start_state(self) -> NDArray[np.float64]:
        """The state at t = 0."""
        if self.initial_state is not None:
            return np.array(self.initial_state, dtype=float)
        return np.array([0.0, self.alpha0_rad, 0.0, 0.0])

    def __post_init__(self) -> None:
        _positive("duration_s", self.duration_s)
        _positive("tap_at_s", self.tap_at_s, allow_zero=True)
        if not (math.isfinite(self.alpha0_rad) and math.isfinite(self.tap_alpha_dot_rad_s)):
            raise ParameterError("alpha0_rad and tap_alpha_dot_rad_s must be finite")
