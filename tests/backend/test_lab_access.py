"""People and turns on a real server with the board double: who may drive the board, the queue, the hand-over."""

from __future__ import annotations

import sqlite3
import time
from typing import Any

import httpx
import pytest

from backend.clock import JumpClock
from backend.lab.people import People

from ..conftest import INSTRUCTOR, running_server
from .streams import Stream


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def student(c: httpx.Client, code: str, name: str) -> dict[str, str]:
    r = c.post("/api/auth/join", json={"code": code, "name": name})
    assert r.status_code == 200, r.text
    c.cookies.clear()  # a script's student: the Bearer, not the page's cookie
    return bearer(r.json()["token"])


def ticket(c: httpx.Client, tid: str, who: dict[str, str]) -> dict[str, Any]:
    r = c.get(f"/api/tickets/{tid}", headers=who)
    assert r.status_code == 200, r.text
    return r.json()


def asks_again(c: httpx.Client, rig: str, who: dict[str, str], tid: str, times: int = 2) -> None:
    """The queue's looks now, not its half-second ticks waited for: a student asking again for the rig gets the
    same ticket, and each ask has the queue look (``Turns.join`` and ``AgentQueue.join`` poke it)."""
    for _ in range(times):
        again = c.post(f"/api/rigs/{rig}/queue", headers=who)
        assert again.status_code in (200, 201) and again.json()["ticket"] == tid, again.text


def until(c: httpx.Client, tid: str, who: dict[str, str], state: str, timeout_s: float = 40) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while (t := ticket(c, tid, who))["state"] != state:
        assert time.monotonic() < deadline, (state, t)
        time.sleep(0.1)
    return t


def test_the_instructors_key_is_made_once_and_kept_only_as_its_scrypt_hash(tmp_path):
    db = tmp_path / "people.sqlite3"
    made = People(db).new_key
    assert made and len(made) >= 32  # 24 random bytes
    again = People(db)
    assert again.new_key is None  # shown once: a restart does not make (or show) another
    assert again.is_instructor(made) and not again.is_instructor(made + "x") and not again.is_instructor("")
    assert made.encode() not in db.read_bytes()
    salt, digest = sqlite3.connect(db).execute("SELECT salt, hash FROM instructor").fetchone()
    import hashlib
    assert digest == hashlib.scrypt(made.encode(), salt=salt, n=2**14, r=8, p=1, dklen=32)
    chosen = People(db, "the-owners-own-key-123")  # the owner's key replaces the made one
    assert chosen.is_instructor("the-owners-own-key-123") and not chosen.is_instructor(made)


def test_a_flood_of_wrong_keys_costs_at_most_ten_scrypt_checks_a_second_and_the_key_still_works(tmp_path,
                                                                                                monkeypatch):
    import hashlib

    people = People(tmp_path / "p.sqlite3", "the-owners-own-key-123")
    assert people.is_instructor("the-owners-own-key-123")  # seen once: cached
    real, calls = hashlib.scrypt, []
    monkeypatch.setattr(hashlib, "scrypt", lambda *a, **k: calls.append(1) or real(*a, **k))
    t0 = time.monotonic()
    assert not any(people.is_instructor(f"guess-{i:04d}-guess-guess") for i in range(100))
    spent = time.monotonic() - t0
    assert len(calls) <= 10 + 10 * spent + 1  # the bucket holds 10 and refills by 10 a second
    assert len(calls) < 100
    n = len(calls)
    assert not people.is_instructor("guess-0000-guess-guess") and len(calls) == n  # a known wrong guess: unchecked
    assert people.is_instructor("the-owners-own-key-123")  # the real key, with the bucket empty


