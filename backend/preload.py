"""What the forkserver imports and warms before its first fork (``children.context("forkserver")``).

Importing this module is its whole purpose: the forkserver can only import
modules before it forks. Everything a rig process or a design worker would
otherwise import and load itself (numpy, numba, python-control, the twin's
kernels for one run, a batch and a digital controller) is done here once, then
the collector is told to leave it alone (``gc.freeze``: a forked child's
collections then never walk these objects, and their pages stay shared).
"""

from __future__ import annotations

import gc

from .rig.worker import WorkerConfig
from .rig.worker import warm_up as _warm_rig
from .web.pool import warm_up as _warm_designs

_warm_rig(WorkerConfig(kind="sim"))
_warm_designs()
gc.collect()
gc.freeze()
