"""A class period through the API, on the HIL double (``--backend quanser-emulated``) with a 5 s grace: a free
board taken at once has a ticket, a closed tab passes the turn on, a reload keeps it, hand-overs leave the rig
free, and the instructor sees every session by its student's name."""

from __future__ import annotations

import time
from typing import Any

import httpx
import pytest

from ..conftest import INSTRUCTOR, running_server
from .conftest import commissioned
from .streams import Stream
from .test_lab_access import bearer, student, ticket, until

GRACE_S = 5.0
BOARD = "q2_usb:0 (emulated)"


@pytest.fixture
def period(tmp_path, monkeypatch):
    commissioned(tmp_path, BOARD)  # the emulated board passed commissioning: the hand-over centres the cart
    # the board's clock in lockstep (as fake_quanser's): no stall of this VM can expire its watchdog, so a trip
    # or a flag is the queue's own doing (the grace is still the server's wall clock)
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_LOCKSTEP", "1")
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_SPEED", "8")
    with running_server(tmp_path, backend="quanser", quanser_sdk="emulated", slot_s=600.0, turn_timeout_s=30.0,
                        turn_grace_s=GRACE_S) as base, httpx.Client(base_url=base, timeout=60) as c:
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        yield c, base, code


def board(c: httpx.Client) -> dict[str, Any]:
    return next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")


@pytest.mark.realtime  # the grace on a real server's wall clock (tests/backend/test_turns.py: in virtual time)
def test_a_free_board_taken_at_once_has_a_ticket_and_a_closed_tab_passes_the_turn_after_the_grace(period):
    c, base, code = period
    ada, bob = student(c, code, "Ada"), student(c, code, "Bob")
    r = c.post("/api/sessions", json={"backend": "quanser"}, headers=ada)
    assert r.status_code == 201, r.text
    s, mine = r.json(), r.json()["ticket"]
    assert mine["state"] == "granted" and mine["session_id"] == s["id"] and mine["operator_token"] == s["operator_token"]
    assert mine["slot_left_s"] == pytest.approx(600.0, abs=5.0)
    assert [t["ticket"] for t in c.get("/api/tickets", headers=ada).json()] == [mine["ticket"]]  # a new tab finds it
    b = c.post("/api/rigs/board/queue", headers=bob).json()
    assert b["state"] == "waiting" and b["position"] == 1 and b["watch_session_id"] == s["id"]  # Bob may watch

    room = c.get("/api/sessions", headers=INSTRUCTOR).json()  # the instructor's room names the student
    row = next(x for x in room if x["id"] == s["id"])
    assert row["student"] == "Ada" and row["rig"] == "board" and row["run"] is None
    assert 0.0 <= row["age_s"] < 60.0
    assert "student" not in next(x for x in c.get("/api/sessions").json() if x["id"] == s["id"])  # not the public's
    twin = c.post("/api/sessions", json={"backend": "sim"}).json()
    assert next(x for x in c.get("/api/sessions", headers=INSTRUCTOR).json()
                if x["id"] == twin["id"])["student"] == "anonymous twin"
    assert [x["id"] for x in c.get("/api/sessions?mine=true", headers=ada).json()] == [s["id"]]

    op = Stream(base, s["id"], s["operator_token"])
    op.wait(lambda st: len(st.t) > 100, 20, "Ada's samples")
    op.close()  # Ada closes her tab: no operator connection, no heartbeat from now
    gone = time.monotonic()
    got = until(c, b["ticket"], bob, "granted", GRACE_S + 10.0)
    waited = time.monotonic() - gone
    assert GRACE_S - 0.5 <= waited <= GRACE_S + 10.0, waited
    over = ticket(c, mine["ticket"], ada)
    assert over["state"] == "expired" and f"gone for {GRACE_S:g} s" in over["reason"]
    assert c.get(f"/api/sessions/{s['id']}").json()["state"] == "closed"

    # Bob reloads his page (the socket closes, a new one opens 2 s later): within the grace, the turn is his
    op = Stream(base, got["session_id"], got["operator_token"])
    op.wait(lambda st: len(st.t) > 50, 20, "Bob's samples")
    op.close()
    time.sleep(2.0)
    again = [t for t in c.get("/api/tickets", headers=bob).json() if t["state"] == "granted"]
    assert [t["ticket"] for t in again] == [b["ticket"]] and again[0]["operator_token"] == got["operator_token"]
    op = Stream(base, got["session_id"], again[0]["operator_token"])
    try:
        time.sleep(GRACE_S + 1.5)
        assert ticket(c, b["ticket"], bob)["state"] == "granted"
        assert board(c)["holder"]["name"] == "Bob"
    finally:
        op.close()


def test_five_hand_overs_in_a_row_leave_the_board_free_never_tripped_nor_flagged(period):
    c, base, code = period
    names = ["Ada", "Bob", "Cy", "Dee", "Eve", "Fay"]
    who = [student(c, code, n) for n in names]
    first = c.post("/api/sessions", json={"backend": "quanser"}, headers=who[0])
    assert first.status_code == 201, first.text
    tickets = [first.json()["ticket"]] + [c.post("/api/rigs/board/queue", headers=w).json() for w in who[1:]]
    seen_states: set[str] = set()
    for i in range(5):
        t = until(c, tickets[i]["ticket"], who[i], "granted", 60)
        sid = t["session_id"]
        op = Stream(base, sid, t["operator_token"])
        try:
            moved = c.post(f"/api/sessions/{sid}/commands", json={"type": "centre", "to_m": 0.1},
                           headers=bearer(t["operator_token"]))
            assert moved.status_code == 200, moved.text
            op.wait(lambda st: any(e["kind"] == "centred" for e in st.of("event")), 30, f"{names[i]}'s cart at 0.1 m")
            seen_states.add(board(c)["state"])
            ended = c.delete(f"/api/tickets/{t['ticket']}", headers=who[i])  # End my turn: the hand-over
            assert ended.status_code == 200 and ended.json()["state"] == "done", ended.text
        finally:
            op.close()
        events = c.get(f"/api/sessions/{sid}").json()["events"]
        serious = [e for e in events if e["kind"] in ("end_stop", "watchdog", "plant_error", "stall", "rig_lost")]
        assert serious == [], (names[i], serious)
        rig = board(c)
        seen_states.add(rig["state"])
        assert rig["flag"] is None, rig
    assert "tripped" not in seen_states, seen_states
    # the sixth student holds it now: ended too, the board is free for whoever comes next
    last = until(c, tickets[5]["ticket"], who[5], "granted", 60)
    assert c.delete(f"/api/tickets/{last['ticket']}", headers=who[5]).status_code == 200
    rig = board(c)
    assert (rig["state"], rig["flag"], rig["holder"], rig["queue_length"]) == ("free", None, None, 0)
