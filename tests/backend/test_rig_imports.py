"""What a rig process imports: the twin, not the design tools (python-control, scipy.signal). It imports them
at every board session's start (about 1.8 s of CPU: benchmarks/rig_start.py), and one imported later, after the
worker froze the collector's view with loops running, would stall them."""

from __future__ import annotations

import subprocess
import sys

import pytest

# a fresh interpreter: the rig worker and both plants imported, the kernels warmed as the worker warms them, a twin
# plant stepped, and then what is loaded
RIG = """
import sys
from backend.plants.sim import SimPlant
import backend.plants.hil_double, backend.rig.worker as w
from backend.settings import Settings
cfg = Settings().worker_config("sim", server_pid=None)
w.warm_up(cfg)
plant = SimPlant(cfg.rig, cfg.params, speed=1000.0)
for _ in range(200):
    plant.read()
    plant.write(1.0)
print(sorted(m for m in ("control", "scipy.signal") if m in sys.modules))
"""


def test_a_rig_process_imports_neither_python_control_nor_scipy_signal():
    out = subprocess.run([sys.executable, "-c", RIG], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout + out.stderr


def test_gantry_cores_design_tools_are_there_when_asked_for():
    import gantry_core

    assert gantry_core.place_gains.__module__ == "gantry_core.design"
    assert gantry_core.design.__name__ == "gantry_core.design"  # the submodule, as an eager import made it
    assert {"bode", "lqr_gains", "analysis"} <= set(dir(gantry_core))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        gantry_core.nope  # noqa: B018
