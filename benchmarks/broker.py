"""A lab of twin rigs on other machines: rig agents and two web replicas over one real redis-server.

Run: ``.venv/bin/python benchmarks/broker.py [rigs, default 10] [observers per rig, default 20] [seconds, 20]``.

Each rig has a session opened on one of the two replicas (alternately) and an operator connected there, driving
a sine; its observers are spread over both replicas, so half of them watch through the replica that did not
open the session. Every client is a real websocket in this process (asyncio). Printed:

- sample-to-client latency, p50/p99/max, from the moment the rig's loop handed the newest sample of a chunk to
  its outbox (the rig's wall clock, ``rig_wall_time_s``) to the moment the client read it (same machine, same
  clock), for operators and for observers on the session's own replica and on the other one;
- each process's CPU over the measured window (replicas, agents, rig processes, Redis, this client);
- whether any rig fell behind real time: its sample clock against the wall's, and its loop's lateness.
"""

from __future__ import annotations

import asyncio
import functools
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import redis
import websockets
from _server import cpu_seconds, redis_server, stop_all

cpu_s = functools.partial(cpu_seconds, with_children=False)  # a process's own CPU, s, not its children's
EXE = Path(sys.executable).parent / "gantry-lab"
STAMPS = re.compile(r'"wall_time_s": ([0-9.]+), "rig_wall_time_s": ([0-9.]+)')




