"""How long the installed command takes to answer --help and --version, against importing the server it
no longer imports for them (python-control, numba, FastAPI): best and median of N runs, each a new process.

    .venv/bin/python benchmarks/cli.py [--quick]
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

COMMAND = Path(sys.executable).with_name("gantry-lab")


def timed(argv: list[str], n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    n = 3 if "--quick" in sys.argv else 10
    rows = [("gantry-lab --help", [str(COMMAND), "--help"]),
            ("gantry-lab --version", [str(COMMAND), "--version"]),
            ("gantry-lab serve --help", [str(COMMAND), "serve", "--help"]),
            ("python -c 'import backend.web.app' (what --help used to pay)", [sys.executable, "-c", "import backend.web.app"])]
    base = None
    print(f"each a fresh process, {n} runs: best / median")
    for name, argv in rows:
        t = timed(argv, n)
        best, med = min(t), statistics.median(t)
        base = base or med
        print(f"  {name:58s} {1e3 * best:7.0f} ms / {1e3 * med:7.0f} ms   ratio {med / base:5.1f}x")


if __name__ == "__main__":
    main()
