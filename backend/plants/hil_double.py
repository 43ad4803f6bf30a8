"""A double of ``quanser.hardware`` written from Quanser's published Python API (shared/reference), not from
what backend/plants/quanser.py happens to call: anything else is an AttributeError, a wrong dtype a TypeError.
``gantry-lab serve --backend quanser-emulated`` runs the whole server on it (the hardware path without a board),
and the tests import it as ``quanser.hardware`` (tests/backend/fake_sdk).

Behind it, gantry_core's twin plant moves as a real cart and pendulum would; the hardware clock runs in real
time from ``task_start`` and keeps a backlog for a late reader; the watchdog expires on the wall clock and then
holds the analog outputs at their expiration state until cleared. A board's watchdog is a timer on the board: it
cuts the outputs at its deadline even when the host is stalled (by a hypervisor, say, with every thread of the
rig process, this double's too); the double notices later, but logs the cut at the deadline, as the board made
it. The double runs in whichever process opens the board (the rig process), so a test reaches it from outside
through two files named in the environment:

- ``GANTRY_HIL_DOUBLE_LOG``: every analog write is appended as ``<time.monotonic()> <volts>`` (within 5 ms), and
  ``closed`` when the board closes, so a test sees when the motor reached 0 V, across processes;
- ``GANTRY_HIL_DOUBLE_CONTROL``: a JSON file of faults, read again whenever it changes (FAULTS lists them):
  ``{"stall": true}`` (the loop stops reloading: the watchdog expires), ``{"fail_on": {"task_read_encoder":
  -1073}}``, ``{"cart_encoder_sign": -1}`` (an encoder wired the other way), ``{"motor_sign": -1}``, ...
  ``true_params`` (read when the board opens) makes the rig differ from the model: ``{"true_params":
  {"M_p": 0.276}}``, a pendulum 20 % heavier.
- ``GANTRY_HIL_DOUBLE_LOCKSTEP=1``: the board's clock is virtual and moves only as the host reads it (PX4's and
  AirSim's lockstep): ``task_read_encoder`` returns at once with the next sample, so the twin steps as fast as
  the CPU goes, and the watchdog, the host's stalls and its missed samples are counted in the board's time. A
  stalled VM cannot expire the watchdog then, and a 12 s commissioning takes a second or two; what lockstep
  cannot show is the loop's real-time timing (``lockstep`` is True on the object, so the adapter can tell).
  ``GANTRY_HIL_DOUBLE_SPEED=8`` caps it at 8 times real time (a server in the same process as its tests keeps up).
"""

from __future__ import annotations

import json
import math
import os
import random
import threading
import time
from typing import Any, ClassVar

import numpy as np

from gantry_core.params import GantryParams
from gantry_core.twin import RigConfig, TwinPlantCore

__all__ = ["FAULTS", "HIL", "QERR_BOARD_ALREADY_OPEN", "QERR_INVALID_TASK", "QERR_WATCHDOG_EXPIRED", "Clock", "HILError"]

# the faults a test (or a curious user) can switch on, and what a real rig would have wrong
FAULTS = {
    "motor_sign": "-1: the motor's leads reversed (positive volts drive the cart towards -x)",
    "amplifier_gain": "the amplifier's gain (1 on a healthy rig): the motor gets gain x the volts written",
    "motor_disconnected": "true: the motor gets nothing",
    "cart_encoder_sign": "-1: the cart's encoder counts the other way",
    "pendulum_encoder_sign": "-1: the pendulum's encoder counts the other way",
    "cart_counts_scale": "the cart encoder's counts per metre are this many times what the model's K_EC says",
    "pendulum_offset_deg": "the pendulum was this far from vertical when its counts were zeroed",
    "stuck_encoder": "'cart' or 'pendulum': that encoder's counts stop changing",
    "missed_samples": "the chance per sample that the host stalls 10 ms (the loop falls behind the clock)",
    "stall": "true: the host stalls for 3 watchdog timeouts every 50 samples",
    "fail_on": "{call name: error code}: that call raises HILError",
    "start_from_left_m": "where the cart stands on the track when the board opens, m from the left stop (0.1; "
                         "mid-track, 0.407, for the inverted pendulum)",
}

K_EC = 22.75e-6
K_EP = 2 * math.pi / 4096
QERR_BOARD_ALREADY_OPEN = -30
QERR_INVALID_TASK = -81
QERR_WATCHDOG_EXPIRED = -1073
_MESSAGES = {QERR_BOARD_ALREADY_OPEN: "The board is already open by another process or object.",
             QERR_INVALID_TASK: "The task handle is not valid.",
             QERR_WATCHDOG_EXPIRED: "The watchdog timer has expired."}


