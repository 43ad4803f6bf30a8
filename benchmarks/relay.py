"""The web tier's relay alone: one replica, replay rigs through one real redis-server, observers in other processes.

Run: ``.venv/bin/python benchmarks/relay.py [rigs 10] [observers 200] [seconds 15] [client processes 4]
[--stall-one]``; with ``--stall-one``, one more observer of the first rig connects to each relay and never reads
(a 4 KiB receive buffer): it is left out of the figures, which then say whether the others kept their p99, and
the replica says whether it was dropped to the slow rate.

Every rig is a replay agent (``gantry-lab rig --backend replay``: a recording played at 1 kHz, no physics, 40
rows every 40 ms, as a rig's loop sends them), so the rigs cost next to nothing and the machine is left to the
relay. The observers (spread evenly over the rigs) run in several client processes (asyncio, ``websockets``),
so no one client process is the bottleneck it measures. Two relays of the same frames, one after the other in the
same run, with the same agents, Redis and clients:

- **bare**: the reference, a ``websockets`` server that hears the rigs on Redis (one ``psubscribe``), decodes a
  chunk, makes the same samples frame as a session does (decimated to 250 Hz, JSON, with the two stamps), and
  hands it to ``websockets.broadcast()`` for that rig's observers;
- **replica**: ``gantry-lab serve --broker`` with a session on each rig, the observers on its
  ``/api/sessions/{id}/stream``.

Printed for each: sample-to-client latency (p50/p99/max), from the rig's stamp when its chunk left (the agent's
wall clock) to the client reading it (same machine, same clock); the frames delivered; the relay's CPU per
delivered frame (its process's user+system time over the window, from /proc); and how far behind the newest
frame each observer was at the end. Then the replica's figures as ratios to the bare relay's, and ``uptime``.
"""

from __future__ import annotations

import asyncio
import functools
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import redis
from _server import cpu_seconds, free_port, redis_server, stop_all

cpu_s = functools.partial(cpu_seconds, with_children=False)  # a process's own CPU, s, not its children's
EXE = Path(sys.executable).parent / "gantry-lab"
STAMPS = re.compile(r'"wall_time_s": ?([0-9.]+), ?"rig_wall_time_s": ?([0-9.]+)')
DECIMATE = 4  # 1 kHz to the streams' 250 Hz, as a session does




def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


# ---- the client processes --------------------------------------------------------------------------------


async def observe(url: str, t0: float, t1: float, out: dict[str, Any]) -> None:
    import websockets

    async with websockets.connect(url, max_queue=None, open_timeout=60) as ws:
        out["connected"] += 1
        last = 0.0
        while (now := time.time()) < t1:
            try:
                raw = await asyncio.wait_for(ws.recv(), max(0.01, t1 - now))
            except TimeoutError:
                break
            now = time.time()
            if now < t0 or (m := STAMPS.search(raw)) is None:
                continue
            rig = float(m.group(2))
            out["lat"].append(now - rig)
            last = max(last, rig)
        out["behind"].append(t1 - last if last else float("inf"))


async def clients(urls: list[str], t0: float, t1: float) -> dict[str, Any]:
    out: dict[str, Any] = {"lat": [], "behind": [], "connected": 0}
    await asyncio.gather(*(observe(u, t0, t1, out) for u in urls))
    return out


async def stall(url: str, t1: float) -> None:
    """An observer that connects and never reads: a small receive buffer, so the relay sees it fall behind."""
    import websockets

    host, port = url.split("//")[1].split("/")[0].split(":")
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, int(port)))
    async with websockets.connect(url, sock=sock, max_queue=1, open_timeout=60):
        await asyncio.sleep(max(0.0, t1 - time.time()))


def client_main(spec: str) -> None:
    a = json.loads(spec)
    got = asyncio.run(clients(a["urls"], a["t0"], a["t1"]))
    print(json.dumps({"lat": got["lat"], "behind": got["behind"], "cpu_s": time.process_time()}))


# ---- the bare relay ---------------------------------------------------------------------------------------


