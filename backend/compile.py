"""Compile the twin's kernels once, before anything else needs them: ``python -m backend.compile``.

numba compiles each kernel the first time a process calls it and keeps the machine code in its cache (the
kernels' ``__pycache__``, or ``NUMBA_CACHE_DIR``); every later process loads it in milliseconds. On a fresh
install nothing is cached yet, and every process that starts at once (the test workers' warm parents, the
rig processes of the first servers) compiles the same kernels side by side, 13 s of CPU each on a 2-core
machine. ``scripts/check`` runs this once, after the install and before the tests: each kernel is compiled
once, by one process. (``gantry-lab serve`` needs nothing of it: its rig process and design workers
compile what is missing at their warm-up.)
"""

from __future__ import annotations

import time


def compile_kernels() -> float:
    """Call every kernel once, with the argument types the lab uses (numba compiles per type signature):
    the run and the controller, a batch across lanes and a batch one design after another, a replay.
    Returns the seconds it took (about 13 s to compile, 3 s to load from a warm cache)."""
    t0 = time.perf_counter()
    import numpy as np

    from gantry_core import GantryParams
    from gantry_core.commission import replay
    from gantry_core.twin import Regulator, RigConfig, Scenario, simulate_batch

    from .rig.worker import WorkerConfig
    from .rig.worker import warm_up as warm_rig
    from .web.pool import warm_up as warm_designs

    warm_rig(WorkerConfig(kind="sim"))  # a rig process's: the plant's step and measurement, the controller
    warm_designs()  # a design worker's: a run, and a batch across SIMD lanes
    noisy = RigConfig(noise_x_m=1e-5, noise_alpha_rad=1e-4)  # noisy encoders: the batch one design at a time
    simulate_batch([Regulator((1.0, 0.0, 0.0, 0.0))], Scenario(0.01), rig=noisy)
    replay(np.zeros(10), [0.0, 0.0, 0.0, 0.0], GantryParams(), RigConfig())  # commissioning's and calibration's
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"the twin's kernels compiled or loaded in {compile_kernels():.1f} s")
