"""The lab report: how long its figures take to draw and its PDF to typeset, and the endpoints end to end.

Run: ``.venv/bin/python benchmarks/report.py`` (``--quick`` for fewer repeats).

A real server (the twin 16 times faster than real time) runs one run of each part into a notebook; then, in
this process, from the same runs: the report's contents with its four figures (matplotlib), Typst's
typesetting alone, and HTML; and GET /api/notebooks/{id}/report?format=pdf|html on the server.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
from _server import server

from backend.runs import typeset
from backend.runs.report import contents, html_report
from backend.store.recordings import Storage

K5 = [40.13189, -63.95054, 19.30092, 2.16577]
K8 = [112.42403, -28.21741, 31.30202, 8.97255, -134.13227]
PLANS = [{"plan": "free_swing", "alpha0_deg": 8, "duration_s": 10},
         {"plan": "sine_test", "amplitude_v": 0.5, "omega_rad_s": 3.0},
         {"plan": "tap_response", "K": K5},
         {"plan": "step_response", "K": K8, "target_m": 0.5, "start_m": 0.0}]


def lab(base: str) -> str:
    """A notebook with one run of each part (unattended: the server keeps the twin session alive)."""
    c = httpx.Client(base_url=base, timeout=120)
    nid = c.post("/api/notebooks", json={"title": "benchmark"}).json()["id"]
    s = c.post("/api/sessions", json={"backend": "sim"}).json()
    auth = {"Authorization": f"Bearer {s['operator_token']}"}
    for plan in PLANS:
        rid = c.post(f"/api/sessions/{s['id']}/runs", json=plan | {"notebook_id": nid, "unattended": True},
                     headers=auth).json()["id"]
        while (run := c.get(f"/api/runs/{rid}").json())["state"] not in ("done", "failed", "interrupted"):
            time.sleep(0.2)
        assert run["state"] == "done", run["reason"]
    return nid


def timed(fn: Any, n: int) -> tuple[float, Any]:
    out, times = None, []
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    n = 3 if ap.parse_args().quick else 10
    with server(twin_speed=16) as (base, _):
        nid = lab(base)
        c = httpx.Client(base_url=base, timeout=120)
        nb = c.get(f"/api/notebooks/{nid}").json()
        runs = nb.pop("runs")
        with_data = [r for r in runs if r["plan"] == "sine_test"]
        print(f"notebook {nid}: {len(runs)} runs ({len(with_data)} drawn from its recording)")
        for fmt in ("pdf", "html"):
            t, r = timed(lambda f=fmt: c.get(f"/api/notebooks/{nid}/report", params={"format": f}), n)
            print(f"GET report?format={fmt:<5} {1000 * t:7.0f} ms  {len(r.content) / 1024:6.0f} KiB")
    where = tempfile.TemporaryDirectory()
    storage = Storage(Path(where.name) / "gantry.db")  # empty: the sine test's recording, and its figure, are not here
    print("in this process, from the same runs (three figures: the sine test's recording is not here):")
    t_c, cont = timed(lambda: contents(nb, runs, storage, ["A. Student", "B. Partner"]), n)
    print(f"contents + figures (matplotlib)   {1000 * t_c:7.0f} ms")
    t_p, pdf = timed(lambda: typeset.pdf(cont), n)
    print(f"typeset the PDF (Typst)           {1000 * t_p:7.0f} ms  {len(pdf) / 1024:6.0f} KiB")
    t_h, page = timed(lambda: html_report(cont), n)
    print(f"HTML                              {1000 * t_h:7.0f} ms  {len(page) / 1024:6.0f} KiB")


if __name__ == "__main__":
    main()
