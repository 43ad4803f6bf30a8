"""Is anyone there? The web server (``ServerWatch``: its channel, its process, its heartbeats) and the operator
(``Liveness``: their heartbeats, their socket, an unattended twin run's lease). The loop stops a driven motor
the sample after either is gone."""

from __future__ import annotations

import contextlib
import os
import threading
import time
from dataclasses import dataclass

from gantry_core.twin import RigConfig

from ..clock import REAL, Clock
from . import balance as bal
from . import envelope as env

__all__ = ["LEASE_MAX_S", "Liveness", "ServerWatch", "raise_this_thread", "trip_detail"]


class ServerWatch:
    """Is the web server there? The loops stop a driven motor the sample after it is not.

    Three ways to tell, fastest first: its channel closed (it died: at once); its process stopped
    (frozen by SIGSTOP, a debugger, a suspended VM: seen within 5 ms from the OS's process table, on
    Linux); its heartbeats (every 10 ms) silent for ``timeout_s`` (hung while running). The last is
    deliberately generous: a server at full load can leave its heartbeat thread without the GIL for
    a quarter of a second (measured, benchmarks/safety.py), and a hung event loop also silences the
    operator's heartbeats, which stop the motor after 0.5 s.
    """

    def __init__(self, timeout_s: float, pid: int | None = None, clock: Clock = REAL) -> None:
        self.timeout_s = timeout_s
        self._clock = clock
        self.last = clock.now()
        self.gone = ""
        self.frozen = ""
        self.max_gap_s = 0.0  # the longest silence so far (reported with the loop's lateness)
        self._stat = f"/proc/{pid}/stat" if pid else ""
        if self._stat and os.path.exists(self._stat):  # Linux; elsewhere the channel and the heartbeat tell
            threading.Thread(target=self._watch_process, name="gantry-rig-server-watch", daemon=True).start()

    def _watch_process(self) -> None:
        while not self.gone:
            try:
                with open(self._stat) as f:
                    state = f.read().rsplit(")", 1)[1].split()[0]
            except (OSError, IndexError):
                state = "X"
            self.frozen = "" if state not in "TtZX" else (
                "the web server's process is stopped (frozen)" if state in "Tt" else "the web server's process is gone")
            time.sleep(0.005)

    def beat(self) -> None:
        now = self._clock.now()
        self.max_gap_s = max(self.max_gap_s, now - self.last)
        self.last = now

    def lost(self, now: float) -> str:
        if self.gone or self.frozen:
            return self.gone or self.frozen
        if now - self.last > self.timeout_s:
            return f"the web server has not spoken for {1000 * (now - self.last):.0f} ms"
        return ""


@dataclass
class Liveness:
    """The operator's signs: the last heartbeat, their socket, and an unattended twin run's lease."""

    timeout_s: float
    last_s: float
    socket_closed: bool = False
    lease_until_s: float = 0.0  # an unattended run on the twin: the server stands in for the operator until then

    def beat(self, now: float, lease_s: float = 0.0) -> None:
        """A sign of the operator; lease_s (at most LEASE_MAX_S; the rig passes it for the twin alone) excuses
        their absence for that long."""
        self.last_s = now
        self.socket_closed = False
        if lease_s > 0:
            self.lease_until_s = now + min(float(lease_s), LEASE_MAX_S)

    def lost(self, now: float) -> str:
        """Why the operator is lost ("" if they are there)."""
        if now < self.lease_until_s:
            return ""
        if self.socket_closed:
            return "the operator's connection closed while the motor was driven"
        if now - self.last_s > self.timeout_s:
            return (f"no sign of the operator for {now - self.last_s:.2f} s "
                    f"(heartbeats are due every {self.timeout_s:g} s) while the motor was driven")
        return ""


LEASE_MAX_S = 5.0  # the longest an unattended twin run's lease reaches ahead (renewed every 0.2 s)


def raise_this_thread() -> None:
    """The loop's thread ahead of every other thread and process, where the OS lets us (on Linux nice is per
    thread). In a rig process it already has the process's -10; a session run in another process (the tests'
    in-process sessions on the board double) gets it too, or a busy machine starves the loop past the watchdog."""
    if hasattr(os, "setpriority"):
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)


def trip_detail(why: str, x_m: float, v_cmd: float, rig: RigConfig, operator_lost: str, server_lost: str) -> str:
    """What a trip of the envelope says (the loop's guard: the window, a bad command, a fall, a lost operator or
    server)."""
    if why == "x_limit":
        return (f"cart at {x_m:+.3f} m: {env.window_text(rig)} left (or the coasting cart would leave it); "
                "motor cut to 0 V")
    if why == "bad_command":
        return f"the law asked for {v_cmd} V (non-finite or absurd): motor cut to 0 V"
    if why == "fall":
        return (f"the pendulum fell beyond {bal.FALL_DEG:g} deg from upright (cart at {x_m:+.3f} m): "
                "motor cut to 0 V")
    if why == "operator_lost":
        return operator_lost or "the operator was lost"
    return (server_lost or "the web server was lost") + "; motor cut to 0 V"
