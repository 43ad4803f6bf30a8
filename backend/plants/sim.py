"""The digital twin as a Plant, paced by the wall clock."""

from __future__ import annotations

import time

from gantry_core import GantryParams
from gantry_core.twin import RigConfig, TwinPlantCore

from .base import Sample


class SimPlant:
    """gantry_core's twin plant, one sample per read/write, keeping simulated time on the wall clock.

    ``speed`` > 1 runs the twin's clock that much faster than the wall's (a Bode sweep of minutes in
    seconds, at home or in tests); everything the loop measures is in the twin's own time, so the
    physics, the envelope and every measurement are the same at any speed.
    """

    kind = "sim"

    def __init__(self, rig: RigConfig, params: GantryParams | None = None, clock=time.monotonic,
                 sleep=time.sleep, speed: float = 1.0) -> None:
        self.core = TwinPlantCore(params, rig)
        self.sample_rate_hz = rig.sample_rate_hz
        self._clock, self._sleep = clock, sleep
        self.speed = float(speed)
        self._t0 = clock()
        self._volts = 0.0
        self._started = False
        self.end_stop = 0
        self.closed = False
        self._held_at: float | None = None

    @property
    def lag_s(self) -> float:
        """Wall clock minus simulated time, s (positive: the twin is behind)."""
        return self.speed * (self._clock() - self._t0) - self.core.t_s

    def read(self) -> Sample:
        """As the board's clock does: each read after the first is one sample later, the last voltage held."""
        if self._started:
            hit = self.core.apply(self._volts)
            if hit:
                self.end_stop = hit
        self._started = True
        ahead = (self.core.t_s - self.speed * (self._clock() - self._t0)) / self.speed  # wall seconds
        if ahead > 0.002:  # sleep in chunks of a few ms: sub-ms sleeps are not dependable
            self._sleep(ahead)
        x, a = self.core.measure()
        return Sample(self.core.t_s, x, a)

    def write(self, volts: float) -> None:
        self._volts = float(volts)

    # the twin's clock can stop (backend.rig.hold): while held no sample is due; the pacing then goes on from
    # where it stopped, never catching up the pause
    def hold(self) -> None:
        self._held_at = self._clock()

    def resume(self) -> None:
        if self._held_at is not None:
            self._t0 += self._clock() - self._held_at
            self._held_at = None

    def close(self) -> None:
        self.closed = True

    # the twin's own disturbances (a real pendulum is tapped by hand)
    def tap(self, alpha_dot_rad_s: float) -> None:
        self.core.tap(alpha_dot_rad_s)

    def release(self, alpha0_rad: float) -> None:
        self.core.hold_up(None)
        self.core.release(alpha0_rad)

    # the inverted pendulum (a session of kind ip02_sip): the twin's hand holds it up until a balance engages
    @property
    def held_up(self) -> bool:
        return self.core.held_up

    def hold_up(self, alpha_rad: float | None, x_m: float | None = None) -> None:
        self.core.hold_up(alpha_rad, x_m)

    def hold_cart(self, held: bool) -> None:
        self.core.hold_cart = held

    def state(self) -> tuple[float, float, float, float]:
        x = self.core.x
        return (float(x[0]), float(x[1]), float(x[2]), float(x[3]))
