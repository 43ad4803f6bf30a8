"""Fake ``quanser.hardware``: exactly the HIL calls that backend/plants/quanser.py makes.

The fake board is wired to gantry_core's twin plant, so counts move as a real
cart and pendulum would. Tests can make the watchdog expire (a stall) or any
call raise HILError.
"""

from __future__ import annotations

import math
import time
from typing import ClassVar

import numpy as np

from gantry_core.twin import RigConfig, TwinPlantCore

K_EC = 22.75e-6
K_EP = 2 * math.pi / 4096


class HILError(Exception):
    def __init__(self, error_code: int) -> None:
        super().__init__(f"HIL error {error_code}")
        self.error_code = error_code


class Clock:
    HARDWARE_CLOCK_0 = 0


class HIL:
    boards: ClassVar[list[HIL]] = []  # every board opened, for the tests to inspect
    fail_on: ClassVar[dict[str, int]] = {}  # method name -> error code to raise
    stall_after_reads: ClassVar[int | None] = None  # the watchdog expires after this many reads

    def __init__(self, card_type: str, card_identifier: str) -> None:
        self._check("open")
        self.card_type, self.card_identifier = card_type, card_identifier
        self.calls: list[str] = []
        self.analog = [0.0]
        self.watchdog_timeout_s: float | None = None
        self.watchdog_expiration: list[float] | None = None
        self.task_running = False
        self.closed = False
        self.reads = 0
        self.plant = TwinPlantCore(rig=RigConfig(K_EC=0.0, K_EP=0.0))
        self.offset = [0, 0]
        HIL.boards.append(self)

    def _check(self, name: str) -> None:
        if name in HIL.fail_on:
            raise HILError(HIL.fail_on[name])

    def _counts(self) -> list[int]:
        return [round(self.plant.x[0] / K_EC) - self.offset[0], round(self.plant.x[1] / K_EP) - self.offset[1]]

    def set_encoder_counts(self, channels, num_channels, buffer):  # type: ignore[no-untyped-def]
        self._check("set_encoder_counts")
        self.calls.append("set_encoder_counts")
        raw = self._counts()
        for i, ch in enumerate(channels[:num_channels]):
            self.offset[int(ch)] += raw[int(ch)] - int(buffer[i])

    def write_analog(self, channels, num_channels, buffer):  # type: ignore[no-untyped-def]
        self._check("write_analog")
        self.calls.append("write_analog")
        if abs(float(buffer[0])) > 10.0:
            raise HILError(-1)  # a real DAC would clip; the adapter must never send this
        self.analog[0] = float(buffer[0])

    def watchdog_set_analog_expiration_state(self, channels, num_channels, buffer):  # type: ignore[no-untyped-def]
        self.calls.append("watchdog_set_analog_expiration_state")
        self.watchdog_expiration = [float(b) for b in buffer[:num_channels]]

    def watchdog_start(self, timeout):  # type: ignore[no-untyped-def]
        self.calls.append("watchdog_start")
        self.watchdog_timeout_s = float(timeout)

    def watchdog_reload(self) -> bool:
        if HIL.stall_after_reads is not None and self.reads > HIL.stall_after_reads:
            self.analog[0] = (self.watchdog_expiration or [0.0])[0]  # the board zeroes the motor itself
            return False
        return True

    def watchdog_stop(self) -> None:
        self.calls.append("watchdog_stop")
        self.watchdog_timeout_s = None

    def task_create_encoder_reader(self, samples_in_buffer, channels, num_channels):  # type: ignore[no-untyped-def]
        self.calls.append("task_create_encoder_reader")
        return object()

    def task_start(self, task, clock, frequency, num_samples):  # type: ignore[no-untyped-def]
        self.calls.append("task_start")
        self.frequency = frequency
        self.task_running = True

    def task_read_encoder(self, task, num_samples, buffer):  # type: ignore[no-untyped-def]
        """Blocks until the hardware clock's next tick, as the real call does."""
        self._check("task_read_encoder")
        if self.reads == 0:
            self._t0 = time.monotonic()
        ahead = self.reads / self.frequency - (time.monotonic() - self._t0)
        if ahead > 0.002:
            time.sleep(ahead)
        if self.reads:
            self.plant.apply(self.analog[0])  # the hardware clock ticks: one sample of motion
        self.reads += 1
        buffer[:2] = np.array(self._counts(), dtype=np.int32)

    def task_stop(self, task) -> None:  # type: ignore[no-untyped-def]
        self.calls.append("task_stop")
        self.task_running = False

    def task_delete(self, task) -> None:  # type: ignore[no-untyped-def]
        self.calls.append("task_delete")

    def close(self) -> None:
        self.calls.append("close")
        self.closed = True
