"""A rig process's start: what every board session (and every server's twin) waits for before its first sample.

1. CPU to import what a rig process imports, in a fresh interpreter: the rig's modules as they are (the twin,
   numba, numpy; python-control and scipy.signal imported only when asked for), beside the same with
   python-control and scipy.signal imported first, as gantry_core did before it imported them lazily.
2. A real rig process (RigLink, spawned as the server spawns it): the wall time from its start to its "ready"
   (imported, the twin's kernels loaded from numba's cache, the collector frozen).
3. A server's cold start (``gantry-lab serve`` on a fresh data directory, the kernels compiled once before):
   from its first 200 on /api/health to its first POST /api/sessions answer, and to "warm"; beside the old
   behaviour, a compile cache in the data directory (NUMBA_CACHE_DIR=<data dir>/numba-cache), in the same run.
4. Ctrl+C (SIGINT) at several moments of the warm-up, a session and a design request waiting: SIGINT to exit,
   on a warm cache and on a fresh compile (the first start ever); ``--before DIR`` (a checkout of the code
   before, e.g. ``git worktree add /tmp/before 38cb7e1``) measures that code beside.

    python benchmarks/rig_start.py [--quick] [--server-only] [--before DIR]
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _server import free_port  # noqa: E402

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


class Serve:
    """``gantry-lab serve`` (python -m backend.cli) on a fresh data directory, from the code in ``code``."""

    def __init__(self, code: Path, cache: str | None) -> None:
        """``cache``: "package" (no NUMBA_CACHE_DIR: the command chooses), "data" (the data directory's, as
        before), "fresh" (an empty one: a first compile)."""
        self.data = tempfile.mkdtemp(prefix="gantry-bench-cold-")
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        env["PYTHONPATH"] = str(code)
        if cache == "data":
            env["NUMBA_CACHE_DIR"] = str(Path(self.data) / "numba-cache")
        elif cache == "fresh":
            env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="gantry-bench-numba-")
        self.base = f"http://127.0.0.1:{free_port()}"
        self.t0 = time.perf_counter()
        self.proc = subprocess.Popen([sys.executable, "-m", "backend.cli", "serve", "--port", self.base.rsplit(":", 1)[1],
                                      "--data-dir", self.data], env=env, cwd=code, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)

    def health(self) -> dict[str, object]:
        """/api/health's first 200 (polled every 20 ms)."""
        while True:
            try:
                r = httpx.get(self.base + "/api/health", timeout=2)
                if r.status_code == 200:
                    return dict(r.json())
            except httpx.HTTPError:
                pass
            assert self.proc.poll() is None and time.perf_counter() - self.t0 < 300, "the server did not start"
            time.sleep(0.02)

    def interrupt(self) -> float:
        """SIGINT to exit, s."""
        t0 = time.perf_counter()
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(120)
        return time.perf_counter() - t0


def first_session(code: Path, cache: str) -> tuple[float, float]:
    """(first 200 on /api/health to the first POST /api/sessions answer, to "warm"), s."""
    srv = Serve(code, cache)
    try:
        srv.health()
        t0 = time.perf_counter()
        r = httpx.post(srv.base + "/api/sessions", json={"backend": "sim"}, timeout=120)
        assert r.status_code == 201, r.text
        session = time.perf_counter() - t0
        while not httpx.get(srv.base + "/api/health", timeout=10).json()["warm"]:
            time.sleep(0.05)
        return session, time.perf_counter() - t0
    finally:
        srv.interrupt()


def ctrl_c(code: Path, cache: str, after_s: float) -> tuple[float, bool]:
    """SIGINT ``after_s`` after the first 200 on /api/health, a session and a design request in hand: (SIGINT to
    exit in s, whether the server was still warming up then)."""
    srv = Serve(code, cache)
    srv.health()

    def ask(path: str, body: object) -> None:
        with contextlib.suppress(httpx.HTTPError):
            httpx.post(srv.base + path, json=body, timeout=120)

    for path, body in (("/api/sessions", {"backend": "sim"}),
                       ("/api/gains", {"controller": "regulator", "poles": ["-1.8+1.9j", "-1.8-1.9j", -10, -20]})):
        threading.Thread(target=ask, args=(path, body), daemon=True).start()
    time.sleep(after_s)
    try:
        warming = not httpx.get(srv.base + "/api/health", timeout=5).json()["warm"]
    except httpx.HTTPError:
        warming = True
    return srv.interrupt(), warming


def load() -> str:
    return "load " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def servers(n: int, before: Path | None) -> None:
    first_session(ROOT, "package")  # the kernels compiled once before (or loaded: this code's own cache)
    new, old = [], []
    for _ in range(n):  # interleaved: the machine's noise falls on both alike
        new.append(first_session(ROOT, "package"))
        old.append(first_session(ROOT, "data"))
    print(f"3. a fresh data directory, the kernels compiled once before (median of {n}; {load()})")
    for name, runs in (("the package's cache (now)", new), ("a cache in the data directory (before)", old)):
        s, w = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
        print(f"   {name:40s} first 200 on /api/health to the first session {s:6.2f} s (max "
              f"{max(r[0] for r in runs):5.2f}), to warm {w:6.2f} s")
    ratio = statistics.median(r[0] for r in old) / statistics.median(r[0] for r in new)
    print(f"   ratio (before / now), first session: {ratio:4.1f}x")
    moments = [0.0, 1.0, 3.0] if n < 3 else [0.0, 0.5, 1.0, 2.0, 4.0]
    print(f"4. Ctrl+C after the first 200 on /api/health, a session and a design request waiting ({load()})")
    codes = [("now", ROOT)] + ([("before", before)] if before else [])
    for cache, what in (("package", "kernels compiled before"), ("fresh", "a first compile")):
        for name, code in codes:
            row = [ctrl_c(code, cache, t) for t in moments]
            cells = "  ".join(f"{t:3.1f} s: {x:5.2f} s{'' if w else ' (warm)'}" for t, (x, w) in zip(moments, row, strict=True))
            print(f"   {what:24s} {name:6s} {cells}   worst {max(x for x, _ in row):5.2f} s")


def main() -> None:
    n = 3 if "--quick" in sys.argv else 7
    before = Path(sys.argv[sys.argv.index("--before") + 1]) if "--before" in sys.argv else None
    if "--server-only" in sys.argv:
        servers(2 if "--quick" in sys.argv else 5, before)
        return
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
    servers(2 if "--quick" in sys.argv else 5, before)


if __name__ == "__main__":
    main()
