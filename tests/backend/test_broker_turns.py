"""The grace of an agent's rig's queue across two replicas (real ``gantry-lab`` processes, one real Redis, one
real PostgreSQL): the holder's operator connection on the replica that is not the session's home keeps the turn
(that replica says when it saw them); once it closes, the turn passes on after the grace."""

from __future__ import annotations

import time

import httpx
import pytest

from tests.backend.lab_procs import agent, join, replica
from tests.backend.streams import Stream
from tests.backend.test_broker_queue import ticket
from tests.conftest import INSTRUCTOR, new_database

GRACE_S = 5.0


@pytest.mark.realtime  # the grace on real replicas' clocks (tests/backend/test_turns.py: in virtual time)
def test_a_holder_seen_on_the_other_replica_keeps_the_turn_and_loses_it_after_the_grace_once_gone(
        broker, postgres, tmp_path):
    db = new_database(postgres)
    procs = [agent(broker, tmp_path, "g1", GANTRY_SLOT_S="600")]
    try:
        bases = {}
        for name in ("A", "B"):
            p, bases[name] = replica(broker, tmp_path, name, "--database", db, GANTRY_REPLICA_ID=name,
                                     GANTRY_TURN_GRACE_S=str(GRACE_S), GANTRY_TURN_TIMEOUT_S="30")
            procs.append(p)
        a, b = bases["A"], bases["B"]
        code = httpx.post(a + "/api/classes", headers=INSTRUCTOR).json()["code"]
        ada, bob = join(a, code, "Ada"), join(a, code, "Bob")
        r = httpx.post(b + "/api/sessions", json={"rig": "g1"}, headers=ada, timeout=30)  # at once, at home on B
        assert r.status_code == 201, r.text
        s, mine = r.json(), r.json()["ticket"]
        assert mine["state"] == "granted" and mine["session_id"] == s["id"]
        assert [t["ticket"] for t in httpx.get(a + "/api/tickets", headers=ada).json()] == [mine["ticket"]]
        queued = httpx.post(a + "/api/rigs/g1/queue", headers=bob).json()
        assert queued["state"] == "waiting" and queued["watch_session_id"] == s["id"]
        op = Stream(a, s["id"], s["operator_token"])  # Ada's page is served by A, the session lives on B
        try:
            op.wait(lambda st: len(st.t) > 50, 20, "Ada's samples through A")
            time.sleep(3 * GRACE_S)
            assert ticket(b, mine["ticket"], ada)["state"] == "granted"  # B heard from A that she is there
            assert ticket(a, queued["ticket"], bob)["state"] == "waiting"
        finally:
            op.close()  # her tab closes
        gone = time.monotonic()
        while (got := ticket(a, queued["ticket"], bob))["state"] != "granted":
            assert time.monotonic() - gone < GRACE_S + 10.0, got
            time.sleep(0.1)
        assert time.monotonic() - gone >= GRACE_S - 0.5
        over = ticket(a, mine["ticket"], ada)
        assert over["state"] == "expired" and f"gone for {GRACE_S:g} s" in over["reason"]
    finally:
        for p in procs:
            p.stop()
