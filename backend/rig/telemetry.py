"""What the loop says of itself as its rows go out: how late its samples are (the last 10 s), the plant's lag,
the shadow twin's residual, and a gap where the outbox dropped rows rather than wait."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from gantry_core.commission import LATE_MS
from gantry_core.twin.shadow import ShadowTwin

from ..plants import Plant
from .outbox import Outbox
from .watch import ServerWatch

__all__ = ["LATE_S", "Telemetry"]
LATE_S = LATE_MS / 1e3  # a sample handled more than this after its due time counts as late (commissioning)


class Telemetry:
    def __init__(self, sid: str, out: Outbox, server: ServerWatch, publish: Callable[[dict[str, Any]], None]) -> None:
        self.sid, self.out, self.server, self.publish = sid, out, server, publish
        self.late = np.zeros(10_000)  # lateness of the last 10 s of samples (1 kHz), s
        self.samples = 0  # samples handled since the session began
        self.n_late = 0  # of them, handled more than LATE_S after their due time
        self.loop_stats: dict[str, float] = {}
        self.lag_s = 0.0
        self._gap_from: float | None = None

    def note(self, behind_s: float) -> None:
        """A sample handled behind_s after its due time."""
        self.late[self.samples % len(self.late)] = behind_s
        self.samples += 1
        if behind_s > LATE_S:
            self.n_late += 1

    def describe(self) -> dict[str, Any]:
        return {"lag_s": self.lag_s, "loop": self.loop_stats, "samples": self.samples, "samples_late": self.n_late}

    def flush(self, rows: np.ndarray, plant: Plant, shadow: ShadowTwin) -> None:
        if hasattr(plant, "lag_s"):
            self.lag_s = float(plant.lag_s)
        t0 = float(rows[0, 0])
        # wall_s: when the newest row left the loop (a client's sample-to-screen latency starts here)
        msg = {"sid": self.sid, "type": "rows", "rows": rows.tobytes(), "lag_s": self.lag_s, "wall_s": time.time()}
        if self.samples % 1000 < len(rows):  # once a second: how late the loop's samples were, over the last 10 s
            w = self.late[: min(self.samples, len(self.late))]
            self.loop_stats = {"late_p50_ms": 1e3 * float(np.percentile(w, 50)),
                               "late_p99_ms": 1e3 * float(np.percentile(w, 99)), "late_max_ms": 1e3 * float(w.max()),
                               "server_gap_max_ms": 1e3 * self.server.max_gap_s}
            msg["loop"] = self.loop_stats
        if shadow.active:  # the residual with the samples it belongs to (the page plots it)
            t, rx, ra = shadow.last
            self.publish({"type": "shadow", "t_s": t, "x_res_m": rx, "alpha_res_rad": ra})
        if self.out.rows(msg):
            if self._gap_from is not None:
                self.publish({"type": "gap", "t0_s": self._gap_from, "t1_s": t0})
                self._gap_from = None
        elif self._gap_from is None:
            self._gap_from = t0
