"""What this machine can promise a real-time loop: how late a thread wakes from a 1 ms sleep, alone and beside
two processes that spin on both cores, at normal priority, at nice -10 (the rig process's) and SCHED_FIFO.

Then the same with a board session's loop on the Quanser double (tests/backend/fake_sdk), set up as a rig
process sets itself up: its watchdog trips (a loop silent for 100 ms) and its lateness, by load.

A gap above 100 ms is one the board's watchdog would cut the motor for. If a SCHED_FIFO thread in a bare
process sees them beside the spinners, it is not our code that stalls but the machine (a hypervisor taking the
vCPUs back): no user-space priority prevents it, and the watchdog is what keeps the motor safe.

    .venv/bin/python benchmarks/machine.py [seconds per case, default 10]
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

PROBE = """
import os, sys, time
how = sys.argv[1]
try:
    if how == "nice -10":
        os.nice(-10)
    elif how == "SCHED_FIFO":
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
except (OSError, AttributeError) as exc:
    print("unavailable", exc)
    raise SystemExit
gaps, last = [], time.monotonic()
end = last + float(sys.argv[2])
while last < end:
    time.sleep(0.001)
    now = time.monotonic()
    gaps.append(now - last)
    last = now
print(" ".join(f"{g:.6f}" for g in gaps))
"""


BOARD = """
import gc, os, pathlib, sys, tempfile, time
sys.path.insert(0, sys.argv[2])
d = tempfile.mkdtemp()
os.environ["GANTRY_HIL_DOUBLE_LOG"], os.environ["GANTRY_HIL_DOUBLE_CONTROL"] = d + "/log", d + "/faults.json"
pathlib.Path(d + "/faults.json").write_text("{}")
os.nice(-10)
sys.setswitchinterval(0.001)
import numpy as np
from backend.plants.quanser import QuanserPlant
from backend.rig.outbox import Outbox
from backend.rig.loop import RigSession, ServerWatch
from gantry_core import GantryParams
from gantry_core.twin import RigConfig
gc.collect(); gc.freeze()
class Sent:
    def send(self, msg): pass
trips, sessions, late = 0, 0, []
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    out = Outbox(Sent())
    s = RigSession("b", QuanserPlant(), RigConfig(), GantryParams(), out, ServerWatch(1e9), 25.0, 1e9)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 5 and s._thread.is_alive():
        time.sleep(0.01)
    late.append(s.telemetry.late[: min(s.telemetry.samples, len(s.telemetry.late))].copy())
    trips += not s._thread.is_alive()
    sessions += 1
    s.close(); out.close()
ms = 1e3 * np.concatenate(late)
print(trips, sessions, np.percentile(ms, 99), ms.max())
"""


def probe(how: str, seconds: float) -> np.ndarray | str:
    out = subprocess.run([sys.executable, "-c", PROBE, how, str(seconds)], capture_output=True, text=True).stdout
    if out.startswith("unavailable"):
        return out.strip()
    return 1e3 * np.array([float(g) for g in out.split()])


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    print(f"{os.cpu_count()} CPUs; wake-up gaps of a 1 ms sleep over {seconds:g} s (ms)")
    print(f"{'load':<14}{'priority':<12}{'p50':>7}{'p99':>8}{'p99.9':>8}{'max':>8}{'> 50 ms':>9}{'> 100 ms':>10}")
    for load in ("idle", "2 spinners"):
        spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                    for _ in range(2 if load != "idle" else 0)]
        try:
            for how in ("normal", "nice -10", "SCHED_FIFO"):
                g = probe(how, seconds)
                if isinstance(g, str):
                    print(f"{load:<14}{how:<12}{g}")
                    continue
                p50, p99, p999 = np.percentile(g, [50, 99, 99.9])
                print(f"{load:<14}{how:<12}{p50:7.2f}{p99:8.2f}{p999:8.2f}{g.max():8.1f}"
                      f"{int((g > 50).sum()):9d}{int((g > 100).sum()):10d}")
        finally:
            for p in spinners:
                p.kill()
                p.wait()
        time.sleep(1.0)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print(f"\na board session's loop on the double (5 s sessions for {seconds:g} s): watchdog trips, lateness (ms)")
    print(f"{'load':<14}{'trips':>7}{'sessions':>10}{'p99':>8}{'max':>8}")
    for n in (0, 1, 2):
        spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
        try:
            out = subprocess.run([sys.executable, "-c", BOARD, str(seconds), os.path.join(root, "tests/backend/fake_sdk")],
                                 capture_output=True, text=True, cwd=root).stdout.split()
        finally:
            for p in spinners:
                p.kill()
                p.wait()
        trips, sessions, p99, worst = int(out[0]), int(out[1]), float(out[2]), float(out[3])
        print(f"{['idle', '1 spinner', '2 spinners'][n]:<14}{trips:7d}{sessions:10d}{p99:8.2f}{worst:8.1f}")
        time.sleep(1.0)


if __name__ == "__main__":
    main()