def start(args: list[str], log: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    return subprocess.Popen([str(EXE), *args], stdout=log.open("w"), stderr=subprocess.STDOUT, env=env)


async def client(base: str, sid: str, token: str | None, lat: list[float], seconds: float, t_end: float,
                 legs: list[tuple[float, float]]) -> None:
    url = base.replace("http", "ws", 1) + f"/api/sessions/{sid}/stream"
    async with websockets.connect(url, max_queue=None) as ws:
        if token:
            await ws.send(json.dumps({"type": "auth", "token": token}))

            async def beat() -> None:
                while True:
                    await ws.send('{"type": "heartbeat"}')
                    await asyncio.sleep(0.1)

            beating = asyncio.create_task(beat())
        while time.time() < t_end:
            try:
                raw = await asyncio.wait_for(ws.recv(), max(0.01, t_end - time.time()))
            except TimeoutError:
                break
            now = time.time()
            # the two stamps only (the whole message parsed 4,000 times a second would make this process the
            # bottleneck it measures)
            if (m := STAMPS.search(raw)) is not None:
                wall, rig = float(m.group(1)), float(m.group(2))
                lat.append(now - rig)
                legs.append((wall - rig, now - wall))
        if token:
            beating.cancel()


def pct(xs: list[float]) -> str:
    a = 1e3 * np.array(xs)
    return f"p50 {np.percentile(a, 50):6.1f} ms  p99 {np.percentile(a, 99):6.1f} ms  max {a.max():7.1f} ms  ({len(a)})"


async def measure(bases: list[str], sessions: list[tuple[int, str, str]], observers: int, seconds: float
                  ) -> dict[str, list[float]]:
    lat: dict[str, list[float]] = {"operator": [], "observer, same replica": [], "observer, other replica": []}
    legs: list[tuple[float, float]] = []
    t_end = time.time() + seconds
    tasks = []
    for home, sid, token in sessions:
        tasks.append(client(bases[home], sid, token, lat["operator"], seconds, t_end, legs))
        for k in range(observers):
            where = (home + k) % 2
            key = "observer, same replica" if where == home else "observer, other replica"
            tasks.append(client(bases[where], sid, None, lat[key], seconds, t_end, legs))
    await asyncio.gather(*tasks)
    lat["  of which rig to replica"] = [a for a, _ in legs]
    lat["  of which replica to client"] = [b for _, b in legs]
    return lat


def main(n_rigs: int, observers: int, seconds: float) -> None:
    where = Path(tempfile.mkdtemp(prefix="gantry-broker-bench-"))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tempfile.gettempdir()) / "gantry-tests-numba-cache"),
           "GANTRY_MAX_SESSIONS": "64", "GANTRY_MAX_SESSIONS_PER_CLIENT": "64"}  # every client here is 127.0.0.1
    url, redis_proc = redis_server(where)
    procs = [redis_proc]
    r = redis.Redis.from_url(url)
    try:
        ids = [f"t{i:02d}" for i in range(n_rigs)]
        agents = [start(["rig", "--id", i, "--broker", url], where / f"{i}.log", env) for i in ids]
        replicas = [start(["serve", "--port", "0", "--data-dir", str(where / n), "--broker", url], where / f"{n}.log",
                          env) for n in ("A", "B")]
        procs += agents + replicas
        bases = []
        for n in ("A", "B"):
            while not (m := re.search(r"http://127\.0\.0\.1:(\d+)/", (where / f"{n}.log").read_text())):
                time.sleep(0.1)
            bases.append(f"http://127.0.0.1:{m.group(1)}")
        for b in bases:
            while True:
                try:
                    if httpx.get(b + "/api/health").json()["warm"]:
                        break
                except httpx.TransportError:
                    pass
                time.sleep(0.2)
        while sum(bool((raw := r.hget("gantry:rigs", i)) and json.loads(raw)["ready"]) for i in ids) < n_rigs:
            time.sleep(0.2)
        workers = [json.loads(r.hget("gantry:rigs", i))["worker_pid"] for i in ids]  # type: ignore[arg-type]
        sessions = []
        for k, i in enumerate(ids):
            resp = httpx.post(bases[k % 2] + "/api/sessions", json={"rig": i}, timeout=30)
            assert resp.status_code == 201, resp.text
            got = resp.json()
            sessions.append((k % 2, got["id"], got["operator_token"]))
        print(f"{n_rigs} twin rigs (agents) on redis-server, 2 replicas; {n_rigs} operators and "
              f"{n_rigs * observers} observers; {seconds:.0f} s of sines")

        async def drive() -> dict[str, list[float]]:
            async with httpx.AsyncClient(timeout=30) as c:
                go = [c.post(bases[h] + f"/api/sessions/{sid}/commands", json={"type": "sine", "amplitude_v": 1.0,
                      "omega_rad_s": 5.0}, headers={"Authorization": f"Bearer {tok}"}) for h, sid, tok in sessions]
                async def ops() -> None:
                    await asyncio.sleep(1.0)  # the operators first: a sine needs its operator's signs
                    for resp in await asyncio.gather(*go):
                        assert resp.status_code == 200, resp.text
                task = asyncio.create_task(ops())
                out = await measure(bases, sessions, observers, seconds)
                await task
                return out

        pids = {"replica A": replicas[0].pid, "replica B": replicas[1].pid, "redis-server": procs[0].pid,
                "this client": os.getpid()}
        t0_rig = [httpx.get(bases[h] + f"/api/sessions/{sid}").json()["t_s"] for h, sid, _ in sessions]
        cpu0 = {k: cpu_s(p) for k, p in pids.items()}
        agents0 = sum(cpu_s(a.pid) for a in agents)
        workers0 = [cpu_s(p) for p in workers]
        w0 = time.monotonic()
        lat = asyncio.run(drive())
        wall = time.monotonic() - w0
        desc = [httpx.get(bases[h] + f"/api/sessions/{sid}").json() for h, sid, _ in sessions]
        cpu = {k: cpu_s(p) - cpu0[k] for k, p in pids.items()}
        for k, xs in lat.items():
            if not xs:
                continue
            print(f"  sample to client, {k:24s} {pct(xs)}")
        everyone = [x for k, xs in lat.items() if not k.startswith(" ") for x in xs]
        print(f"  sample to client, {'all':24s} {pct(everyone)}   goal p99 <= 50 ms")
        for k, v in cpu.items():
            print(f"  CPU {k:14s} {100 * v / wall:5.1f} %")
        print(f"  CPU {'agents (sum)':14s} {100 * (sum(cpu_s(a.pid) for a in agents) - agents0) / wall:5.1f} % "
              f"({n_rigs} processes)")
        wk = [100 * (cpu_s(p) - c0) / wall for p, c0 in zip(workers, workers0, strict=True)]
        print(f"  CPU {'rig processes':14s} {sum(wk):5.1f} % in all, {min(wk):.1f}-{max(wk):.1f} % each")
        rates = [(d["t_s"] - t0) / wall for d, t0 in zip(desc, t0_rig, strict=True)]
        late = [d.get("loop", {}).get("late_p99_ms", float("nan")) for d in desc]
        lmax = [d.get("loop", {}).get("late_max_ms", float("nan")) for d in desc]
        print(f"  rig clocks against the wall's: {min(rates):.4f}-{max(rates):.4f}  (1 = real time); loop lateness "
              f"p99 {np.nanmax(late):.2f} ms, max {np.nanmax(lmax):.1f} ms (worst rig)")
        behind = [i for i, x in zip(ids, rates, strict=True) if x < 0.99]
        print("  no rig fell behind real time" if not behind else f"  behind real time: {behind}")
    finally:
        stop_all(procs)
        shutil.rmtree(where, ignore_errors=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    main(int(a[0]) if a else 10, int(a[1]) if len(a) > 1 else 20, float(a[2]) if len(a) > 2 else 20.0)
