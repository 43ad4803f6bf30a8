"""``python -m backend.compile`` (scripts/check runs it before the tests) leaves every cached kernel of the twin
compiled: in a fresh cache, each kernel that numba keeps has its index, and a second run only loads them."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

from tests.conftest import cli_env

pytestmark = pytest.mark.deep  # a compile from nothing: 15-20 s of CPU


def cached_kernels() -> set[str]:
    """The kernels numba caches (``cache=True``), by module and name; inlined ones are compiled into their callers."""
    names = set()
    for module in ("gantry_core.twin._kernel", "gantry_core.twin._lanes"):
        for name, fn in vars(importlib.import_module(module)).items():
            if isinstance(fn, CPUDispatcher) and fn._cache.__class__.__name__ != "NullCache" \
                    and fn.targetoptions.get("inline", "never") == "never":
                names.add(f"{module.rsplit('.', 1)[1]}.{name}")
    return names


def test_a_fresh_compile_leaves_every_cached_kernel_compiled(tmp_path: Path) -> None:
    env = cli_env(NUMBA_CACHE_DIR=str(tmp_path))
    first = subprocess.run([sys.executable, "-m", "backend.compile"], env=env, capture_output=True, text=True,
                           timeout=300)
    assert first.returncode == 0, first.stderr
    indexed = {re.sub(r"-\d+\.py\d+\.nbi$", "", p.name) for p in tmp_path.rglob("*.nbi")}
    expected = cached_kernels()
    assert len(expected) >= 12 and expected <= indexed, expected - indexed
    compiled = len(list(tmp_path.rglob("*.nbc")))
    again = subprocess.run([sys.executable, "-m", "backend.compile"], env=env, capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr
    assert len(list(tmp_path.rglob("*.nbc"))) == compiled  # nothing compiled twice: all of it was there
    seconds = float(re.search(r"in ([\d.]+) s", again.stdout).group(1))  # type: ignore[union-attr]
    assert seconds < float(re.search(r"in ([\d.]+) s", first.stdout).group(1))  # type: ignore[union-attr]
