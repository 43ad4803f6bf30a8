"""Two web replicas and rig agents over one real redis-server, each a real ``gantry-lab`` process.

What crosses Redis here is what crosses a lab's network: a student on replica A
and an observer on replica B see the same samples, a command sent to B reaches
the rig, one operator per rig whichever replica is asked; a killed replica
leaves no motor driven (the rig's own watch stops it, the agent closes the
session) and the other replica serves on; a killed rig agent shows offline
within 2 s, its session ends and its rig process closes its sessions and exits.
"""

from __future__ import annotations

import json
import re
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import redis

from tests.backend.lab_procs import (
    agent,
    agent_ready,
    replica,
    replica_ready,
    running,
    start_agent,
    start_redis,
    start_replica,
    until,
)
from tests.backend.streams import Stream
from tests.conftest import INSTRUCTOR


@pytest.fixture(scope="module")
def lab(broker: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    """Replicas A and B and the rig agent r1, on the broker."""
    where = tmp_path_factory.mktemp("lab")
    r1, a, b = start_agent(broker, where, "r1"), start_replica(broker, where, "A"), start_replica(broker, where, "B")
    agent_ready(r1, broker, "r1")
    (a, base_a), (b, base_b) = replica_ready(a), replica_ready(b)
    yield {"A": base_a, "B": base_b, "where": where, "broker": broker}
    for p in (a, b, r1):
        p.stop()


def rig(base: str, rig_id: str) -> dict[str, object]:
    return next(r for r in httpx.get(base + "/api/rigs", timeout=5).json() if r["id"] == rig_id)


def open_on(base: str, rig_id: str) -> tuple[str, str]:
    r = httpx.post(base + "/api/sessions", json={"rig": rig_id}, timeout=15)
    assert r.status_code == 201, r.text
    return r.json()["id"], r.json()["operator_token"]


def sine(base: str, sid: str, token: str) -> httpx.Response:
    return httpx.post(base + f"/api/sessions/{sid}/commands", json={"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 5.0},
                      headers={"Authorization": f"Bearer {token}"}, timeout=10)


def test_an_operator_on_one_replica_and_an_observer_on_the_other_share_the_rig(lab):
    a, b = str(lab["A"]), str(lab["B"])
    assert rig(a, "r1")["state"] == rig(b, "r1")["state"] == "free"
    assert rig(a, "r1")["name"] == "Twin rig r1"
    sid, token = open_on(a, "r1")
    try:
        # one operator per rig, whichever replica is asked
        again = httpx.post(b + "/api/sessions", json={"rig": "r1"}, timeout=10)
        assert again.status_code == 409 and "one operator per rig" in again.json()["detail"]
        assert rig(b, "r1")["state"] == "in_use" and rig(b, "r1")["session_id"] == sid
        op, seen_a, seen_b = Stream(a, sid, token), Stream(a, sid), Stream(b, sid)
        try:
            until(lambda: len(seen_b.t) > 100 and len(seen_a.t) > 100, 10)
            # an observer cannot command, on either replica; a wrong token is not the operator's
            assert httpx.post(b + f"/api/sessions/{sid}/commands", json={"type": "stop"}).status_code == 401
            wrong = httpx.post(b + f"/api/sessions/{sid}/commands", json={"type": "stop"},
                               headers={"Authorization": "Bearer not-the-token"})
            assert wrong.status_code == 403
            # the operator's command sent to B reaches the rig: A's observer sees the sine's voltage
            r = sine(b, sid, token)
            assert r.status_code == 200 and r.json()["accepted"] == "sine", r.text
            until(lambda: any(abs(v) > 0.5 for v in seen_a.v[-200:]), 5)
            assert httpx.get(a + f"/api/sessions/{sid}").json()["mode"] == "sine"
            time.sleep(0.5)
            # the same samples on both replicas: every sample both saw has the same time and angle
            with seen_a._lock, seen_b._lock:
                on_a = dict(zip(seen_a.t, seen_a.alpha, strict=True))
                common = [(t, al) for t, al in zip(seen_b.t, seen_b.alpha, strict=True) if t in on_a]
            assert len(common) > 200
            assert all(on_a[t] == al for t, al in common)
            # the instructor's STOP through the other replica: the motor off, the session kept
            assert rig(b, "r1")["holder"]["kind"] == "anyone"
            stop = httpx.post(b + "/api/rigs/r1/stop", headers=INSTRUCTOR, timeout=10)
            assert stop.status_code == 200 and stop.json()["stopped"] == [sid]
            until(lambda: httpx.get(a + f"/api/sessions/{sid}").json()["mode"] == "off", 15)
            assert httpx.post(b + "/api/rigs/r1/stop", timeout=10).status_code == 403
        finally:
            for s in (op, seen_a, seen_b):
                s.close()
        # the operator closes from B; the rig is free on both
        assert httpx.delete(b + f"/api/sessions/{sid}", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        until(lambda: rig(a, "r1")["state"] == "free" and rig(b, "r1")["state"] == "free", 5)
        assert httpx.get(a + f"/api/sessions/{sid}").json()["state"] == "closed"
    finally:
        httpx.delete(a + f"/api/sessions/{sid}", headers={"Authorization": f"Bearer {token}"})


def test_a_session_on_a_rig_nobody_registered_or_without_a_broker_is_a_clear_422(lab, server):
    r = httpx.post(str(lab["A"]) + "/api/sessions", json={"rig": "r9"})
    assert r.status_code == 422 and "no rig 'r9'" in r.text
    r = httpx.post(server + "/api/sessions", json={"rig": "r1"})
    assert r.status_code == 422 and "--broker" in r.text
    assert httpx.get(str(lab["A"]) + "/api/sessions/nosuchsession").status_code == 404


@pytest.mark.realtime  # a Redis TTL's lapse, on the wall clock
def test_a_killed_rig_agent_is_offline_within_2_s_and_its_session_ends(lab):
    a, b, where = str(lab["A"]), str(lab["B"]), Path(str(lab["where"]))
    r2 = agent(str(lab["broker"]), where, "r2")
    try:
        worker = int(json.loads(redis.Redis.from_url(str(lab["broker"])).hget("gantry:rigs", "r2"))["worker_pid"])
        sid, token = open_on(a, "r2")
        op, seen_b = Stream(a, sid, token), Stream(b, sid)
        try:
            until(lambda: len(seen_b.t) > 50, 10)
            assert sine(a, sid, token).status_code == 200
            time.sleep(0.3)
            killed = time.monotonic()
            r2.kill()
            until(lambda: rig(a, "r2")["state"] == "offline" and rig(b, "r2")["state"] == "offline", 2.0, step_s=0.05)
            offline_s = time.monotonic() - killed
            assert offline_s < 2.0
            until(lambda: httpx.get(a + f"/api/sessions/{sid}").json()["state"] == "closed", 1.0)
            assert any(e["kind"] == "rig_lost" for e in httpx.get(a + f"/api/sessions/{sid}").json()["events"])
            until(lambda: any(m.get("kind") == "rig_lost" for m in seen_b.of("event")), 1.0)
            # the rig process, alone once its agent died, stopped its motor, closed its session and exited
            until(lambda: not running(worker), 3.0, step_s=0.05)
            assert re.search(r"rig process exits \(the web server's channel closed\); 1 session\(s\) closed", r2.output())
            refused = httpx.post(b + "/api/sessions", json={"rig": "r2"})
            assert refused.status_code == 409 and "offline" in refused.json()["detail"]
        finally:
            op.close()
            seen_b.close()
    finally:
        r2.stop()


@pytest.mark.realtime  # a Redis TTL's lapse, on the wall clock
def test_a_frozen_rig_agent_is_offline_and_when_it_wakes_its_rig_keeps_no_session_nobody_holds(lab):
    a, where = str(lab["A"]), Path(str(lab["where"]))
    r3 = agent(str(lab["broker"]), where, "r3")
    try:
        sid, token = open_on(a, "r3")
        op = Stream(a, sid, token)
        try:
            until(lambda: len(op.t) > 50, 10)
            assert sine(a, sid, token).status_code == 200
            r3.p.send_signal(signal.SIGSTOP)  # frozen: its rig process sees it stopped and stops the motor
            frozen = time.monotonic()
            until(lambda: rig(a, "r3")["state"] == "offline", 2.0, step_s=0.05)
            assert time.monotonic() - frozen < 2.0
            until(lambda: httpx.get(a + f"/api/sessions/{sid}").json()["state"] == "closed", 1.0)
            time.sleep(1.0)
            r3.p.send_signal(signal.SIGCONT)
            until(lambda: rig(a, "r3")["state"] == "free", 5, step_s=0.1)
            until(lambda: f"session {sid}: its web server" in r3.output() and "no longer holds the rig" in r3.output(), 5)
            sid2, token2 = open_on(a, "r3")  # the next session is the rig process's only one
            assert httpx.delete(a + f"/api/sessions/{sid2}", headers={"Authorization": f"Bearer {token2}"}).status_code == 200
        finally:
            op.close()
    finally:
        r3.p.send_signal(signal.SIGCONT)
        r3.stop()
    assert "rig process exits (shutdown); 0 session(s) closed" in r3.log.read_text()


@pytest.mark.realtime  # a Redis TTL's lapse, on the wall clock
def test_a_killed_replica_leaves_no_motor_driven_and_the_other_serves_on(lab):
    b, where = str(lab["B"]), Path(str(lab["where"]))
    c, base_c = replica(str(lab["broker"]), where, "C")
    try:
        sid, token = open_on(base_c, "r1")
        op, seen_b = Stream(base_c, sid, token), Stream(b, sid)
        try:
            until(lambda: len(seen_b.t) > 50, 10)
            assert sine(base_c, sid, token).status_code == 200
            until(lambda: any(abs(v) > 0.5 for v in seen_b.v[-100:]), 5)
            killed = time.monotonic()
            c.kill()
            # the operator's signs came through C: within its 0.5 s liveness the rig, a twin, holds by itself (its
            # clock stops: no sample, no volt after it; a board would stop its motor, test_lab_edges.py)
            lost = until(lambda: [m for m in seen_b.of("event") if m["kind"] == "held"], 2.0)
            assert time.monotonic() - killed < 1.5 and lost
            t_lost = lost[0]["t_s"]
            time.sleep(0.5)
            assert seen_b.t[-1] <= t_lost + 1e-9
            # C's key lapses: the agent closes its session and the rig is free for the next student, on B
            until(lambda: httpx.get(b + f"/api/sessions/{sid}").json()["state"] == "closed", 6)
            until(lambda: rig(b, "r1")["state"] == "free", 8, step_s=0.1)
            assert httpx.get(b + "/api/health").json()["status"] == "ok"
            sid2, token2 = open_on(b, "r1")
            assert httpx.delete(b + f"/api/sessions/{sid2}", headers={"Authorization": f"Bearer {token2}"}).status_code == 200
        finally:
            op.close()
            seen_b.close()
    finally:
        c.stop()


@pytest.mark.browser
def test_the_page_lists_the_lab_rigs_and_starts_a_session_on_a_free_one(lab, browser):
    a, b = str(lab["A"]), str(lab["B"])
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(b + "/")
    pg.wait_for_selector("#lab-rigs:not([hidden])")
    assert "Twin rig r1 (twin, free)" in pg.inner_text("#lab-rig")
    pg.select_option("#lab-rig", "r1")
    pg.click("#start-rig")
    pg.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.t.length > 100")
    sid = pg.evaluate("window.gantry.live.session.id")
    assert rig(a, "r1")["state"] == "in_use" and rig(a, "r1")["session_id"] == sid  # seen from the other replica
    token = pg.evaluate(f"sessionStorage.getItem('gantry-token-{sid}')")
    assert httpx.delete(a + f"/api/sessions/{sid}", headers={"Authorization": f"Bearer {token}"}).status_code == 200
    until(lambda: rig(b, "r1")["state"] == "free", 5)
    assert errors == []
    context.close()


def test_without_redis_a_replica_says_503_for_what_needs_it_and_serves_the_rest(tmp_path):
    """The broker gone: the replica's own twin still serves, what needs the broker is a clear 503, never a 500."""
    from tests.conftest import running_server

    proc, url = start_redis(tmp_path)
    try:
        with running_server(tmp_path / "data", broker=url) as base:
            assert httpx.get(base + "/api/health").json()["broker"] == "ok"
            proc.terminate()
            proc.wait(10)
            until(lambda: httpx.get(base + "/api/health").json()["broker"] != "ok", 5)
            rigs = httpx.get(base + "/api/rigs", timeout=10)
            assert rigs.status_code == 200 and [r["id"] for r in rigs.json()] == ["twin"]
            r = httpx.post(base + "/api/sessions", json={"rig": "r1"}, timeout=10)
            assert r.status_code == 503 and "broker (Redis) does not answer" in r.json()["detail"]
            assert httpx.get(base + "/api/sessions/somebodyelses", timeout=10).status_code == 503
            twin = httpx.post(base + "/api/sessions", json={"backend": "sim"}, timeout=30)
            assert twin.status_code == 201, twin.text
            assert httpx.delete(base + f"/api/sessions/{twin.json()['id']}",
                                headers={"Authorization": f"Bearer {twin.json()['operator_token']}"}).status_code == 200
    finally:
        if proc.poll() is None:
            proc.kill()
