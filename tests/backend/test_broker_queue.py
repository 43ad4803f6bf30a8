"""The queue of a rig agent's rig, shared by two web replicas through one real Redis, with the students in one
real PostgreSQL (a token issued by one replica is known to the other). The agent is a real ``gantry-lab rig``
process; the replicas are real servers sharing one lab clock that the tests jump past a call or a slot
(lab_procs.queue_lab), with a class's times: a 10-minute slot, a 2-minute call.

The queue's rules are the board's (tests/backend/test_lab_access.py has them on one server's board); here they must hold
whichever replica a student asks: a FIFO queue, a slot per turn (the rig's own, set on the agent), a call
nobody answers passing on, a leave asked on the other replica than the session's, the hand-over (the cart
back where the turn began) between students, and a replica that dies with a turn leaving the rig to the
next student.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import cast

import httpx
import pytest
import redis

from backend.clock import JumpClock
from tests.backend.lab_procs import agent, join, listed, queue_lab, replica, running, until
from tests.backend.streams import Stream
from tests.backend.test_lab_access import asks_again
from tests.conftest import INSTRUCTOR

SLOT_S = 600.0  # a class's: the tests jump the replicas' clock past it (no step here takes minutes)
CALL_S = 120.0  # the turn's timeout: a called student who does not operate the rig within it loses the turn
MARGIN_S = 10.0  # a jump stops this short of a deadline ('not yet'), then goes this and a second past it


@pytest.fixture(scope="module")
def qlab(broker: str, postgres: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    """Replicas A and B on one PostgreSQL and the broker, their clock, and the twin rig agent q1 with its slot."""
    with queue_lab(broker, postgres, tmp_path_factory.mktemp("qlab"), SLOT_S, CALL_S) as lab:
        yield lab


rig = listed


def ticket(base: str, tid: str, who: dict[str, str]) -> dict[str, object]:
    r = httpx.get(base + f"/api/tickets/{tid}", headers=who, timeout=5)
    assert r.status_code == 200, r.text
    return r.json()


def looks(qlab: dict[str, object], who: dict[str, str], tid: str) -> None:
    """The queue looks now on both replicas (one is its clerk, one holds the turn): a student asks again on each."""
    for base in (str(qlab["A"]), str(qlab["B"])):
        with httpx.Client(base_url=base, timeout=10) as c:
            asks_again(c, "q1", who, tid, times=1)


def home_of(url: str, sid: str) -> str:
    raw = redis.Redis.from_url(url).get(f"gantry:session:{sid}")
    assert raw is not None
    return str(json.loads(raw)["home"])


def test_the_queue_of_an_agents_rig_serves_in_order_whichever_replica_is_asked(qlab):
    a, b, code, clock = str(qlab["A"]), str(qlab["B"]), str(qlab["code"]), cast(JumpClock, qlab["clock"])
    base = {"A": a, "B": b}
    ada, bob, cy = join(a, code, "Ada"), join(b, code, "Bob"), join(a, code, "Cy")
    # Ada takes the free rig at once on B: a turn of the queue (with its slot), not a bare session
    r = httpx.post(b + "/api/sessions", json={"rig": "q1"}, headers=ada, timeout=20)
    assert r.status_code == 201, r.text
    sid, token = r.json()["id"], r.json()["operator_token"]
    assert home_of(str(qlab["broker"]), sid) == "B"
    listed = rig(a)
    assert listed["state"] == "in_use" and listed["holder"]["name"] == "Ada" and listed["slot_s"] == SLOT_S  # type: ignore[index]
    # nobody jumps the queue: not anyone on the twin, not another student
    assert httpx.post(a + "/api/sessions", json={"rig": "q1"}, timeout=10).status_code == 409
    # Bob asks on A, Cy on B: first come, first served; asking again is the same ticket
    tb = httpx.post(a + "/api/rigs/q1/queue", headers=bob, timeout=10)
    assert tb.status_code == 201 and tb.json()["position"] == 1 and tb.json()["state"] == "waiting", tb.text
    tc = httpx.post(b + "/api/rigs/q1/queue", headers=cy, timeout=10).json()
    assert tc["position"] == 2
    bob_t, cy_t = str(tb.json()["ticket"]), str(tc["ticket"])
    assert httpx.post(b + "/api/rigs/q1/queue", headers=bob, timeout=10).json()["ticket"] == bob_t
    kept = redis.Redis.from_url(str(qlab["broker"]))
    assert kept.pttl(f"gantry:ticket:{bob_t}") == -1  # no expiry while it waits (a long queue waits for hours)
    seen = ticket(b, bob_t, bob)
    assert seen["position"] == 1 and 0 < seen["wait_s"] <= SLOT_S  # type: ignore[operator]
    assert ticket(a, cy_t, cy)["wait_s"] == pytest.approx(seen["wait_s"] + SLOT_S, abs=1.0)  # type: ignore[operator]
    assert rig(b)["queue_length"] == 2 and rig(a)["queue_length"] == 2
    queue = httpx.get(b + "/api/rigs/q1/queue", headers=INSTRUCTOR, timeout=5).json()
    assert queue["holder"]["name"] == "Ada" and [w["name"] for w in queue["waiting"]] == ["Bob", "Cy"]
    assert queue["holder"]["operator_token"] is None  # never in the instructor's list
    ada_t = str(queue["holder"]["ticket"])
    # Ada moves the cart off centre (a command through A reaches the rig), then ends her turn on A: B, her
    # session's replica, makes the rig ready, the cart driven back to where the turn began
    watch = Stream(a, sid, token)
    try:
        until(lambda: len(watch.t) > 50, 10)
        step = httpx.post(a + f"/api/sessions/{sid}/commands", json={"type": "centre", "to_m": 0.1},
                          headers={"Authorization": f"Bearer {token}"}, timeout=10)
        assert step.status_code == 200, step.text
        until(lambda: watch.x and abs(watch.x[-1] - 0.1) < 0.01, 15)
        extend = httpx.post(a + f"/api/tickets/{ada_t}/extend", headers=ada, timeout=5)
        assert extend.status_code == 409 and "2 student(s) wait" in extend.json()["detail"]
        left = httpx.delete(a + f"/api/sessions/{sid}", headers={"Authorization": f"Bearer {token}"}, timeout=70)
        assert left.status_code == 200, left.text
        assert abs(watch.x[-1]) < 0.01, watch.x[-1]  # centred by the hand-over before it closed
    finally:
        watch.close()
    assert ticket(b, ada_t, ada)["state"] == "done"
    assert 0 < kept.pttl(f"gantry:ticket:{ada_t}") <= 7200_000  # an ended one is kept two hours
    # Bob is called (by whichever replica calls), his token to him only; he never shows up: the turn passes on
    granted = until(lambda: (v := ticket(b, bob_t, bob))["state"] == "granted" and v, 15, step_s=0.1)
    called = time.monotonic()  # his call began before this (its end is no later than CALL_S from now)
    assert granted["operator_token"] and granted["slot_left_s"] > SLOT_S - 2.5  # type: ignore[operator]  # a slot of his own, not Ada's rest
    assert ticket(a, bob_t, cy)["operator_token"] is None
    assert ticket(a, cy_t, cy)["position"] == 1
    # MARGIN_S before the call's end, as the test's own clock counts it (a loaded machine takes seconds between
    # the jump and the look: the margin is for that), then past it
    clock.jump(CALL_S - MARGIN_S - (time.monotonic() - called))
    looks(qlab, cy, cy_t)
    assert ticket(a, bob_t, bob)["state"] == "granted"  # not before the call's time
    clock.jump(MARGIN_S + 1.0)
    looks(qlab, cy, cy_t)
    gone = until(lambda: (v := ticket(a, bob_t, bob))["state"] != "granted" and v, 10, step_s=0.05)
    assert gone["state"] == "expired" and "nobody operated" in gone["reason"]
    # Cy is called; she operates through the replica that is not her session's: the call counts as answered
    mine = until(lambda: (v := ticket(b, cy_t, cy))["state"] == "granted" and v, 20, step_s=0.1)
    csid, ctoken = str(mine["session_id"]), str(mine["operator_token"])
    other = base["A" if home_of(str(qlab["broker"]), csid) == "B" else "B"]
    beat = httpx.post(other + f"/api/sessions/{csid}/heartbeat", headers={"Authorization": f"Bearer {ctoken}"})
    assert beat.status_code == 200, beat.text
    assert httpx.post(other + f"/api/tickets/{cy_t}/extend", headers=cy, timeout=5).status_code == 200  # nobody waits
    extended = time.monotonic()
    clock.jump(SLOT_S - MARGIN_S - (time.monotonic() - extended))  # a whole slot from the extension, all but a margin
    looks(qlab, cy, cy_t)  # (the holder asking again is her granted ticket, and a look)
    assert ticket(other, cy_t, cy)["state"] == "granted"
    clock.jump(MARGIN_S + 1.0)
    looks(qlab, cy, cy_t)
    done = until(lambda: (v := ticket(other, cy_t, cy))["state"] != "granted" and v, 10, step_s=0.05)
    assert done["state"] == "done" and "slot is over" in done["reason"], done
    until(lambda: rig(a)["state"] == "free" and rig(b)["state"] == "free", 10, step_s=0.1)
    assert rig(a)["queue_length"] == 0


def iso(wall: float) -> str:
    return datetime.fromtimestamp(wall, tz=UTC).isoformat()


def test_a_booking_of_an_agents_rig_comes_before_its_queue_on_every_replica(qlab):
    a, b, code, clock = str(qlab["A"]), str(qlab["B"]), str(qlab["code"]), cast(JumpClock, qlab["clock"])
    ivy, jo, hal = join(a, code, "Ivy"), join(b, code, "Jo"), join(a, code, "Hal")
    r = httpx.post(a + "/api/sessions", json={"rig": "q1"}, headers=ivy, timeout=20)
    assert r.status_code == 201, r.text
    tj = httpx.post(b + "/api/rigs/q1/queue", headers=jo, timeout=10).json()
    start = clock.wall() + 60.0  # a minute from now: the clock jumps to it
    booked = httpx.post(b + "/api/bookings", json={"rig_id": "q1", "start": iso(start), "end": iso(start + 60)},
                        headers=hal, timeout=10)
    assert booked.status_code == 201, booked.text
    overlap = httpx.post(a + "/api/bookings", json={"rig_id": "q1", "start": iso(start + 30), "end": iso(start + 90)},
                         headers=jo, timeout=10)
    assert overlap.status_code == 409 and "Hal" not in overlap.json()["detail"]  # a name is the instructor's to see
    # Ivy's turn (granted before the booking) ends where the booking begins
    ivy_t = str(httpx.get(a + "/api/rigs/q1/queue", headers=INSTRUCTOR).json()["holder"]["ticket"])
    clock.jump(start - MARGIN_S - clock.wall())
    looks(qlab, jo, str(tj["ticket"]))
    assert ticket(b, ivy_t, ivy)["state"] == "granted"  # not before the booking begins
    clock.jump(MARGIN_S + 1.0)
    looks(qlab, jo, str(tj["ticket"]))
    over = until(lambda: (v := ticket(b, ivy_t, ivy))["state"] != "granted" and v, 10, step_s=0.05)
    assert over["state"] == "done" and "booked from now by Hal" in over["reason"], over
    assert clock.wall() < start + MARGIN_S + 5.0  # where the booking begins, not her slot's end
    # in the booked slot only its owner is called, though Jo waited first
    th = httpx.post(a + "/api/rigs/q1/queue", headers=hal, timeout=10).json()
    assert until(lambda: ticket(b, str(th["ticket"]), hal)["state"] == "granted", 20, step_s=0.1)
    assert ticket(a, str(tj["ticket"]), jo)["state"] == "waiting"
    assert httpx.delete(b + f"/api/tickets/{th['ticket']}", headers=hal, timeout=70).status_code == 200
    looks(qlab, jo, str(tj["ticket"]))  # the clerk looks (on one replica or the other)
    assert ticket(a, str(tj["ticket"]), jo)["state"] == "waiting"  # the booking still runs
    assert httpx.delete(a + f"/api/bookings/{booked.json()['id']}", headers=hal, timeout=10).status_code == 200
    assert until(lambda: ticket(b, str(tj["ticket"]), jo)["state"] == "granted", 20, step_s=0.1)
    assert httpx.delete(a + f"/api/tickets/{tj['ticket']}", headers=jo, timeout=70).status_code == 200
    until(lambda: rig(a)["state"] == "free", 10, step_s=0.1)


def test_a_student_asks_for_any_twin_rig_and_gets_the_free_one(qlab):
    a, b, code, where = str(qlab["A"]), str(qlab["B"]), str(qlab["code"]), Path(str(qlab["where"]))
    kim, lee = join(a, code, "Kim"), join(b, code, "Lee")
    assert httpx.post(a + "/api/queue", json={"kind": "twin"}).status_code == 401
    bad = httpx.post(a + "/api/queue", json={"kind": "lathe"}, headers=kim)
    assert bad.status_code == 422 and "kind" in bad.text
    none = httpx.post(a + "/api/queue", json={"kind": "quanser"}, headers=kim)
    assert none.status_code == 422 and "no quanser rig" in none.json()["detail"][0]["msg"]
    q2 = agent(str(qlab["broker"]), where, "q2", GANTRY_SLOT_S=str(SLOT_S))
    try:
        r = httpx.post(a + "/api/sessions", json={"rig": "q1"}, headers=kim, timeout=20)
        assert r.status_code == 201, r.text
        got = httpx.post(b + "/api/queue", json={"kind": "twin"}, headers=lee, timeout=20)
        assert got.status_code == 201, got.text
        assert got.json()["rig"] == "q2"  # q1 is Kim's: the free one
        tl = str(got.json()["ticket"])
        view = until(lambda: (v := ticket(a, tl, lee))["state"] == "granted" and v, 10, step_s=0.1)
        assert view["rig"] == "q2" and view["operator_token"]
        both = {x["id"]: x["state"] for x in httpx.get(b + "/api/rigs").json()}
        assert both["q1"] == "in_use" and both["q2"] == "in_use"
        kim_t = str(httpx.get(a + "/api/rigs/q1/queue", headers=INSTRUCTOR).json()["holder"]["ticket"])
        for base, tid, who in ((a, tl, lee), (b, kim_t, kim)):
            assert httpx.delete(base + f"/api/tickets/{tid}", headers=who, timeout=70).status_code == 200
        until(lambda: rig(a)["state"] == "free", 10, step_s=0.1)
    finally:
        q2.stop()


@pytest.mark.realtime  # a Redis TTL's lapse, on the wall clock
def test_a_killed_board_agent_is_offline_within_2_s_its_session_ends_and_its_motor_is_off(qlab):
    """On the package's double of Quanser's HIL API: a commissioning run (every replica lists the rig as
    commissioning) drives the motor when the agent is killed."""
    a, b, where = str(qlab["A"]), str(qlab["B"]), Path(str(qlab["where"]))
    writes, control = where / "b1-writes.log", where / "b1-faults.json"
    control.write_text("{}")
    b1 = agent(str(qlab["broker"]), where, "b1", backend="quanser-emulated", GANTRY_HIL_DOUBLE_LOG=str(writes),
               GANTRY_HIL_DOUBLE_CONTROL=str(control))
    try:
        worker = int(json.loads(redis.Redis.from_url(str(qlab["broker"])).hget("gantry:rigs", "b1"))["worker_pid"])
        anyone = httpx.post(a + "/api/sessions", json={"rig": "b1"}, timeout=10)
        assert anyone.status_code == 401  # a board is for the class and the instructor
        r = httpx.post(b + "/api/sessions", json={"rig": "b1"}, headers=INSTRUCTOR, timeout=30)
        assert r.status_code == 201, r.text
        sid, token = r.json()["id"], r.json()["operator_token"]
        op = Stream(b, sid, token)
        try:
            run = httpx.post(b + f"/api/sessions/{sid}/runs", json={"plan": "commission"},
                             headers={"Authorization": f"Bearer {token}"}, timeout=10)
            assert run.status_code == 202, run.text
            until(lambda: next(x for x in httpx.get(a + "/api/rigs").json() if x["id"] == "b1")["state"]
                  == "commissioning", 3, step_s=0.1)
            until(lambda: any(abs(float(v)) > 0.5 for v in _volts(writes)[-50:]), 15, step_s=0.02)
            b1.kill()
            t0 = time.monotonic()
            until(lambda: next(x for x in httpx.get(a + "/api/rigs").json() if x["id"] == "b1")["state"]
                  == "offline", 2.0, step_s=0.05)
            assert time.monotonic() - t0 < 2.0
            until(lambda: httpx.get(b + f"/api/sessions/{sid}").json()["state"] == "closed", 5, step_s=0.05)
            until(lambda: not running(worker), 10, step_s=0.05)  # its rig process stopped the motor and exited
            last = writes.read_text().split()[-1]
            assert last == "closed" or float(last) == 0.0, writes.read_text().splitlines()[-5:]
            assert any(e["kind"] == "rig_lost" for e in op.of("event"))
        finally:
            op.close()
    finally:
        b1.stop()


def _volts(log: Path) -> list[float]:
    if not log.exists():
        return []
    return [float(v) for _, v in (line.split() for line in log.read_text().splitlines()) if v != "closed"]



@pytest.mark.realtime  # a Redis TTL's lapse, on the wall clock
def test_a_replica_that_dies_with_a_turn_leaves_the_rig_to_the_next_student(qlab):
    a, code, where = str(qlab["A"]), str(qlab["code"]), Path(str(qlab["where"]))
    c, base_c = replica(str(qlab["broker"]), where, "C", "--database", str(qlab["db"]), GANTRY_REPLICA_ID="C",
                        GANTRY_TURN_TIMEOUT_S=str(CALL_S))
    try:
        dee, eve = join(a, code, "Dee"), join(a, code, "Eve")
        r = httpx.post(base_c + "/api/sessions", json={"rig": "q1"}, headers=dee, timeout=20)
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        te = httpx.post(a + "/api/rigs/q1/queue", headers=eve, timeout=10).json()
        assert te["state"] == "waiting" and te["position"] == 1
        dee_t = str(httpx.get(a + "/api/rigs/q1/queue", headers=INSTRUCTOR).json()["holder"]["ticket"])
        c.kill()
        t0 = time.monotonic()
        # the rig's agent closes the session of a replica that is gone; the turn's key lapses with it; a
        # replica still running calls Eve
        granted = until(lambda: (v := ticket(a, str(te["ticket"]), eve))["state"] == "granted" and v, 20,
                        step_s=0.1)
        assert time.monotonic() - t0 < 12
        assert granted["session_id"] != sid
        over = ticket(a, dee_t, dee)
        assert over["state"] == "done" and "web server that held your session stopped" in over["reason"]
        assert httpx.get(a + f"/api/sessions/{sid}").status_code == 404  # its record went with its replica
        httpx.delete(a + f"/api/tickets/{te['ticket']}", headers=eve, timeout=70)
        until(lambda: rig(a)["state"] == "free", 10, step_s=0.1)
    finally:
        c.stop()
