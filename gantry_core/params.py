"""Physical parameters of the Quanser IP02 cart with a single pendulum (SPG).

Values are those of ``shared/reference/ip02-spg.md`` in SI units. Derived
quantities (the cart mass with the rotor inertia folded in, the pendulum's
inertias) are properties, so they can never go stale after an override.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

from .errors import ParameterError

PendulumLength = Literal["long", "medium"]

# name -> (unit, meaning); also the list of names an override may use.
PARAMETER_INFO: dict[str, tuple[str, str]] = {
    "R_m": ("ohm", "motor armature resistance"),
    "K_t": ("N m/A", "motor torque constant"),
    "K_m": ("V s/rad", "back-EMF constant"),
    "eta_m": ("1", "motor efficiency"),
    "eta_g": ("1", "gearbox efficiency"),
    "J_m": ("kg m^2", "rotor moment of inertia"),
    "K_g": ("1", "planetary gearbox ratio"),
    "r_mp": ("m", "motor pinion radius"),
    "M_c2": ("kg", "cart mass"),
    "M_w": ("kg", "extra cart weight (0 without it)"),
    "B_eq": ("N s/m", "viscous damping at the motor pinion"),
    "M_p": ("kg", "pendulum mass with T-fitting"),
    "L_p": ("m", "pendulum length, pivot to tip"),
    "l_p": ("m", "pivot to centre of mass"),
    "B_p": ("N m s/rad", "viscous damping at the pivot"),
    "g": ("m/s^2", "gravitational acceleration"),
}

DERIVED_INFO: dict[str, tuple[str, str]] = {
    "M_c": ("kg", "cart mass with the rotor inertia folded in"),
    "I_p": ("kg m^2", "pendulum inertia about its centre of mass, M_p L_p^2 / 12"),
    "J_p": ("kg m^2", "pendulum inertia about the pivot, I_p + M_p l_p^2"),
}

_PENDULUMS: dict[str, dict[str, float]] = {
    "long": {"M_p": 0.230, "L_p": 0.6413, "l_p": 0.3302},
    "medium": {"M_p": 0.127, "L_p": 0.3365, "l_p": 0.1778},
}
_CART_WEIGHT = {True: {"M_w": 0.37, "B_eq": 5.4}, False: {"M_w": 0.0, "B_eq": 4.3}}

# Parameters that may be zero (damping, an absent weight); all others must be > 0.
_MAY_BE_ZERO = {"M_w", "B_eq", "B_p"}


@dataclass(frozen=True)
class GantryParams:
    """Parameters of the IP02 + SPG rig (defaults: long pendulum, cart weight on).

    Parameters
    ----------
    R_m, K_t, K_m, eta_m, eta_g, J_m, K_g, r_mp : float
        Motor and gearbox: ohm, N m/A, V s/rad, 1, 1, kg m^2, 1, m.
    M_c2, M_w, B_eq : float
        Cart mass (kg), extra weight (kg), viscous damping (N s/m).
    M_p, L_p, l_p, B_p : float
        Pendulum mass (kg), length (m), pivot to centre of mass (m), pivot
        damping (N m s/rad).
    g : float
        Gravitational acceleration, m/s^2.

    Examples
    --------
    >>> p = GantryParams()
    >>> round(p.M_c, 4)
    1.0731
    >>> GantryParams.preset("medium", cart_weight=False).B_eq
    4.3
    """

    R_m: float = 2.6
    K_t: float = 7.683e-3
    K_m: float = 7.678e-3
    eta_m: float = 1.0
    eta_g: float = 1.0
    J_m: float = 3.90e-7
    K_g: float = 3.71
    r_mp: float = 6.35e-3
    M_c2: float = 0.57
    M_w: float = 0.37
    B_eq: float = 5.4
    M_p: float = 0.230
    L_p: float = 0.6413
    l_p: float = 0.3302
    B_p: float = 0.0024
    g: float = 9.81

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{field.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ParameterError(f"{field.name} must be finite, got {value}")
            if field.name in _MAY_BE_ZERO:
                if value < 0:
                    raise ParameterError(f"{field.name} must be >= 0, got {value}")
            elif value <= 0:
                raise ParameterError(f"{field.name} must be > 0, got {value}")
        for name in ("eta_m", "eta_g"):
            if getattr(self, name) > 1:
                raise ParameterError(f"{name} is an efficiency and must be <= 1, got {getattr(self, name)}")
        if self.l_p > self.L_p:
            raise ParameterError(
                f"l_p (pivot to centre of mass, {self.l_p} m) must not exceed L_p (length, {self.L_p} m)"
            )

    @classmethod
    def preset(cls, pendulum: PendulumLength = "long", cart_weight: bool = True, **overrides: float) -> GantryParams:
        """Parameters for a pendulum length and cart configuration, then overrides by name.

        Parameters
        ----------
        pendulum : {"long", "medium"}
            Which pendulum is fitted.
        cart_weight : bool
            Whether the 0.37 kg extra weight is on the cart (B_eq 5.4 N s/m, else 4.3).
        **overrides : float
            Any parameter of :data:`PARAMETER_INFO` by name, in SI units.
        """
        if pendulum not in _PENDULUMS:
            raise ParameterError(f"pendulum must be 'long' or 'medium', got {pendulum!r}")
        values: dict[str, Any] = {**_PENDULUMS[pendulum], **_CART_WEIGHT[bool(cart_weight)]}
        return cls().with_overrides(**values).with_overrides(**overrides)

    def with_overrides(self, **overrides: float) -> GantryParams:
        """A copy with some parameters replaced; unknown names are an error."""
        unknown = sorted(set(overrides) - set(PARAMETER_INFO))
        if unknown:
            derived = [n for n in unknown if n in DERIVED_INFO]
            hint = f" ({', '.join(derived)} derived, not settable)" if derived else ""
            raise ParameterError(
                f"unknown parameter(s) {', '.join(unknown)}{hint}; expected one of {', '.join(PARAMETER_INFO)}"
            )
        return dataclasses.replace(self, **overrides)

    @property
    def M_c(self) -> float:
        """Cart mass with the rotor inertia reflected through gearbox and pinion, kg."""
        return self.M_c2 + self.M_w + self.eta_g * self.K_g**2 * self.J_m / self.r_mp**2

    @property
    def I_p(self) -> float:
        """Pendulum inertia about its centre of mass (uniform rod, M_p L_p^2 / 12), kg m^2."""
        return self.M_p * self.L_p**2 / 12.0

    @property
    def J_p(self) -> float:
        """Pendulum inertia about the pivot, I_p + M_p l_p^2, kg m^2."""
        return self.I_p + self.M_p * self.l_p**2

    @property
    def force_per_volt(self) -> float:
        """Motor force on the cart per volt at standstill, N/V (from F_c of eq. 1)."""
        return self.eta_g * self.K_g * self.eta_m * self.K_t / (self.R_m * self.r_mp)

    @property
    def back_emf_damping(self) -> float:
        """Back-EMF damping on the cart, N s/m (the xdot_c term of F_c)."""
        return self.eta_g * self.K_g**2 * self.eta_m * self.K_t * self.K_m / (self.R_m * self.r_mp**2)

    def as_dict(self) -> dict[str, float]:
        """The settable parameters by name, in SI units."""
        return dataclasses.asdict(self)

    def derived(self) -> dict[str, float]:
        """The derived quantities by name, in SI units."""
        return {name: float(getattr(self, name)) for name in DERIVED_INFO}