class _Log:
    """The write log, kept off the caller's thread: lines go to memory and a thread appends them to the file
    every 5 ms. A real board does no file I/O in the loop; a flushed write per sample could block the loop on a
    busy disk for longer than the watchdog's 100 ms. Each line carries the time of its write, not of its flush."""

    def __init__(self, path: str) -> None:
        self._file = open(path, "a")  # noqa: SIM115 - open for the board's lifetime, closed in close()
        self._lines: list[str] = []
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._flusher, name="hil-double-log", daemon=True)
        self._thread.start()

    def write(self, line: str) -> None:
        with self._lock:
            self._lines.append(line)

    def _flush(self) -> None:
        with self._lock:
            lines, self._lines = self._lines, []
        if lines:
            self._file.write("".join(lines))
            self._file.flush()

    def _flusher(self) -> None:
        while not self._done.wait(0.005):
            self._flush()

    def close(self) -> None:
        self._done.set()
        self._thread.join(timeout=2)
        self._flush()
        self._file.close()


class HILError(Exception):
    def __init__(self, error_code: int) -> None:
        super().__init__(error_code)
        self.error_code = error_code

    def get_error_message(self) -> str:
        return _MESSAGES.get(self.error_code, f"HIL error {self.error_code}")

    def __str__(self) -> str:
        return self.get_error_message()


class Clock:
    SYSTEM_CLOCK_4, SYSTEM_CLOCK_3, SYSTEM_CLOCK_2, SYSTEM_CLOCK_1 = -4, -3, -2, -1
    HARDWARE_CLOCK_0, HARDWARE_CLOCK_1, HARDWARE_CLOCK_2 = 0, 1, 2


def _arr(buf: Any, dtype: type, name: str) -> np.ndarray:
    a = np.asarray(buf)
    if a.dtype != np.dtype(dtype):
        raise TypeError(f"{name} must be {np.dtype(dtype).name}, got {a.dtype.name}")
    return a


class _Task:
    def __init__(self, samples_in_buffer: int, channels: np.ndarray) -> None:
        self.size, self.channels = samples_in_buffer, [int(c) for c in channels]
        self.t0: float | None = None
        self.frequency = 0.0
        self.read = 0  # samples handed to the reader so far
        self.deleted = False


