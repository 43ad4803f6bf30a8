"""Live sessions on a real server: CPU per twin session at 1 kHz, how many keep real time, stream latency.

Run: ``.venv/bin/python benchmarks/sessions.py`` (``--quick`` for short windows).

The server is the ``gantry-lab serve`` command in a subprocess; its CPU is read
from /proc. Each session's loop runs the twin at 1 kHz with the pendulum
swinging (released at 10 deg, motor off), the same work per sample as a driven
loop. A session keeps real time over a window when its lag (wall clock minus
simulated time, the ``lag_s`` of ``GET /api/sessions/{id}``) grows by less
than 20 ms. Latency is the time from the loop publishing a samples message (its
``wall_time_s``) to a websocket client holding it parsed; a message carries 40 ms
of samples, so its oldest sample is up to 40 ms older than that.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import time

import httpx
import numpy as np
import websockets
from _server import cpu_seconds, server

REAL_TIME_S = 0.020


def start_sessions(client: httpx.Client, n: int) -> dict[str, str]:
    """n twin sessions with the pendulum released at 10 deg; {id: operator token}."""
    ids = {}
    for _ in range(n):
        r = client.post("/api/sessions", json={"backend": "sim"})
        r.raise_for_status()
        s = r.json()
        h = {"Authorization": f"Bearer {s['operator_token']}"}
        client.post(f"/api/sessions/{s['id']}/commands", json={"type": "release", "alpha0_deg": 10}, headers=h)
        ids[s["id"]] = s["operator_token"]
    return ids


def lags(client: httpx.Client, ids: list[str]) -> np.ndarray:
    return np.array([client.get(f"/api/sessions/{sid}").json()["lag_s"] for sid in ids])


def window(client: httpx.Client, pid: int, ids: list[str], seconds: float) -> tuple[float, float]:
    """(server CPU in cores over the window, worst lag growth of any session, s)."""
    time.sleep(1.0)  # let the sessions start
    lag0, cpu0, t0 = lags(client, ids), cpu_seconds(pid), time.monotonic()
    time.sleep(seconds)
    cpu1, t1, lag1 = cpu_seconds(pid), time.monotonic(), lags(client, ids)
    return (cpu1 - cpu0) / (t1 - t0), float(np.max(lag1 - lag0)) if ids else 0.0


def cpu_and_capacity(seconds: float, counts: list[int]) -> None:
    with server(max_sessions=max(counts), max_sessions_per_client=max(counts)) as (base, pid), \
            httpx.Client(base_url=base, timeout=30) as client:
        idle, _ = window(client, pid, [], seconds)
        print(f"1. server CPU with no session: {100 * idle:5.1f} % of a core ({os.cpu_count()} cores)")
        best = 0
        for n in counts:
            ids = start_sessions(client, n)
            cpu, lag = window(client, pid, list(ids), seconds)
            ok = lag < REAL_TIME_S
            print(f"   {n:3d} sessions: server CPU {100 * cpu:6.1f} % of a core, {100 * (cpu - idle) / n:5.2f} % "
                  f"per session; worst lag growth over {seconds:g} s {1e3 * lag:8.1f} ms -> "
                  f"{'real time' if ok else 'FALLS BEHIND'}")
            for sid, token in ids.items():
                client.delete(f"/api/sessions/{sid}", headers={"Authorization": f"Bearer {token}"})
            if not ok:
                break
            best = n
        print(f"   most sessions kept in real time: {best} (of the counts tried: {counts})")


async def observe(url: str, until: float, out: list[float]) -> None:
    async with websockets.connect(url, max_size=2**22) as ws:
        while time.time() < until:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                continue
            msg = json.loads(raw)
            if msg.get("type") == "samples":
                out.append(time.time() - msg["wall_time_s"])


async def latency(base: str, sid: str, observers: int, seconds: float) -> list[float]:
    url = base.replace("http", "ws") + f"/api/sessions/{sid}/stream"
    per = [[] for _ in range(observers)]
    until = time.time() + seconds
    await asyncio.gather(*(observe(url, until, out) for out in per))
    return [x for out in per for x in out[5:]]  # the first messages include the connection's start-up


def stream_latency(seconds: float) -> None:
    with server(max_sessions=4) as (base, pid), httpx.Client(base_url=base, timeout=30) as client:
        (sid,) = start_sessions(client, 1)
        print("2. sample-to-client latency, one twin session at 1 kHz streaming 250 samples/s in 25 messages/s")
        for n in (1, 50):
            cpu0, t0 = cpu_seconds(pid), time.monotonic()
            lat = np.array(asyncio.run(latency(base, sid, n, seconds))) * 1e3
            cpu = (cpu_seconds(pid) - cpu0) / (time.monotonic() - t0)
            rate = lat.size / seconds / n
            print(f"   {n:3d} observer(s): p50 {np.percentile(lat, 50):6.2f} ms, p99 {np.percentile(lat, 99):6.2f} ms,"
                  f" max {lat.max():6.1f} ms; {rate:4.1f} messages/s per client; server CPU {100 * cpu:5.1f} %")
        lag = client.get(f"/api/sessions/{sid}").json()["lag_s"]
        print(f"   the session's lag after the latency runs: {1e3 * lag:.1f} ms")


def real_time_60s(seconds: float) -> None:
    with server() as (base, _), httpx.Client(base_url=base, timeout=30) as client:
        (sid,) = start_sessions(client, 1)
        t0 = time.monotonic()
        worst = 0.0
        while time.monotonic() - t0 < seconds:
            time.sleep(1.0)
            worst = max(worst, abs(client.get(f"/api/sessions/{sid}").json()["lag_s"]))
        print(f"3. one twin session over {seconds:g} s: simulated time within {1e3 * worst:.1f} ms of the wall clock"
              f" (issue: within 20 ms over 60 s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    seconds = 3.0 if a.quick else 10.0
    cpu_and_capacity(seconds, [1, 2, 4, 8] if a.quick else [1, 2, 4, 8, 16, 32, 48, 64, 96, 128])
    stream_latency(seconds)
    real_time_60s(10.0 if a.quick else 60.0)


if __name__ == "__main__":
    main()
