"""Safety under load, on a real server driving the Quanser board double (its analog writes are logged with
their time, so "0 V" is seen where the motor is, across processes).

Prints, with no load and then while 200 clients hammer /api/simulate and 100 observers watch the session:
the loop's lateness (p50/p99/max over 10 s, from the rig process), STOP-to-0 V latency (REST and the
operator's websocket, p50/p99), the share of REST answers that were 503 and their latency, whether the
board's watchdog tripped, and the server's peak RSS before and after a 216 MB request body.

    .venv/bin/python benchmarks/safety.py
"""

from __future__ import annotations

import asyncio
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from websockets.asyncio.client import connect

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _server import server

ROOT = Path(__file__).resolve().parents[1]
K8 = [112.42403, -28.21741, 31.30202, 8.97255, -134.13227]
SIM = {"controller": {"type": "integral", "K": K8, "target_m": 0.5}, "duration_s": 8}


def writes(log: Path) -> list[tuple[float, float]]:
    out = []
    for line in log.read_text().splitlines():
        t, v = line.split()
        if v != "closed":
            out.append((float(t), float(v)))
    return out


async def zero_after(log: Path, t0: float, timeout_s: float = 3.0) -> float:
    """Seconds from t0 to the first 0 V write at or after it."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for t, v in writes(log):
            if t >= t0 and v == 0.0:
                return t - t0
        await asyncio.sleep(0.002)
    return float("nan")


async def stops(base: str, sid: str, token: str, op, log: Path, n: int = 8) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"rest": [], "websocket": []}
    h = {"Authorization": f"Bearer {token}"}
    pending: set[asyncio.Future[httpx.Response]] = set()
    async with httpx.AsyncClient(base_url=base, timeout=30) as c:
        for i in range(2 * n):
            r = await c.post(f"/api/sessions/{sid}/commands", json={"type": "sine", "amplitude_v": 1, "omega_rad_s": 3},
                             headers=h)
            if r.status_code != 200:
                print("  sine refused:", r.status_code, r.text[:120])
                continue
            await asyncio.sleep(0.3)
            way = "rest" if i % 2 == 0 else "websocket"
            t0 = time.monotonic()
            if way == "rest":
                pending.add(asyncio.ensure_future(c.post(f"/api/sessions/{sid}/commands", json={"type": "stop"},
                                                         headers=h)))
            else:
                await op.send(json.dumps({"type": "stop"}))
            out[way].append(await zero_after(log, t0))
            await asyncio.sleep(0.1)
        await asyncio.gather(*pending, return_exceptions=True)
    return out


async def hammer(base: str, until: float, answers: list[tuple[int, float]]) -> None:
    async with httpx.AsyncClient(base_url=base, timeout=60) as c:
        while time.monotonic() < until:
            t0 = time.monotonic()
            try:
                r = await c.post("/api/simulate", json=SIM)
                answers.append((r.status_code, time.monotonic() - t0))
            except httpx.HTTPError:
                answers.append((0, time.monotonic() - t0))


async def observe(url: str, until: float, counts: list[int]) -> None:
    async with connect(url, open_timeout=30, max_queue=4) as ws:
        n = 0
        while time.monotonic() < until:
            try:
                await asyncio.wait_for(ws.recv(), 1.0)
                n += 1
            except TimeoutError:
                pass
        counts.append(n)


def rss_peak_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


async def big_body(base: str) -> tuple[int, float]:
    host, port = base.split("//")[1].split(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    size = 216 * 1024 * 1024
    writer.write(f"POST /api/simulate/batch HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                 f"Content-Length: {size}\r\n\r\n".encode())
    t0 = time.monotonic()
    chunk = b" " * (1 << 20)
    status = 0
    try:
        for _ in range(216):
            writer.write(chunk)
            await asyncio.wait_for(writer.drain(), 5)
            if reader.at_eof() or len(reader._buffer):  # type: ignore[attr-defined]
                break
    except (ConnectionError, TimeoutError):
        pass
    try:
        line = await asyncio.wait_for(reader.readline(), 5)
        status = int(line.split()[1]) if line else 0
    except (TimeoutError, ValueError, IndexError):
        pass
    writer.close()
    return status, time.monotonic() - t0


def pct(xs: list[float], q: float) -> float:
    xs = [x for x in xs if x == x]
    return 1e3 * float(np.percentile(xs, q)) if xs else float("nan")


async def phase(name: str, base: str, sid: str, token: str, op, log: Path, load: bool) -> None:
    answers: list[tuple[int, float]] = []
    counts: list[int] = []
    tasks = []
    until = time.monotonic() + 40
    if load:
        url = base.replace("http", "ws", 1) + f"/api/sessions/{sid}/stream"
        tasks = [asyncio.ensure_future(hammer(base, until, answers)) for _ in range(200)]
        tasks += [asyncio.ensure_future(observe(url, until, counts)) for _ in range(100)]
        await asyncio.sleep(3)
    t0 = time.monotonic()
    st = await stops(base, sid, token, op, log)
    await asyncio.sleep(max(0.0, 11 - (time.monotonic() - t0)))  # the rig's lateness window is the last 10 s
    async with httpx.AsyncClient(base_url=base, timeout=30) as c:
        desc = (await c.get(f"/api/sessions/{sid}")).json()
    if load:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    loop = desc.get("loop", {})
    print(f"\n{name}")
    print(f"  loop lateness: p50 {loop.get('late_p50_ms', float('nan')):.3f} ms, p99 "
          f"{loop.get('late_p99_ms', float('nan')):.3f} ms, max {loop.get('late_max_ms', float('nan')):.3f} ms")
    for way, xs in st.items():
        print(f"  STOP -> 0 V ({way}): p50 {pct(xs, 50):.1f} ms, p99 {pct(xs, 99):.1f} ms, max {pct(xs, 100):.1f} ms "
              f"over {len(xs)} stops")
    kinds = [e["kind"] for e in desc.get("events", [])]
    print(f"  watchdog trips: {kinds.count('watchdog')}; other trips: "
          f"{[k for k in kinds if k not in ('voltage_saturation', 'watchdog')]}")
    if answers:
        codes = [c for c, _ in answers]
        ok = [d for c, d in answers if c == 200]
        refused = [d for c, d in answers if c == 503]
        print(f"  REST /api/simulate: {len(answers)} answers, {100 * codes.count(503) / len(codes):.1f} % 503, "
              f"other codes {sorted(set(codes) - {200, 503})}")
        print(f"    200 latency p50 {pct(ok, 50):.0f} ms, p99 {pct(ok, 99):.0f} ms; 503 latency p50 "
              f"{pct(refused, 50):.0f} ms, p99 {pct(refused, 99):.0f} ms; answers over 1 s: "
              f"{sum(d > 1.0 for _, d in answers)}")
        print(f"  observers: {len(counts)} read {np.mean(counts) if counts else 0:.0f} messages each")


async def main() -> None:
    tmp = Path(tempfile.mkdtemp())
    log, control = tmp / "writes.log", tmp / "faults.json"
    control.write_text("{}")
    os.environ.update(PYTHONPATH=str(ROOT / "tests" / "backend" / "fake_sdk"), GANTRY_HIL_DOUBLE_LOG=str(log),
                      GANTRY_HIL_DOUBLE_CONTROL=str(control))
    with server(backend="quanser", max_inflight=1000, max_connections=2000) as (base, pid):
        async with httpx.AsyncClient(base_url=base, timeout=30) as c:
            s = (await c.post("/api/sessions", json={"backend": "quanser"})).json()
            sid, token = s["id"], s["operator_token"]
        url = base.replace("http", "ws", 1) + f"/api/sessions/{sid}/stream"
        async with connect(url, open_timeout=30) as op:
            await op.send(json.dumps({"type": "auth", "token": token}))

            async def beat() -> None:
                while True:
                    await op.send('{"type": "heartbeat"}')
                    await asyncio.sleep(0.2)

            async def drain() -> None:
                async for _ in op:
                    pass

            helpers = [asyncio.ensure_future(beat()), asyncio.ensure_future(drain())]
            await asyncio.sleep(1.0)
            await phase("no load", base, sid, token, op, log, load=False)
            await phase("200 clients on /api/simulate, 100 observers", base, sid, token, op, log, load=True)
            before = rss_peak_mb(pid)
            status, took = await big_body(base)
            after = rss_peak_mb(pid)
            print(f"\n216 MB body: answered {status} after {took * 1e3:.0f} ms; server peak RSS {before:.0f} MB before, "
                  f"{after:.0f} MB after")
            for h in helpers:
                h.cancel()


if __name__ == "__main__":
    asyncio.run(main())
