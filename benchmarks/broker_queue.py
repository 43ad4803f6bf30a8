"""A rig agent's queue through Redis: 100 students join a class and queue for one twin rig agent, on two web
replicas (one redis-server, one PostgreSQL), and every one of them is served.

Run: ``.venv/bin/python benchmarks/broker_queue.py [students, default 100]``.

Students join on replica A and B alternately and take their place on the replica they joined. Printed: the
latency of joining and of taking a place (p50, p99, max), of ``GET /api/rigs`` and of a ticket's ``GET`` on
each replica with the whole class waiting, whether the places are the order of asking (across replicas), and
then the turns: each student, called, connects as the operator through the replica that did not open the
session, sees samples, and ends the turn on the replica they joined; the hand-over is the time from asking to
end one turn to the next student holding a session (the cart's return, the pendulum at rest, the session
closed, the next student called by the clerk, their session opened on the rig).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import redis

sys.path.insert(0, ".")
from tests.backend.lab_procs import Proc, agent, replica, start_redis
from tests.backend.streams import Stream
from tests.conftest import INSTRUCTOR, new_database, postgres_server


def pct(xs: list[float]) -> str:
    a = 1e3 * np.array(xs)
    return f"p50 {np.percentile(a, 50):6.1f} ms  p99 {np.percentile(a, 99):6.1f} ms  max {a.max():6.1f} ms"


def timed(fn) -> tuple[float, httpx.Response]:  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(n: int) -> None:
    where = Path(tempfile.mkdtemp(prefix="gantry-bench-queue-"))
    rs, url = start_redis(where)
    procs: list[Proc] = []
    try:
        with postgres_server() as pg:
            db = new_database(pg)
            procs.append(agent(url, where, "q1", GANTRY_SLOT_S="600"))
            bases = []
            for name in ("A", "B"):
                p, base = replica(url, where, name, "--database", db, GANTRY_REPLICA_ID=name)
                procs.append(p)
                bases.append(base)
            serve(n, bases, url)
    finally:
        for p in procs:
            p.stop()
        rs.terminate()


def serve(n: int, bases: list[str], url: str) -> None:
    a, b = bases
    code = httpx.post(a + "/api/classes", headers=INSTRUCTOR).json()["code"]
    join_s, queue_s, people, tickets, home = [], [], [], [], []
    with httpx.Client(timeout=60) as c:
        for i in range(n):
            base = bases[i % 2]
            dt, r = timed(lambda i=i, base=base: c.post(base + "/api/auth/join",
                                                        json={"code": code, "name": f"student {i:03d}"}))
            join_s.append(dt)
            who = {"Authorization": f"Bearer {r.json()['token']}"}
            dt, r = timed(lambda who=who, base=base: c.post(base + "/api/rigs/q1/queue", headers=who))
            assert r.status_code == 201, r.text
            queue_s.append(dt)
            people.append(who)
            tickets.append(r.json()["ticket"])
            home.append(base)
        rigs_s = {x: [timed(lambda x=x: c.get(x + "/api/rigs"))[0] for _ in range(50)] for x in bases}
        ticket_s = {x: [timed(lambda k=k, x=x: c.get(x + f"/api/tickets/{tickets[k]}", headers=people[k]))[0]
                        for k in range(0, n, max(1, n // 50))] for x in bases}
        views = [c.get(b + f"/api/tickets/{t}", headers=w).json() for t, w in zip(tickets, people, strict=True)]
        in_order = [v["position"] for v in views] == [0, *range(1, n)] and views[0]["state"] == "granted"
        print(f"{n} students on 2 replicas; the first holds the rig, {n - 1} wait; places in the order of "
              f"asking (read on B): {in_order}")
        print(f"join the class         {pct(join_s)}")
        print(f"take a place           {pct(queue_s)}")
        for x, name in zip(bases, "AB", strict=True):
            print(f"GET /api/rigs on {name}     {pct(rigs_s[x])}   ({n - 1} waiting)")
            print(f"GET /api/tickets on {name}  {pct(ticket_s[x])}")
        r = redis.Redis.from_url(url)
        hand, leave_s, served = [], [], 0
        t_asked = 0.0
        for k in range(n):
            deadline = time.monotonic() + 30  # out of order, the next one is never called: this fails
            while (got := c.get(home[k] + f"/api/tickets/{tickets[k]}", headers=people[k]).json())["state"] != "granted":
                assert got["state"] == "waiting" and time.monotonic() < deadline, got
                time.sleep(0.01)
            if k:
                hand.append(time.perf_counter() - t_asked)
            sid = got["session_id"]
            owner = json.loads(r.get(f"gantry:session:{sid}"))["home"]  # type: ignore[arg-type]
            other = b if owner == "A" else a
            op = Stream(other, sid, got["operator_token"])
            op.wait(lambda st: len(st.t) > 50, 10, "samples")
            op.close()
            t_asked = time.perf_counter()
            dt, left = timed(lambda k=k: c.delete(home[k] + f"/api/tickets/{tickets[k]}", headers=people[k]))
            assert left.status_code == 200 and left.json()["state"] == "done", left.text
            leave_s.append(dt)
            served += 1
        print(f"served {served} of {n}, each in the order of asking")
        print(f"end a turn (the hand-over; the session on either replica)  {pct(leave_s)}")
        print(f"asked to end to the next student holding a session        {pct(hand)}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100)