def test_classes_and_joining_answer_each_mistake_with_its_own_status(tmp_path):
    with running_server(tmp_path) as base, httpx.Client(base_url=base, timeout=30) as c:
        assert c.post("/api/classes").status_code == 403  # anyone: not the instructor
        assert c.post("/api/classes", headers=bearer("guess-guess-guess")).status_code == 401
        code = c.post("/api/classes", headers=INSTRUCTOR)
        assert code.status_code == 201 and len(code.json()["code"].replace("-", "")) == 12  # 60 bits
        code = code.json()["code"]
        wrong = c.post("/api/auth/join", json={"code": "NOSUCH99", "name": "Ada"})
        assert wrong.status_code == 404 and "check it with your instructor" in wrong.json()["detail"]
        blank = c.post("/api/auth/join", json={"code": code, "name": "  "})
        assert blank.status_code == 422 and blank.json()["detail"][0]["loc"] == ["body", "name"]
        ada = student(c, code.lower(), "Ada")  # codes are read out in a room: case does not matter
        me = c.get("/api/auth/me", headers=ada).json()
        assert me["kind"] == "student" and me["name"] == "Ada"
        assert c.post("/api/classes", headers=ada).status_code == 403  # a student is not the instructor
        assert c.get("/api/classes", headers=INSTRUCTOR).json() == [code]
        rigs = c.get("/api/rigs").json()  # a twin server: the twin pool, no queue
        assert [r["id"] for r in rigs] == ["twin"]
        r = c.post("/api/rigs/twin/queue", headers=ada)
        assert r.status_code == 422 and "needs no queue" in r.text
        twin = c.post("/api/sessions", json={})  # anyone practises on the twin, no login
        assert twin.status_code == 201


# the board's slot and call, a class's: nothing lapses by itself while a test's steps run on a loaded machine; a
# test that wants a slot or a call over jumps the lab's clock past it (the queue's rules in virtual time:
# tests/backend/test_turns.py)
SLOT_S = 600.0
CALL_S = 120.0


@pytest.fixture
def clock() -> JumpClock:
    return JumpClock()


@pytest.fixture
def lab(fake_quanser, tmp_path, clock):
    with running_server(tmp_path, clock, backend="quanser", slot_s=SLOT_S, turn_timeout_s=CALL_S) as base, \
            httpx.Client(base_url=base, timeout=60) as c:
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        yield c, base, code, fake_quanser


def test_the_board_is_a_students_or_the_instructors_and_nobody_drives_anothers(lab):
    c, _, code, _ = lab
    anyone = c.post("/api/sessions", json={"backend": "quanser"})
    assert anyone.status_code == 401 and "POST /api/auth/join" in anyone.json()["detail"]
    assert c.post("/api/sessions", json={"backend": "sim"}).status_code == 201  # the twin, as ever
    ada, bob = student(c, code, "Ada"), student(c, code, "Bob")
    s = c.post("/api/sessions", json={"backend": "quanser"}, headers=ada)
    assert s.status_code == 201, s.text
    s = s.json()
    board = next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")
    assert board["state"] == "in_use" and board["holder"]["name"] == "Ada" and board["queue_length"] == 0
    busy = c.post("/api/sessions", json={"backend": "quanser"}, headers=bob)
    assert busy.status_code == 409 and "/api/rigs/board/queue" in busy.json()["detail"]
    url = f"/api/sessions/{s['id']}"
    assert c.post(url + "/commands", json={"type": "stop"}, headers=bob).status_code == 403
    assert c.post(url + "/commands", json={"type": "stop"}).status_code == 401  # an observer
    assert c.delete(url, headers=bob).status_code == 403
    assert c.post("/api/rigs/board/stop", headers=bob).status_code == 403
    stop = c.post("/api/rigs/board/stop", headers=INSTRUCTOR)  # the instructor stops any rig
    assert stop.status_code == 200 and stop.json()["stopped"] == [s["id"]]
    queued = c.post("/api/rigs/board/queue", headers=bob)
    assert queued.status_code == 201 and queued.json()["position"] == 1 and queued.json()["operator_token"] is None
    assert queued.json()["wait_s"] == pytest.approx(SLOT_S / 2, abs=SLOT_S / 2)  # at most Ada's slot left
    assert c.post("/api/rigs/board/queue", headers=bob).json()["ticket"] == queued.json()["ticket"]  # one each
    peek = ticket(c, queued.json()["ticket"], ada)  # another student sees the place, never the token
    assert peek["operator_token"] is None
    ended = c.delete(url, headers=INSTRUCTOR)  # the instructor ends any session: Bob is called
    assert ended.status_code == 200
    got = until(c, queued.json()["ticket"], bob, "granted")
    assert got["operator_token"] and got["session_id"] != s["id"]
    assert ticket(c, queued.json()["ticket"], ada)["operator_token"] is None


