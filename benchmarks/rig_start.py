"""A rig process's start: what every board session (and every server's twin) waits for before its first sample.

1. CPU to import what a rig process imports, in a fresh interpreter: the rig's modules as they are (the twin,
   numba, numpy; python-control and scipy.signal imported only when asked for), beside the same with
   python-control and scipy.signal imported first, as gantry_core did before it imported them lazily.
2. A real rig process (RigLink, spawned as the server spawns it): the wall time from its start to its "ready"
   (imported, the twin's kernels loaded from numba's cache, the collector frozen).

    python benchmarks/rig_start.py [--quick]
"""

from __future__ import annotations

import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

RIG = "import backend.rig.worker, backend.plants.sim, backend.plants.hil_double"
EAGER = "import control, scipy.signal; " + RIG  # what a rig process imported before (gantry_core's eager imports)


def import_cpu(code: str) -> float:
    """The CPU seconds (user + system) of a fresh interpreter that runs ``code``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-c", code], check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def ready_s() -> float:
    """A real rig process, from its start to its "ready"."""
    from backend.rig.link import RigLink
    from backend.settings import Settings

    cfg = Settings().worker_config("sim", server_pid=0)
    t0 = time.perf_counter()
    link = RigLink(cfg, lambda m: None, name="bench")
    try:
        while not link.ready:
            assert time.perf_counter() - t0 < 60, "the rig process never said it was ready"
            time.sleep(0.005)
        return time.perf_counter() - t0
    finally:
        link.close()


def main() -> None:
    n = 3 if "--quick" in sys.argv else 7
    import_cpu(RIG)  # the page cache warm for both
    rig, eager = [], []
    for _ in range(n):  # interleaved: the machine's noise falls on both alike
        rig.append(import_cpu(RIG))
        eager.append(import_cpu(EAGER))
    r, e = statistics.median(rig), statistics.median(eager)
    print(f"1. CPU to import a rig process's modules (median of {n}, fresh interpreters)")
    print(f"   as now (python-control, scipy.signal on demand)   {r * 1e3:7.0f} ms")
    print(f"   with python-control and scipy.signal (before)     {e * 1e3:7.0f} ms   ratio {e / r:4.1f}x")
    walls = [ready_s() for _ in range(n)]
    print(f"2. a real rig process, start to ready (median of {n}, min {min(walls):.2f} s)  {statistics.median(walls):.2f} s")


if __name__ == "__main__":
    main()
