"""The board's queue on a real server (the emulated board): 100 students join a class and queue, and the
first turns are served and handed over.

Run: ``.venv/bin/python benchmarks/turns.py [students, default 100] [turns served, default 5]``.

Prints the latency of joining the class and of taking a place (p50, p99, max), of ``GET /api/rigs`` and of
a ticket's ``GET`` with the whole class waiting, checks that every place is the order of asking, then
serves turns: each student is called, connects as the operator, ends the turn; the hand-over is the time
from the end of one turn to the next student holding a session (the board's rig process starts per
session: that is most of it).
"""

from __future__ import annotations

import sys
import time

import httpx
import numpy as np
from _server import server

KEY = "benchmark-instructor-key-0123"


def pct(xs: list[float]) -> str:
    a = 1e3 * np.array(xs)
    return f"p50 {np.percentile(a, 50):6.1f} ms  p99 {np.percentile(a, 99):6.1f} ms  max {a.max():6.1f} ms"


def timed(fn) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(n: int, turns: int) -> None:
    sys.path.insert(0, ".")
    from tests.backend.streams import Stream

    with server(backend="quanser", quanser_sdk="emulated", instructor_key=KEY, slot_s=600) as (base, _), \
            httpx.Client(base_url=base, timeout=60) as c:
        while not c.get("/api/health").json()["warm"]:
            time.sleep(0.2)
        boss = {"Authorization": f"Bearer {KEY}"}
        code = c.post("/api/classes", headers=boss).json()["code"]
        join_s, queue_s, people, tickets = [], [], [], []
        for i in range(n):
            dt, r = timed(lambda i=i: c.post("/api/auth/join", json={"code": code, "name": f"student {i:03d}"}))
            join_s.append(dt)
            who = {"Authorization": f"Bearer {r.json()['token']}"}  # type: ignore[attr-defined]
            dt, r = timed(lambda who=who: c.post("/api/rigs/board/queue", headers=who))
            queue_s.append(dt)
            people.append(who)
            tickets.append(r.json())  # type: ignore[attr-defined]
        rigs_s = [timed(lambda: c.get("/api/rigs"))[0] for _ in range(50)]
        ticket_s = [timed(lambda k=k: c.get(f"/api/tickets/{tickets[k]['ticket']}", headers=people[k]))[0]
                    for k in range(0, n, max(1, n // 50))]
        places = [c.get(f"/api/tickets/{t['ticket']}", headers=w).json()["position"]
                  for t, w in zip(tickets, people, strict=True)]
        in_order = places == [0, *range(1, n)]
        print(f"{n} students; the first holds the board, {n - 1} wait; places in the order of asking: {in_order}")
        print(f"join the class        {pct(join_s)}")
        print(f"take a place          {pct(queue_s)}")
        print(f"GET /api/rigs         {pct(rigs_s)}   ({n - 1} waiting)")
        print(f"GET /api/tickets/{{t}}  {pct(ticket_s)}")
        hand: list[float] = []
        t_end = 0.0
        for k in range(turns):
            t = tickets[k]
            while (got := c.get(f"/api/tickets/{t['ticket']}", headers=people[k]).json())["state"] != "granted":
                time.sleep(0.02)
            if k:
                hand.append(time.perf_counter() - t_end)
            op = Stream(base, got["session_id"], got["operator_token"])
            op.wait(lambda st: len(st.t) > 50, 10, "samples")
            op.close()
            t_end = time.perf_counter()
            c.delete(f"/api/tickets/{t['ticket']}", headers=people[k])
        print(f"hand-over, {turns - 1} of them: turn ended to the next student holding a session: "
              f"{', '.join(f'{h:.2f}' for h in hand)} s (mean {np.mean(hand):.2f} s)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100, int(sys.argv[2]) if len(sys.argv) > 2 else 5)