def test_the_queue_serves_in_order_expires_slots_skips_the_absent_and_extends_only_while_nobody_waits(lab, clock):
    c, base, code, _ = lab
    ada, bob, cy, dee = (student(c, code, n) for n in ("Ada", "Bob", "Cy", "Dee"))
    a = c.post("/api/rigs/board/queue", headers=ada).json()
    assert a["state"] == "granted" and a["position"] == 0
    b = c.post("/api/rigs/board/queue", headers=bob).json()
    cc = c.post("/api/rigs/board/queue", headers=cy).json()
    assert (b["position"], cc["position"]) == (1, 2)
    assert next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")["queue_length"] == 2
    op = Stream(base, a["session_id"], a["operator_token"])  # Ada operates; her slot runs out
    try:
        clock.jump(SLOT_S)
        over = until(c, a["ticket"], ada, "done", 30)
        assert "slot is over" in over["reason"]
    finally:
        op.close()
    got_b = until(c, b["ticket"], bob, "granted")  # Bob is called and never shows up: his turn passes
    assert ticket(c, cc["ticket"], cy)["position"] == 1
    clock.jump(CALL_S)
    gone = until(c, b["ticket"], bob, "expired", 30)
    assert f"nobody operated the rig within {CALL_S:g} s" in gone["reason"]
    assert c.get(f"/api/sessions/{got_b['session_id']}").json()["state"] == "closed"
    got_c = until(c, cc["ticket"], cy, "granted")
    op = Stream(base, got_c["session_id"], got_c["operator_token"])
    try:
        ext = c.post(f"/api/tickets/{cc['ticket']}/extend", headers=cy)
        assert ext.status_code == 200 and ext.json()["slot_left_s"] == pytest.approx(SLOT_S, abs=0.5)
        assert c.post(f"/api/tickets/{cc['ticket']}/extend", headers=dee).status_code == 403  # not Dee's
        d = c.post("/api/rigs/board/queue", headers=dee).json()
        no = c.post(f"/api/tickets/{cc['ticket']}/extend", headers=cy)
        assert no.status_code == 409 and "1 student(s) wait" in no.json()["detail"]
        left = c.delete(f"/api/tickets/{cc['ticket']}", headers=cy)  # Cy is done early: Dee is called
        assert left.status_code == 200 and left.json()["state"] == "done"
    finally:
        op.close()
    assert until(c, d["ticket"], dee, "granted")["operator_token"]


def test_a_student_called_while_holding_too_many_sessions_loses_the_turn_and_the_board_is_not_flagged(lab):
    c, _, code, _ = lab
    ada, bob, cy = (student(c, code, n) for n in ("Ada", "Bob", "Cy"))
    for _ in range(4):  # the cap per client (max_sessions_per_client): Bob's twins, all open when he is called
        assert c.post("/api/sessions", json={"backend": "sim"}, headers=bob).status_code == 201
    a = c.post("/api/rigs/board/queue", headers=ada).json()  # Ada never operates: the rest fits in her call
    b, cc = (c.post("/api/rigs/board/queue", headers=w).json() for w in (bob, cy))
    assert c.delete(f"/api/tickets/{a['ticket']}", headers=ada).status_code == 200
    gone = until(c, b["ticket"], bob, "expired")
    assert "already had 4 open session(s) (at most 4)" in gone["reason"]
    assert until(c, cc["ticket"], cy, "granted")["operator_token"]
    board = next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")
    assert board["flag"] is None and board["holder"]["name"] == "Cy"