class HIL:
    INFINITE: ClassVar[int] = -1
    _open_boards: ClassVar[set[tuple[str, str]]] = set()
    _instances: ClassVar[list[HIL]] = []

    def __init__(self, card_type: str | None = None, card_identifier: str | None = None) -> None:
        self._key: tuple[str, str] | None = None
        HIL._instances.append(self)
        if card_type is not None:
            self.open(card_type, card_identifier if card_identifier is not None else "0")

    # ---- opening ------------------------------------------------------------------------------

    def open(self, card_type: str, card_identifier: str) -> None:
        if self._key is not None:
            self.close()
        key = (card_type, str(card_identifier))
        if key in HIL._open_boards:
            raise HILError(QERR_BOARD_ALREADY_OPEN)
        HIL._open_boards.add(key)
        self._key = key
        self.lockstep = os.environ.get("GANTRY_HIL_DOUBLE_LOCKSTEP", "") not in ("", "0")
        self._board_t = 0.0  # the board's clock in lockstep, s (else the wall's monotonic clock)
        self._speed = float(os.environ.get("GANTRY_HIL_DOUBLE_SPEED") or "inf")  # lockstep's cap, x real time
        self._wall0 = 0.0
        self._control_path = os.environ.get("GANTRY_HIL_DOUBLE_CONTROL")
        self._control_mtime = 0.0
        self.faults: dict[str, Any] = {}
        self._poll_control(force=True)
        self.true_params = GantryParams(**self.faults.get("true_params", {}))
        self.plant = TwinPlantCore(params=self.true_params, rig=RigConfig(
            K_EC=0.0, K_EP=0.0, start_from_left_m=float(self.faults.get("start_from_left_m", 0.1))))
        # the physics behind the double is numba code: load (or compile) it now, as the board opens, not in the
        # loop's first sample, where the load (100-300 ms, seconds on a cold cache) would expire the watchdog
        TwinPlantCore(rig=RigConfig(K_EC=0.0, K_EP=0.0)).apply(0.0)
        self.analog = np.zeros(2)
        self.offset = np.zeros(2, dtype=np.int64)
        self._wd_timeout: float | None = None
        self._wd_last = 0.0
        self._wd_expired = False
        self._wd_state = np.zeros(2)
        self._tasks: list[_Task] = []
        self._ticks = 0  # hardware clock ticks the plant has moved through
        self.stop_ticks = 0  # ticks the cart spent against an end stop (for the tests: it never should)
        self.x_range = [math.inf, -math.inf]  # the cart's true travel, tick by tick (for the tests)
        self._stuck: dict[int, int] = {}
        self._rng = random.Random(0)
        path = os.environ.get("GANTRY_HIL_DOUBLE_LOG")
        self._log = _Log(path) if path else None

    def _now(self) -> float:
        """The board's clock: the wall's, or in lockstep the virtual one the reads move."""
        return self._board_t if self.lockstep else time.monotonic()

    def _away(self, seconds: float) -> None:
        """The host does nothing for ``seconds`` (a stall): the board's clock goes on without it."""
        if self.lockstep:
            self._board_t += seconds
        else:
            time.sleep(seconds)

    def close(self) -> None:
        if self._key is None:
            return
        HIL._open_boards.discard(self._key)
        self._key = None
        if self._log:
            self._log.write(f"{time.monotonic()} closed\n")
            self._log.close()
            self._log = None

    @staticmethod
    def close_all() -> None:
        for h in list(HIL._instances):
            h.close()

    def _check(self, name: str) -> None:
        if self._key is None:
            raise HILError(-1)  # QERR_INVALID_CARD_HANDLE: the board is not open
        code = self.faults.get("fail_on", {}).get(name)
        if code is not None:
            raise HILError(int(code))

    def _poll_control(self, force: bool = False) -> None:
        if not self._control_path:
            return
        try:
            mtime = os.stat(self._control_path).st_mtime
        except FileNotFoundError:
            return
        if force or mtime != self._control_mtime:
            self._control_mtime = mtime
            with open(self._control_path) as f:
                text = f.read()
            self.faults = json.loads(text) if text.strip() else {}

    # ---- immediate I/O ------------------------------------------------------------------------

    def _counts(self) -> np.ndarray:
        f = self.faults
        x = float(f.get("cart_encoder_sign", 1)) * float(f.get("cart_counts_scale", 1.0)) * self.plant.x[0]
        a = float(f.get("pendulum_encoder_sign", 1)) * self.plant.x[1] - math.radians(float(f.get("pendulum_offset_deg", 0)))
        raw = np.array([round(x / K_EC), round(a / K_EP)], dtype=np.int64)
        stuck = {"cart": 0, "pendulum": 1}.get(str(f.get("stuck_encoder", "")))
        if stuck is not None:
            raw[stuck] = self._stuck.setdefault(stuck, int(raw[stuck]))
        return raw - self.offset

    def _motor_volts(self) -> float:
        """What reaches the motor: the written volts through the amplifier and the leads."""
        f = self.faults
        if f.get("motor_disconnected"):
            return 0.0
        return float(self.analog[0]) * float(f.get("motor_sign", 1)) * float(f.get("amplifier_gain", 1.0))

    def read_encoder(self, channels: Any, num_channels: int, buffer: Any) -> None:
        self._check("read_encoder")
        ch, buf = _arr(channels, np.uint32, "channels"), _arr(buffer, np.int32, "buffer")
        counts = self._counts()
        for i in range(num_channels):
            buf[i] = counts[int(ch[i])]

    def set_encoder_counts(self, channels: Any, num_channels: int, buffer: Any) -> None:
        self._check("set_encoder_counts")
        ch, buf = _arr(channels, np.uint32, "channels"), _arr(buffer, np.int32, "buffer")
        raw = self._counts() + self.offset
        for i in range(num_channels):
            self.offset[int(ch[i])] = raw[int(ch[i])] - int(buf[i])

    def write_analog(self, channels: Any, num_channels: int, buffer: Any) -> None:
        self._check("write_analog")
        ch, buf = _arr(channels, np.uint32, "channels"), _arr(buffer, np.float64, "buffer")
        self._watchdog_tick()
        if self._wd_expired:
            raise HILError(QERR_WATCHDOG_EXPIRED)  # outputs stay at the expiration state until cleared
        for i in range(num_channels):
            v = float(buf[i])
            if not -10.0 <= v <= 10.0:
                raise HILError(-3)  # QERR_OUT_OF_RANGE: the adapter must never send this
            self.analog[int(ch[i])] = v
        if self._log:
            self._log.write(f"{time.monotonic()} {self.analog[0]}\n")

    # ---- the watchdog -------------------------------------------------------------------------

    def watchdog_set_analog_expiration_state(self, channels: Any, num_channels: int, buffer: Any) -> None:
        self._check("watchdog_set_analog_expiration_state")
        ch, buf = _arr(channels, np.uint32, "channels"), _arr(buffer, np.float64, "buffer")
        for i in range(num_channels):
            self._wd_state[int(ch[i])] = float(buf[i])

    def watchdog_start(self, timeout: float) -> None:
        self._check("watchdog_start")
        self._wd_timeout, self._wd_last, self._wd_expired = float(timeout), self._now(), False

    def _watchdog_tick(self) -> None:
        if self._wd_timeout is not None and not self._wd_expired and self._now() - self._wd_last > self._wd_timeout:
            self._wd_expired = True
            self.analog[:] = self._wd_state
            if self._log:  # the board's timer cut the outputs at its deadline, however late the host noticed
                # (in lockstep the board's clock is not the wall's: the cut is logged when it is made)
                at = time.monotonic() if self.lockstep else self._wd_last + self._wd_timeout
                self._log.write(f"{at} {self.analog[0]}\n")

    def watchdog_reload(self) -> bool:
        self._check("watchdog_reload")
        self._watchdog_tick()
        if self._wd_expired:
            return False
        self._wd_last = self._now()
        return True

    def watchdog_stop(self) -> None:
        self._wd_timeout = None

    def watchdog_is_expired(self) -> bool:
        self._watchdog_tick()
        return self._wd_expired

    def watchdog_clear(self) -> None:
        self._wd_expired = False
        self._wd_last = self._now()

    # ---- hardware-timed tasks -----------------------------------------------------------------

    def task_create_encoder_reader(self, samples_in_buffer: int, channels: Any, num_channels: int) -> _Task:
        self._check("task_create_encoder_reader")
        task = _Task(int(samples_in_buffer), _arr(channels, np.uint32, "channels")[:num_channels])
        self._tasks.append(task)
        return task

    def task_start(self, task: _Task, clock: int, frequency: float, num_samples: int) -> None:
        self._check("task_start")
        if task.deleted:
            raise HILError(QERR_INVALID_TASK)
        task.t0, task.frequency, task.read = self._now(), float(frequency), 0
        self._wall0 = time.monotonic()

    def task_read_encoder(self, task: _Task, num_samples: int, buffer: Any) -> int:
        """Blocks until num_samples more ticks of the hardware clock have happened; a late reader gets its backlog."""
        self._check("task_read_encoder")
        buf = _arr(buffer, np.int32, "buffer")
        if task.deleted or task.t0 is None:
            raise HILError(QERR_INVALID_TASK)
        if task.read % 50 == 0:
            self._poll_control()
            if self.faults.get("stall"):  # the host stalls: nothing reads, nothing reloads the watchdog
                self._away(3 * (self._wd_timeout or 0.1))
        if self._rng.random() < float(self.faults.get("missed_samples", 0.0)):
            self._away(0.010)  # the host away for 10 ms: the loop reads the clock's backlog late
        due = task.t0 + (task.read + num_samples - 1) / task.frequency
        if self.lockstep:  # the clock moves to the sample asked for (or stays, ahead, after a stall)
            self._board_t = max(self._board_t, due)
            ahead = (self._board_t - task.t0) / self._speed - (time.monotonic() - self._wall0)
            if ahead > 0.002:  # at most _speed times real time (sub-ms sleeps are not dependable)
                time.sleep(ahead)
        elif (wait := due - time.monotonic()) > 0:
            time.sleep(wait)
        n_ch = len(task.channels)
        for j in range(num_samples):
            tick = task.read + j
            while self._ticks < tick:  # the plant moves through every tick, with the output held in each
                self._watchdog_tick()
                if self.plant.apply(self._motor_volts()):
                    self.stop_ticks += 1
                x = float(self.plant.x[0])
                if x < self.x_range[0]:
                    self.x_range[0] = x
                if x > self.x_range[1]:
                    self.x_range[1] = x
                self._ticks += 1
            counts = self._counts()
            for c, ch in enumerate(task.channels):
                buf[j * n_ch + c] = counts[ch]
        task.read += num_samples
        return num_samples

    def task_stop(self, task: _Task) -> None:
        task.t0 = None

    def task_delete(self, task: _Task) -> None:
        task.deleted = True
