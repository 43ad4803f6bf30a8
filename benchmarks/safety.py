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
import multiprocessing as mp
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
            if i % 4 == 0:  # each sine test drifts the cart a little to the right: bring it back first
                await c.post(f"/api/sessions/{sid}/commands", json={"type": "centre"}, headers=h)
                for _ in range(100):
                    await asyncio.sleep(0.1)
                    got = await c.get(f"/api/sessions/{sid}")  # (under load a GET may be shed: 503, try again)
                    if got.status_code == 200 and got.json()["mode"] == "off":
                        break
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


def load_process(base: str, sid: str, seconds: float, clients: int, observers: int, out: mp.Queue) -> None:
    """The load, in a process of its own (as it would come from other machines): it must not starve the operator."""

    async def run() -> None:
        until = time.monotonic() + seconds
        answers: list[tuple[int, float]] = []
        counts: list[int] = []
        url = base.replace("http", "ws", 1) + f"/api/sessions/{sid}/stream"
        await asyncio.gather(*[hammer(base, until, answers) for _ in range(clients)],
                             *[observe(url, until, counts) for _ in range(observers)], return_exceptions=True)
        out.put((answers, counts))

    asyncio.run(run())


async def probe(base: str, until: float, out: list[tuple[int, float]]) -> None:
    """A user's own request every 0.1 s while the load runs: answered within 1 s, or refused at once?"""
    async with httpx.AsyncClient(base_url=base, timeout=60) as c:
        while time.monotonic() < until:
            t0 = time.monotonic()
            r = await c.post("/api/simulate", json=SIM)
            out.append((r.status_code, time.monotonic() - t0))
            await asyncio.sleep(0.1)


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
    probes: list[tuple[int, float]] = []
    procs = []
    queue: mp.Queue = mp.get_context("spawn").Queue()
    if load:  # 200 clients and 100 observers from two processes of their own
        for clients, observers in ((200, 0), (0, 100)):
            p = mp.get_context("spawn").Process(target=load_process, args=(base, sid, 32.0, clients, observers, queue))
            p.start()
            procs.append(p)
        await asyncio.sleep(6)
    t0 = time.monotonic()
    probing = asyncio.ensure_future(probe(base, t0 + 20, probes))
    st = await stops(base, sid, token, op, log)
    await asyncio.sleep(max(0.0, 11 - (time.monotonic() - t0)))  # the rig's lateness window is the last 10 s
    async with httpx.AsyncClient(base_url=base, timeout=30) as c:
        desc, health = {}, {}
        for _ in range(50):
            r1, r2 = await c.get(f"/api/sessions/{sid}"), await c.get("/api/health")
            if r1.status_code == r2.status_code == 200:
                desc, health = r1.json(), r2.json()
                break
            await asyncio.sleep(0.1)
    await probing
    for _ in procs:
        a, n = await asyncio.to_thread(queue.get, True, 60)
        answers += a
        counts += n
    for p in procs:
        p.join(10)
    loop = desc.get("loop", {})
    print(f"\n{name}")
    print(f"  loop lateness: p50 {loop.get('late_p50_ms', float('nan')):.3f} ms, p99 "
          f"{loop.get('late_p99_ms', float('nan')):.3f} ms, max {loop.get('late_max_ms', float('nan')):.3f} ms; "
          f"longest silence of the server on the rig's channel {loop.get('server_gap_max_ms', float('nan')):.1f} ms "
          f"(longest between the server's own beats {health.get('rig_heartbeat_max_gap_ms')} ms)")
    for way, xs in st.items():
        print(f"  STOP -> 0 V ({way}): p50 {pct(xs, 50):.1f} ms, p99 {pct(xs, 99):.1f} ms, max {pct(xs, 100):.1f} ms "
              f"over {len(xs)} stops")
    kinds = [e["kind"] for e in desc.get("events", [])]
    print(f"  watchdog trips: {kinds.count('watchdog')}; other trips: "
          f"{[k for k in kinds if k not in ('voltage_saturation', 'watchdog')]}")
    codes = [c for c, _ in probes]
    ok, no = [d for c, d in probes if c == 200], [d for c, d in probes if c == 503]
    print(f"  a user's /api/simulate every 0.1 s: {len(probes)} answers, {len(ok)} x 200 (p50 {pct(ok, 50):.0f} ms, "
          f"max {pct(ok, 100):.0f} ms), {len(no)} x 503 (max {pct(no, 100):.0f} ms); over 1 s: "
          f"{sum(d > 1.0 for _, d in probes)}")
    if answers:
        codes = [c for c, _ in answers]
        print(f"  the 200 hammering clients: {len(answers)} answers, {100 * codes.count(503) / len(codes):.1f} % 503, "
              f"other codes {sorted(set(codes) - {200, 503})}")
        print(f"  observers: {len(counts)} read {np.mean(counts) if counts else 0:.0f} messages each in ~32 s")


async def main() -> None:
    tmp = Path(tempfile.mkdtemp())
    log, control = tmp / "writes.log", tmp / "faults.json"
    control.write_text("{}")
    os.environ.update(PYTHONPATH=str(ROOT / "tests" / "backend" / "fake_sdk"), GANTRY_HIL_DOUBLE_LOG=str(log),
                      GANTRY_HIL_DOUBLE_CONTROL=str(control))
    with server(backend="quanser") as (base, pid):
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