def test_between_two_students_the_cart_goes_back_to_its_start_and_a_serious_trip_waits_for_the_instructor(lab):
    c, base, code, double = lab
    ada, bob = student(c, code, "Ada"), student(c, code, "Bob")
    a = c.post("/api/rigs/board/queue", headers=ada).json()
    op = Stream(base, a["session_id"], a["operator_token"])
    watch = Stream(base, a["session_id"])
    try:
        r = c.post(f"/api/sessions/{a['session_id']}/commands", json={"type": "centre", "to_m": 0.1},
                   headers=bearer(a["operator_token"]))
        assert r.status_code == 200, r.text
        op.wait(lambda st: any(e["kind"] == "centred" for e in st.of("event")), 20, "the cart at +0.1 m")
        assert op.x[-1] == pytest.approx(0.1, abs=0.004)
        b = c.post("/api/rigs/board/queue", headers=bob).json()
        assert c.delete(f"/api/tickets/{a['ticket']}", headers=ada).status_code == 200  # the hand-over
    finally:
        op.close()
    assert watch.x[-1] == pytest.approx(0.0, abs=0.004), "the cart back where Ada's session started"
    watch.close()
    got = until(c, b["ticket"], bob, "granted")
    op = Stream(base, got["session_id"], got["operator_token"])
    try:
        double.faults(stall=True)  # the host stalls: the board's watchdog cuts the motor, the loop ends
        op.wait(lambda st: any(e["kind"] == "watchdog" for e in st.of("event")), 10, "the watchdog")
        double.faults()
        ada2 = c.post("/api/rigs/board/queue", headers=ada).json()
        assert c.delete(f"/api/tickets/{b['ticket']}", headers=bob).status_code == 200
    finally:
        op.close()
    board = next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")
    assert board["state"] == "tripped" and board["flag"].startswith("watchdog")
    asks_again(c, "board", ada, ada2["ticket"])  # two of the queue's looks now, not two ticks slept for
    assert ticket(c, ada2["ticket"], ada)["state"] == "waiting"  # nobody is called onto a flagged rig
    assert c.post("/api/rigs/board/clear", headers=ada).status_code == 403
    assert c.post("/api/rigs/board/clear", headers=INSTRUCTOR).status_code == 200
    assert until(c, ada2["ticket"], ada, "granted")["operator_token"]


def test_a_tickets_changes_are_pushed_and_only_its_owner_gets_the_token(lab):
    import json

    from websockets.sync.client import connect

    c, base, code, _ = lab
    ada, bob = student(c, code, "Ada"), student(c, code, "Bob")
    a = c.post("/api/rigs/board/queue", headers=ada).json()
    b = c.post("/api/rigs/board/queue", headers=bob).json()
    url = base.replace("http", "ws", 1) + f"/api/tickets/{b['ticket']}/stream"
    with connect(url, open_timeout=10) as mine, connect(url, open_timeout=10) as other:
        mine.send(json.dumps({"type": "auth", "token": bob["Authorization"][7:]}))
        other.send(json.dumps({"type": "auth", "token": ada["Authorization"][7:]}))  # not Ada's ticket
        first = json.loads(mine.recv(timeout=10))
        assert (first["state"], first["position"], first["operator_token"]) == ("waiting", 1, None)
        assert c.delete(f"/api/tickets/{a['ticket']}", headers=ada).status_code == 200  # Ada is done: Bob's turn
        seen = [json.loads(mine.recv(timeout=40))]
        while seen[-1]["state"] == "waiting":
            seen.append(json.loads(mine.recv(timeout=40)))
        assert seen[-1]["state"] == "granted" and seen[-1]["operator_token"] and seen[-1]["session_id"]
        theirs = [json.loads(other.recv(timeout=40))]
        while theirs[-1]["state"] == "waiting":
            theirs.append(json.loads(other.recv(timeout=40)))
        assert theirs[-1]["state"] == "granted" and theirs[-1]["operator_token"] is None
        assert c.delete(f"/api/tickets/{b['ticket']}", headers=bob).status_code == 200
        while (last := json.loads(mine.recv(timeout=40)))["state"] == "granted":
            pass
        assert last["state"] in ("done", "expired")  # the test's slot and call are short
    from websockets.exceptions import InvalidStatus

    with pytest.raises(InvalidStatus, match="403"):  # refused at the handshake: no such ticket
        connect(base.replace("http", "ws", 1) + "/api/tickets/nosuchticket/stream", open_timeout=10)


