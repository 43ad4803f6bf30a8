"""A twin that is not too perfect: its physics drawn within the rig's tolerances, its encoders noisy, seeded.

On a perfect twin "measured" equals "predicted" to 4-5 digits, which leaves a student nothing to discuss. A
real IP02 differs from its data sheet: its friction, its motor constants, its pendulum. ``ip02-spg.md`` gives
the nominal values only (and B_eq's two published values, 5.4 and 4.3 N s/m, with and without the cart's
weight, a spread of 20 %); the spreads below are this project's choice, stated so a report can print them:
viscous friction (B_eq, B_p) the widest, the motor's constants (K_t, K_m, R_m) a catalogue motor's 5 %, the
pendulum's make-up (M_p, l_p) what a scale and a ruler leave. Each parameter is drawn uniformly within
its spread from one seed; the encoders add Gaussian noise of half a count (standard deviation) on top of their
quantisation. The prediction keeps the nominal model, as for a real rig.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..params import GantryParams
from .config import RigConfig

# +/- fraction of the nominal value, uniform
TOLERANCES: dict[str, float] = {"B_eq": 0.15, "B_p": 0.25, "K_t": 0.05, "K_m": 0.05, "R_m": 0.05, "M_p": 0.02,
                                "l_p": 0.01}
NOISE_COUNTS = 0.5  # encoder noise, standard deviation in counts


@dataclass(frozen=True)
class Imperfection:
    """How a twin differs from its model: a seed, the spreads (fractions) and the encoders' noise (counts).

    Examples
    --------
    >>> p, rig, said = Imperfection(seed=7).draw(GantryParams(), RigConfig())
    >>> said["seed"], sorted(said["drawn"]) == sorted(TOLERANCES), rig.noise_alpha_rad > 0
    (7, True, True)
    >>> all(abs(d["deviation_pct"]) <= 100 * TOLERANCES[k] for k, d in said["drawn"].items())
    True
    >>> Imperfection(seed=7).draw(GantryParams(), RigConfig())[0] == p  # the same seed, the same twin
    True
    """

    seed: int
    tolerances: dict[str, float] = field(default_factory=lambda: dict(TOLERANCES))
    noise_counts: float = NOISE_COUNTS

    def draw(self, params: GantryParams, rig: RigConfig) -> tuple[GantryParams, RigConfig, dict[str, Any]]:
        """The twin's physics and sensors, and what was drawn (for the session's description and the report)."""
        rng = np.random.default_rng(self.seed)
        drawn: dict[str, dict[str, float]] = {}
        values: dict[str, float] = {}
        for name, tol in self.tolerances.items():
            nominal = float(getattr(params, name))
            value = nominal * (1.0 + float(rng.uniform(-tol, tol)))
            values[name] = value
            drawn[name] = {"nominal": nominal, "value": value, "deviation_pct": 100.0 * (value / nominal - 1.0),
                           "tolerance_pct": 100.0 * tol}
        twin = dataclasses.replace(params, **values)
        noisy = dataclasses.replace(rig, noise_x_m=self.noise_counts * rig.K_EC,
                                    noise_alpha_rad=self.noise_counts * rig.K_EP, seed=self.seed % (2**31))
        said = {"seed": self.seed, "drawn": drawn,
                "noise": {"counts_std": self.noise_counts, "x_m_std": noisy.noise_x_m,
                          "alpha_rad_std": noisy.noise_alpha_rad},
                "rule": "each parameter uniform within +/- its tolerance of the nominal value, from the seed; "
                        "Gaussian encoder noise on top of the quantisation; predictions use the nominal model"}
        return twin, noisy, said
