"""A Quanser board (Q2-USB by default) as a Plant, through ``quanser.hardware.HIL``.

The SDK is imported only when a QuanserPlant is made: a machine without it can
run everything else. Encoder 0 is the cart, encoder 1 the pendulum, analog
output 0 the motor. The board's hardware clock paces the loop
(``task_read_encoder`` blocks until the next sample) and its watchdog zeroes
the motor by itself if the loop stops reloading it.
"""

from __future__ import annotations

import contextlib
import importlib
import math
from typing import Any

import numpy as np

from .base import PlantError, Sample

K_EC = 22.75e-6  # m/count, cart encoder
K_EP = 2 * math.pi / 4096  # rad/count, pendulum encoder


def _sdk(emulated: bool = False) -> Any:
    if emulated:  # the package's double of Quanser's published API, whatever SDK this machine has
        return importlib.import_module("backend.plants.hil_double")
    try:
        return importlib.import_module("quanser.hardware")
    except ImportError as exc:
        raise PlantError(
            "the Quanser SDK (quanser.hardware) is not installed: it ships with Quanser's QUARC / Quanser SDK, "
            "not on PyPI; install it on the machine wired to the board, or run with --backend sim"
        ) from exc


class QuanserPlant:
    """The real rig. Counts become SI; a HIL error sets 0 V and raises PlantError."""

    kind = "quanser"

    def __init__(self, board: str = "q2_usb", board_id: str = "0", sample_rate_hz: float = 1000.0,
                 watchdog_s: float = 0.1, v_max: float = 10.0, emulated: bool = False, motor_sign: float = 1,
                 cart_sign: float = 1, pendulum_sign: float = 1, k_ec: float = K_EC, amplifier_gain: float = 1.0) -> None:
        hw = _sdk(emulated)
        # the wiring as commissioning found it: counts to SI with these signs and K_EC; volts through the gain
        self._kx, self._ka = float(cart_sign) * k_ec, float(pendulum_sign) * K_EP
        self._v_out = float(motor_sign) / float(amplifier_gain)
        self._hw = hw
        self.sample_rate_hz = sample_rate_hz
        self.v_max = v_max
        self._enc = np.array([0, 1], dtype=np.uint32)
        self._aout = np.array([0], dtype=np.uint32)
        self._counts = np.zeros(2, dtype=np.int32)
        self._volts = np.zeros(1, dtype=np.float64)
        self._k = 0
        self._task = None
        self.closed = False
        try:
            self.card = hw.HIL(board, board_id)
            self.card.set_encoder_counts(self._enc, 2, np.zeros(2, dtype=np.int32))  # x_c = 0 where the cart starts
            self.card.write_analog(self._aout, 1, self._volts)
            self.card.watchdog_set_analog_expiration_state(self._aout, 1, np.zeros(1, dtype=np.float64))
            self._task = self.card.task_create_encoder_reader(int(sample_rate_hz), self._enc, 2)
        except hw.HILError as exc:
            self._fail(exc, "opening the board")
        self._watchdog_s = watchdog_s
        # a board double in lockstep (its clock moves only as the loop reads it): the loop's timing is not judged
        self.lockstep = bool(getattr(getattr(self, "card", None), "lockstep", False))

    def _start(self) -> None:
        """The hardware clock and the watchdog start with the loop's first read, not when the board opens."""
        self.card.watchdog_start(self._watchdog_s)
        self.card.task_start(self._task, self._hw.Clock.HARDWARE_CLOCK_0, self.sample_rate_hz, self._hw.HIL.INFINITE)

    @staticmethod
    def _message(exc: Any) -> str:
        get = getattr(exc, "get_error_message", None)
        return get() if callable(get) else str(exc)

    def _fail(self, exc: Any, doing: str) -> None:
        self.close()
        raise PlantError(f"Quanser board error {getattr(exc, 'error_code', '?')} while {doing}: "
                         f"{self._message(exc)}") from exc

    def read(self) -> Sample:
        try:
            if self._k == 0:
                self._start()
            self.card.task_read_encoder(self._task, 1, self._counts)  # blocks until the hardware clock ticks
            if not self.card.watchdog_reload():
                self.close()  # the board holds 0 V (the expiration state) until cleared: nothing more to write
                raise PlantError("the board's watchdog expired: the loop stalled and the motor was cut to 0 V")
        except self._hw.HILError as exc:
            self._fail(exc, "reading the encoders")
        t = self._k / self.sample_rate_hz
        self._k += 1
        return Sample(t, float(self._counts[0]) * self._kx, float(self._counts[1]) * self._ka)

    def write(self, volts: float) -> None:
        if self.closed:
            return
        v = float(volts)
        # min/max would map NaN to -v_max: a non-finite command is 0 V, never full reverse
        out = min(self.v_max, max(-self.v_max, v)) * self._v_out if math.isfinite(v) else 0.0
        self._volts[0] = min(10.0, max(-10.0, out))  # the board's own range, whatever the gain
        try:
            self.card.write_analog(self._aout, 1, self._volts)
        except self._hw.HILError as exc:
            self._fail(exc, "writing the motor voltage")

    def watchdog_test(self, volts: float = 0.5) -> dict[str, float | bool]:
        """Commissioning: stop reloading the watchdog for three timeouts with a small voltage out; the board
        must expire it (the motor held at the expiration state, 0 V) and refuse a reload; then it starts again.
        Runs in the loop's thread (the only one that touches the board). The three timeouts are the board's own
        samples, read and not reloaded (not a sleep of the host's: the loop goes on from the next sample, and a
        board double in lockstep, whose clock moves only as it is read, expires as a board does)."""
        self.write(volts)
        try:
            if self._k == 0:
                self._start()
            for _ in range(max(1, round(3 * self._watchdog_s * self.sample_rate_hz))):
                self.card.task_read_encoder(self._task, 1, self._counts)
                self._k += 1
            expired = bool(self.card.watchdog_is_expired())
            refused = not self.card.watchdog_reload()
            self.card.watchdog_clear()
            self.card.watchdog_start(self._watchdog_s)
            self.card.write_analog(self._aout, 1, np.zeros(1, dtype=np.float64))
        except self._hw.HILError as exc:
            self._fail(exc, "testing the watchdog")
        return {"expired": expired, "reload_refused": refused, "timeout_s": self._watchdog_s}

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        card = getattr(self, "card", None)
        if card is None:
            return
        for step in (
            lambda: card.write_analog(self._aout, 1, np.zeros(1, dtype=np.float64)),  # motor off first
            lambda: self._task is not None and card.task_stop(self._task),
            lambda: self._task is not None and card.task_delete(self._task),
            card.watchdog_stop,
            card.close,
        ):
            with contextlib.suppress(self._hw.HILError):  # keep going: every later step makes the rig safer
                step()