def iso(wall: float) -> str:
    from datetime import UTC, datetime
    return datetime.fromtimestamp(wall, tz=UTC).isoformat()


def test_bookings_refuse_overlaps_and_bad_slots_and_go_ahead_of_the_queue(lab, clock):
    c, base, code, _ = lab
    ada, bob, cy = (student(c, code, n) for n in ("Ada", "Bob", "Cy"))
    now = time.time()
    mine = c.post("/api/bookings", json={"rig_id": "board", "start": iso(now + 3600), "end": iso(now + 7200)},
                  headers=ada)
    assert mine.status_code == 201, mine.text
    over = c.post("/api/bookings", json={"rig_id": "board", "start": iso(now + 5400), "end": iso(now + 9000)},
                  headers=bob)
    assert over.status_code == 409 and "Ada" not in over.json()["detail"]  # names are the instructor's to see
    touching = c.post("/api/bookings", json={"rig_id": "board", "start": iso(now + 7200), "end": iso(now + 9000)},
                      headers=bob)
    assert touching.status_code == 201  # end to start: no overlap
    for body, field in (({"start": iso(now + 100), "end": iso(now + 50)}, "end"),
                        ({"start": iso(now - 200), "end": iso(now - 100)}, "end"),
                        ({"start": iso(now + 100), "end": iso(now + 100 + 5 * 3600)}, "end"),
                        ({"start": "2026-12-18T09:00:00", "end": iso(now + 200)}, "start"),  # no time zone
                        ({"start": "9999-01-01T09:00:00Z", "end": "9999-01-01T10:00:00Z"}, "start")):  # past a term
        r = c.post("/api/bookings", json={"rig_id": "board", **body}, headers=bob)
        assert r.status_code == 422 and field in r.json()["detail"][0]["loc"], (body, r.text)
    assert c.post("/api/bookings", json={"rig_id": "board", "start": iso(now + 10), "end": iso(now + 20)}).status_code == 401
    again = c.post("/api/bookings", json={"rig_id": "board", "start": iso(now + 9000), "end": iso(now + 9600)},
                   headers=bob)
    assert again.status_code == 201
    third = c.post("/api/bookings", json={"rig_id": "board", "start": iso(now + 9600), "end": iso(now + 9900)},
                   headers=bob)
    assert third.status_code == 409 and "at most 2 each" in third.json()["detail"]  # no booking the whole term
    assert c.delete(f"/api/bookings/{again.json()['id']}", headers=bob).status_code == 200
    assert c.delete(f"/api/bookings/{mine.json()['id']}", headers=bob).status_code == 403
    assert c.delete(f"/api/bookings/{mine.json()['id']}", headers=INSTRUCTOR).status_code == 200
    assert [b["owner"]["name"] for b in c.get("/api/bookings", headers=INSTRUCTOR).json()] == ["Bob"]
    assert [b["owner"] for b in c.get("/api/bookings").json()] == [{"kind": "student"}]  # anyone: no name, no id
    assert [b["owner"] for b in c.get("/api/bookings", headers=ada).json()] == [{"kind": "student"}]
    assert [(b["mine"], b["owner"]["name"]) for b in c.get("/api/bookings", headers=bob).json()] == [(True, "Bob")]

    b = c.post("/api/rigs/board/queue", headers=bob).json()  # Bob holds the board, Cy waits
    op_b = Stream(base, b["session_id"], b["operator_token"])
    try:
        cc = c.post("/api/rigs/board/queue", headers=cy).json()
        soon = clock.wall()
        r = c.post("/api/bookings", json={"rig_id": "board", "start": iso(soon + 4), "end": iso(soon + 24)}, headers=ada)
        assert r.status_code == 201, r.text
        a = c.post("/api/rigs/board/queue", headers=ada).json()
        assert (ticket(c, cc["ticket"], cy)["position"], a["position"]) == (1, 2)
        clock.jump(4.0)  # Ada's booking begins
        ended = until(c, b["ticket"], bob, "done", 30)
        assert "booked from now by Ada" in ended["reason"]
    finally:
        op_b.close()
    got = until(c, a["ticket"], ada, "granted")  # Ada, booked, goes ahead of Cy
    op_a = Stream(base, got["session_id"], got["operator_token"])
    try:
        assert got["slot_left_s"] == pytest.approx(24 - (clock.wall() - soon), abs=2.5)  # to her booking's end (past a slot)
        assert ticket(c, cc["ticket"], cy)["state"] == "waiting"
    finally:
        op_a.close()