def bare_main(port: int, url: str) -> None:
    """websockets' server; ``/{rig}`` watches a rig. One Redis psubscribe, one frame per chunk, broadcast()."""
    import redis.asyncio as aredis
    import websockets

    from backend.broker import wire

    watchers: dict[str, set[Any]] = {}

    async def handler(ws: Any) -> None:
        rig = ws.request.path.strip("/")
        watchers.setdefault(rig, set()).add(ws)
        try:
            await ws.wait_closed()
        finally:
            watchers[rig].discard(ws)

    async def relay() -> None:
        r = aredis.Redis.from_url(url)
        ps = r.pubsub(ignore_subscribe_messages=True)
        await ps.psubscribe(f"{wire.PREFIX}rig:*:out")
        async for m in ps.listen():
            if m.get("type") != "pmessage":
                continue
            rig = m["channel"].decode()[len(f"{wire.PREFIX}rig:"):-len(":out")]
            msg = wire.decode(m["data"])
            if msg.get("type") != "rows" or not watchers.get(rig):
                continue
            d = np.frombuffer(msg["rows"], dtype=np.float64).reshape(-1, 4)[::DECIMATE]
            frame = json.dumps({"type": "samples", "t_s": d[:, 0].tolist(), "x_m": d[:, 1].tolist(),
                                "alpha_rad": d[:, 2].tolist(), "voltage_v": d[:, 3].tolist(),
                                "wall_time_s": time.time(), "rig_wall_time_s": float(msg.get("wall_s", 0.0))})
            websockets.broadcast(watchers[rig], frame)

    async def main() -> None:
        # uncompressed, as the replica sends them (permessage-deflate is off there: the same bytes for everyone)
        async with websockets.serve(handler, "127.0.0.1", port, max_queue=16, compression=None):
            print("ready", flush=True)
            await relay()

    asyncio.run(main())


# ---- the run ----------------------------------------------------------------------------------------------


def recording(where: Path, seconds: float = 10.0) -> Path:
    """A 10 s recording at 1 kHz, the recordings API's CSV: a cart's sine and a swinging pendulum."""
    t = np.arange(int(seconds * 1000)) / 1000.0
    rows = np.column_stack([t, 0.05 * np.sin(2 * np.pi * 0.8 * t), 0.1 * np.sin(2 * np.pi * 1.1 * t),
                            np.cos(2 * np.pi * 0.8 * t)])
    p = where / "recording.csv"
    with p.open("w") as f:
        f.write("# gantry-lab recording bench 'bench', sim, 1000 Hz\nt_s,x_m,alpha_rad,v\n")
        np.savetxt(f, rows, delimiter=",", fmt="%.9g")
    return p