def test_a_students_notebook_is_theirs_and_the_instructors_by_token_or_by_the_pages_cookie(tmp_path):
    with running_server(tmp_path, twin_speed=4.0) as base, httpx.Client(base_url=base, timeout=30) as c, \
            httpx.Client(base_url=base, timeout=30) as page:
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        joined = page.post("/api/auth/join", json={"code": code, "name": "Ada"})  # the page: its cookie
        cookie = joined.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie and "path=/" in cookie
        ada = bearer(joined.json()["token"])
        bob = student(c, code, "Bob")
        nb = page.post("/api/notebooks", json={"title": "Ada's lab"}).json()
        assert nb["owner"] == f"student:{joined.json()['student_id']}"
        url = f"/api/notebooks/{nb['id']}"
        assert page.get(url).status_code == 200  # by the cookie
        assert c.get(url, headers=ada).status_code == 200  # by her token
        assert c.get(url, headers=bob).status_code == 403
        assert c.get(url + "/report", headers=bob).status_code == 403
        assert c.get(url).status_code == 401  # anyone: sign in
        assert c.get(url, headers=INSTRUCTOR).status_code == 200  # the instructor reads every notebook
        listed = c.get("/api/notebooks", headers=INSTRUCTOR).json()
        assert [n["owner"] for n in listed if n["id"] == nb["id"]] == [nb["owner"]]
        assert c.get("/api/notebooks", headers=ada).status_code == 403
        evil = page.post("/api/notebooks", json={}, headers={"Origin": "http://evil.example"})
        assert evil.status_code == 403  # the cookie never works from another site's page (and is SameSite)
        anyone = c.post("/api/notebooks", json={}).json()  # no sign-in: anyone's with the id, as before
        assert anyone["owner"] == "" and c.get(f"/api/notebooks/{anyone['id']}", headers=bob).status_code == 200

        s = c.post("/api/sessions", json={"backend": "sim"}, headers=bob).json()  # Bob's twin session
        op = bearer(s["operator_token"])
        plan = {"plan": "free_swing", "alpha0_deg": 5, "duration_s": 3, "notebook_id": nb["id"]}
        into = c.post(f"/api/sessions/{s['id']}/runs", json=plan, headers=op)
        assert into.status_code == 401, into.text  # an operator token says nobody's name: sign in
        into = c.post(f"/api/sessions/{s['id']}/runs", json=plan, headers=bob)
        assert into.status_code == 403, into.text  # Bob, signed in: not into Ada's notebook
        mine = c.post("/api/notebooks", json={}, headers=bob).json()
        ok = c.post(f"/api/sessions/{s['id']}/runs", json={**plan, "notebook_id": mine["id"]}, headers=bob)
        assert ok.status_code == 202, ok.text  # his own token operates his session and writes in his notebook
        assert page.post("/api/auth/leave").status_code == 200
        assert page.get(url).status_code == 401  # the cookie is gone