def measure(urls: list[str], pid: int, seconds: float, procs: int, agents: list[int],
            stalled: str = "") -> dict[str, Any]:
    """The observers over ``procs`` client processes; ``pid``'s CPU (and the agents') over the measured window;
    with ``stalled``, one more observer of that URL that never reads (not in the figures: the others' are)."""
    t0 = time.time() + 3.0 + 0.02 * len(urls)  # everyone connected first
    t1 = t0 + seconds
    parts = [urls[k::procs] for k in range(procs)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    ps = [subprocess.Popen([sys.executable, __file__, "--client", json.dumps({"urls": p, "t0": t0, "t1": t1})],
                           stdout=subprocess.PIPE, text=True, env=env) for p in parts if p]
    # the one that never reads stays connected 30 s past the window, so the replica can be asked of it
    stall = subprocess.Popen([sys.executable, __file__, "--stall", stalled, str(t1 + 30)], env=env) if stalled else None
    time.sleep(max(0.0, t0 - time.time()))
    c0, a0 = cpu_s(pid), sum(cpu_s(a) for a in agents)
    time.sleep(max(0.0, t1 - time.time()))
    c1, a1 = cpu_s(pid), sum(cpu_s(a) for a in agents)
    lat: list[float] = []
    behind: list[float] = []
    client_cpu = 0.0
    for p in ps:
        out, _ = p.communicate(timeout=120)
        got = json.loads(out.strip().splitlines()[-1])
        lat += got["lat"]
        behind += got["behind"]
        client_cpu += got["cpu_s"]
    return {"lat": np.array(lat), "behind": np.array(behind), "cpu_s": c1 - c0, "frames": len(lat),
            "seconds": seconds, "client_cpu_s": client_cpu, "agents_cpu_s": a1 - a0, "stall": stall}


def report(name: str, m: dict[str, Any]) -> None:
    a = 1e3 * m["lat"]
    per = 1e6 * m["cpu_s"] / max(1, m["frames"])
    print(f"  {name:8s} sample to client p50 {np.percentile(a, 50):6.1f} ms  p99 {np.percentile(a, 99):7.1f} ms  "
          f"max {a.max():7.1f} ms;  {m['frames']} frames ({m['frames'] / m['seconds']:.0f}/s);  CPU "
          f"{100 * m['cpu_s'] / m['seconds']:5.1f} % = {per:5.1f} us per delivered frame;  behind at the end: "
          f"max {1e3 * m['behind'].max():.0f} ms ({int((m['behind'] > 1.0).sum())} observers over 1 s);  the replay "
          f"agents {100 * m['agents_cpu_s'] / m['seconds']:.1f} % of a core in all, the clients "
          f"{100 * m['client_cpu_s'] / m['seconds']:.0f} %")


def chunk_us() -> float:
    """What a session does once per chunk before any client: the decimation and the frame's JSON."""
    rows = np.random.default_rng(1).normal(size=(40, 4))
    t0 = time.perf_counter()
    for _ in range(2000):
        d = rows[::DECIMATE]
        json.dumps({"type": "samples", "t_s": d[:, 0].tolist(), "x_m": d[:, 1].tolist(), "alpha_rad": d[:, 2].tolist(),
                    "voltage_v": d[:, 3].tolist(), "wall_time_s": time.time(), "rig_wall_time_s": 0.0})
    return 1e6 * (time.perf_counter() - t0) / 2000


def main(n_rigs: int, observers: int, seconds: float, procs: int, stall_one: bool = False) -> None:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))  # everything it started is stopped (finally, below)
    where = Path(tempfile.mkdtemp(prefix="gantry-relay-bench-"))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tempfile.gettempdir()) / "gantry-tests-numba-cache"),
           "GANTRY_MAX_SESSIONS": "64", "GANTRY_MAX_SESSIONS_PER_CLIENT": "64"}
    url, redis_proc = redis_server(where)
    procs_ = [redis_proc]
    r = redis.Redis.from_url(url)
    try:
        rec = recording(where)
        ids = [f"p{i:02d}" for i in range(n_rigs)]
        agents = [subprocess.Popen([str(EXE), "rig", "--id", i, "--backend", "replay", "--recording", str(rec),
                                    "--broker", url], stdout=(where / f"{i}.log").open("w"),
                                   stderr=subprocess.STDOUT, env=env) for i in ids]
        procs_ += agents
        while sum(bool((raw := r.hget("gantry:rigs", i)) and json.loads(raw)["ready"]) for i in ids) < n_rigs:
            time.sleep(0.2)
        print(f"{n_rigs} replay rigs on redis-server, {observers} observers over {procs} client processes"
              f"{' and one that never reads (of ' + ids[0] + ', not in the figures)' if stall_one else ''}, "
              f"{seconds:.0f} s each relay;  {uptime()}")
        watch = [ids[k % n_rigs] for k in range(observers)]

        # the bare relay: the agents stream while a session is open, so it opens one on each (no web server)
        bport = free_port()
        bare = subprocess.Popen([sys.executable, __file__, "--bare", str(bport), url], stdout=subprocess.PIPE,
                                text=True, env={**env, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)})
        procs_.append(bare)  # type: ignore[arg-type]
        assert bare.stdout is not None and bare.stdout.readline().strip() == "ready"
        for i in ids:
            r.rpush(f"gantry:rig:{i}:in", json.dumps({"op": "open", "sid": f"bare-{i}", "re": f"bare-{i}"}))
        ref = measure([f"ws://127.0.0.1:{bport}/{i}" for i in watch], bare.pid, seconds, procs,
                      [a.pid for a in agents], stalled=f"ws://127.0.0.1:{bport}/{ids[0]}" if stall_one else "")
        for i in ids:
            r.rpush(f"gantry:rig:{i}:in", json.dumps({"op": "close", "sid": f"bare-{i}", "re": f"bare-c-{i}"}))
        bare.terminate()
        if ref["stall"]:
            ref["stall"].terminate()
        report("bare", ref)

        rep = subprocess.Popen([str(EXE), "serve", "--port", "0", "--data-dir", str(where / "A"), "--broker", url],
                               stdout=(where / "A.log").open("w"), stderr=subprocess.STDOUT, env=env)
        procs_.append(rep)
        while not (m := re.search(r"http://127\.0\.0\.1:(\d+)/", (where / "A.log").read_text())):
            assert rep.poll() is None, (where / "A.log").read_text()
            time.sleep(0.1)
        base = f"http://127.0.0.1:{m.group(1)}"
        while True:
            try:
                if httpx.get(base + "/api/health").json()["warm"]:
                    break
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        sids = {}
        for i in ids:
            resp = httpx.post(base + "/api/sessions", json={"rig": i}, timeout=30)
            assert resp.status_code == 201, resp.text
            sids[i] = resp.json()["id"]
        ws = base.replace("http", "ws", 1)
        got = measure([f"{ws}/api/sessions/{sids[i]}/stream" for i in watch], rep.pid, seconds, procs,
                      [a.pid for a in agents], stalled=f"{ws}/api/sessions/{sids[ids[0]]}/stream" if stall_one else "")
        report("replica", got)
        slow = sum(httpx.get(base + f"/api/sessions/{sid}").json().get("observers_slow", 0) for sid in sids.values())
        if got["stall"]:
            got["stall"].terminate()
            print(f"  the observer that never read: {'on the slow rate (or past it)' if slow else 'NOT dropped'} at the end")
        numpat = r.execute_command("PUBSUB", "NUMPAT")
        pubsubs = sum(1 for c in r.client_list() if int(c.get("psub", 0)) or int(c.get("sub", 0)))
        print(f"  replica: {slow} observers on the slow rate at the end; Redis: {numpat} pattern subscription(s), "
              f"{pubsubs} subscribed connection(s) (the replica's reader, for every rig and observer)")
        print(f"  a session's share per chunk (in this process): decimate + tolist + json.dumps {chunk_us():.1f} us, "
              f"once per chunk for its {observers // n_rigs} observers")
        a, b = 1e3 * got["lat"], 1e3 * ref["lat"]
        per_rep, per_ref = got["cpu_s"] / max(1, got["frames"]), ref["cpu_s"] / max(1, ref["frames"])
        print(f"  replica / bare: CPU per delivered frame {per_rep / per_ref:.2f} x (bar <= 2 x), latency p50 "
              f"{np.percentile(a, 50) / np.percentile(b, 50):.2f} x, p99 {np.percentile(a, 99) / np.percentile(b, 99):.2f} x;"
              f"  replica p99 {np.percentile(a, 99):.1f} ms (bar <= 50 ms);  {uptime()}")
    finally:
        stop_all(procs_)
        shutil.rmtree(where, ignore_errors=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    if a and a[0] == "--client":
        client_main(a[1])
    elif a and a[0] == "--bare":
        bare_main(int(a[1]), a[2])
    elif a and a[0] == "--stall":
        asyncio.run(stall(a[1], float(a[2])))
    else:
        stall_one = "--stall-one" in a  # one more observer that never reads: the others must keep their p99
        a = [x for x in a if x != "--stall-one"]
        main(int(a[0]) if a else 10, int(a[1]) if len(a) > 1 else 200, float(a[2]) if len(a) > 2 else 15.0,
             int(a[3]) if len(a) > 3 else 4, stall_one)
