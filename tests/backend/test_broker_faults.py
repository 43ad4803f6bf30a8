"""The broker's own faults, on real processes: a Redis frozen (SIGSTOP), cut off from the replicas, restarted
empty; a client that stops waiting; a burst of reads beside a beating operator.

Replicas A and B reach Redis through a relay that can be cut like a network
(``lab_procs.Cut``); the agent r1 reaches it directly, as a rig on the lab's
other side would.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.backend.lab_procs import Cut, agent, replica, start_redis, until
from tests.backend.streams import Stream
from tests.conftest import cli_env

pytestmark = [pytest.mark.slow, pytest.mark.realtime]  # TTLs, a freeze and a cut measured in wall seconds


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    where = tmp_path_factory.mktemp("faults")
    proc, url = start_redis(where)
    relay = Cut(url)
    r1 = agent(url, where, "r1")
    (a, base_a), (b, base_b) = replica(relay.url, where, "A"), replica(relay.url, where, "B")
    state: dict[str, object] = {"A": base_a, "B": base_b, "where": where, "url": url, "redis": proc, "relay": relay,
                                "r1": r1, "procs": [a, b]}
    yield state
    for p in (a, b, r1):
        p.stop()
    relay.close()
    redis_proc = state["redis"]
    assert isinstance(redis_proc, __import__("subprocess").Popen)
    redis_proc.send_signal(signal.SIGCONT)
    redis_proc.kill()
    redis_proc.wait(10)


def rig(base: str, rig_id: str) -> dict[str, object] | None:
    return next((r for r in httpx.get(base + "/api/rigs", timeout=5).json() if r["id"] == rig_id), None)


def open_on(base: str, rig_id: str) -> tuple[str, str]:
    r = httpx.post(base + "/api/sessions", json={"rig": rig_id}, timeout=15)
    assert r.status_code == 201, r.text
    return r.json()["id"], r.json()["operator_token"]


def command(base: str, sid: str, token: str, cmd: dict[str, object]) -> httpx.Response:
    return httpx.post(base + f"/api/sessions/{sid}/commands", json=cmd, headers={"Authorization": f"Bearer {token}"},
                      timeout=10)


def close(base: str, sid: str, token: str) -> None:
    httpx.delete(base + f"/api/sessions/{sid}", headers={"Authorization": f"Bearer {token}"}, timeout=15)


SINE = {"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 5.0}
BURST = """
import concurrent.futures, sys, time, httpx
a, b = sys.argv[1:]
with concurrent.futures.ThreadPoolExecutor(10) as pool:
    for _ in range(3):
        for r in pool.map(lambda base: httpx.get(base + "/api/rigs", timeout=10), [a, b] * 5):
            print(r.status_code)
        time.sleep(0.5)
"""


def test_a_burst_of_reads_never_trips_a_beating_operator_of_a_broker_rig(lab):
    """Heartbeats and STOP go ahead of every request at each hop (the replica's sender, Redis's urgent list, the
    agent, the pipe): 3 bursts of 10 x GET /api/rigs beside a driven motor trip nothing."""
    a, b = str(lab["A"]), str(lab["B"])
    sid, token = open_on(a, "r1")
    op = Stream(a, sid, token)
    try:
        until(lambda: len(op.t) > 50, 10)
        assert command(a, sid, token, SINE).status_code == 200
        until(lambda: any(abs(v) > 0.5 for v in op.v[-100:]), 5)
        time.sleep(1.0)
        assert [m["kind"] for m in op.of("event")] == []  # beating well before the bursts
        # the reads from a process of their own (as from another machine: not sharing the operator's GIL)
        burst = subprocess.run([sys.executable, "-c", BURST, a, b], capture_output=True, text=True, timeout=60,
                               env=cli_env())
        assert burst.stdout.split() == ["200"] * 30, burst.stdout + burst.stderr
        time.sleep(0.6)  # past the operator's 0.5 s liveness window
        events = [m["kind"] for m in op.of("event")]
        assert "operator_lost" not in events, events
        assert httpx.get(a + f"/api/sessions/{sid}", timeout=5).json()["state"] == "running"
        stop = command(a, sid, token, {"type": "stop"})
        assert stop.status_code == 200 and stop.json()["accepted"]
    finally:
        op.close()
        close(a, sid, token)


def test_with_redis_frozen_the_broker_fails_fast_and_everything_else_answers_at_once(lab):
    """Redis stopped (SIGSTOP) for 5 s: a call that needs it is a 503 within 0.5 s; health and a twin session's
    commands stay under 200 ms at the 99th percentile all along."""
    a = str(lab["A"])
    proc = lab["redis"]
    twin = httpx.post(a + "/api/sessions", json={"backend": "sim"}, timeout=30).json()
    sid, token = twin["id"], twin["operator_token"]
    op = Stream(a, sid, token)
    health: list[float] = []
    commands: list[float] = []
    stop = threading.Event()

    statuses: set[int] = set()

    def sample(out: list[float], call) -> None:  # type: ignore[no-untyped-def]
        with httpx.Client(timeout=10) as c:
            while not stop.is_set():
                t0 = time.monotonic()
                r = call(c)
                out.append(time.monotonic() - t0)
                statuses.add(r.status_code)
                time.sleep(0.02)

    threads = [threading.Thread(target=sample, args=(health, lambda c: c.get(a + "/api/health"))),
               threading.Thread(target=sample, args=(commands, lambda c: c.post(
                   a + f"/api/sessions/{sid}/commands", json={"type": "stop"},
                   headers={"Authorization": f"Bearer {token}"})))]
    try:
        until(lambda: len(op.t) > 50, 10)
        for t in threads:
            t.start()
        time.sleep(0.5)
        proc.send_signal(signal.SIGSTOP)  # type: ignore[attr-defined]
        frozen = time.monotonic()
        try:
            n_health, n_commands = len(health), len(commands)
            broker_calls = []
            while time.monotonic() - frozen < 5.0:
                t0 = time.monotonic()
                r = httpx.post(a + "/api/sessions", json={"rig": "r1"}, timeout=10)
                broker_calls.append((r.status_code, time.monotonic() - t0, r.headers.get("retry-after")))
                time.sleep(0.25)
            during_health, during_commands = health[n_health:], commands[n_commands:]
        finally:
            proc.send_signal(signal.SIGCONT)  # type: ignore[attr-defined]
        stop.set()
        for t in threads:
            t.join(10)
        print(f"frozen 5 s: broker calls {[round(t, 3) for _, t, _ in broker_calls]} s; health p99 "
              f"{np.percentile(during_health, 99):.3f} s of {len(during_health)}, twin commands p99 "
              f"{np.percentile(during_commands, 99):.3f} s of {len(during_commands)}")
        assert statuses == {200}
        assert len(broker_calls) >= 8
        assert all(status == 503 and took < 0.5 and retry == "1" for status, took, retry in broker_calls), broker_calls
        assert len(during_health) >= 20 and len(during_commands) >= 20
        p99_health, p99_commands = np.percentile(during_health, 99), np.percentile(during_commands, 99)
        assert p99_health < 0.2, sorted(during_health)[-5:]
        assert p99_commands < 0.2, sorted(during_commands)[-5:]
        # Redis back: the broker answers again (the rig seen alive again, not lost)
        until(lambda: (rig(a, "r1") or {}).get("state") == "free", 5, step_s=0.1)
        assert httpx.get(a + "/api/health", timeout=5).json()["broker"] == "ok"
    finally:
        stop.set()
        op.close()
        close(a, sid, token)


def test_a_session_whose_client_stopped_waiting_does_not_keep_the_rig(lab):
    """The rig slow to answer (its agent paused 0.8 s), the client gives up after 0.3 s: when the rig answers, the
    session is closed again and the rig is free for the next one."""
    a, r1 = str(lab["A"]), lab["r1"]
    r1.p.send_signal(signal.SIGSTOP)  # type: ignore[attr-defined]
    try:
        with pytest.raises(httpx.TimeoutException):
            httpx.post(a + "/api/sessions", json={"rig": "r1"}, timeout=0.3)
        time.sleep(0.5)
    finally:
        r1.p.send_signal(signal.SIGCONT)  # type: ignore[attr-defined]
    until(lambda: (rig(a, "r1") or {}).get("state") == "free", 8, step_s=0.1)
    time.sleep(1.0)
    assert (rig(a, "r1") or {}).get("state") == "free"
    sid, token = open_on(a, "r1")
    close(a, sid, token)


def test_after_a_cut_between_the_replicas_and_redis_no_replica_keeps_a_ghost_session(lab):
    """The replicas cut off from Redis for 6 s (the agent is not): the agent closes the session whose web server
    it no longer hears. Healed, both replicas show it closed and say why, STOP says why, and the rig is free."""
    a, b, relay = str(lab["A"]), str(lab["B"]), lab["relay"]
    sid, token = open_on(a, "r1")
    op, seen_b = Stream(a, sid, token), Stream(b, sid)
    try:
        until(lambda: len(seen_b.t) > 50, 10)
        relay.cut()  # type: ignore[attr-defined]
        time.sleep(6.0)
        relay.heal()  # type: ignore[attr-defined]
        healed = time.monotonic()
        for base in (a, b):
            until(lambda base=base: httpx.get(base + f"/api/sessions/{sid}", timeout=5).json()["state"] == "closed",
                  5, step_s=0.1)
        took_s = time.monotonic() - healed
        assert took_s < 5.0
        for base in (a, b):
            s = httpx.get(base + f"/api/sessions/{sid}", timeout=5).json()
            assert any(e["kind"] == "session_lost" and "is gone" in e["detail"] for e in s["events"]), s["events"]
        stop = command(b, sid, token, {"type": "stop"})
        assert stop.status_code == 409 and "closed" in stop.json()["detail"], stop.text
        until(lambda: (rig(a, "r1") or {}).get("state") == "free" and (rig(b, "r1") or {}).get("state") == "free",
              5, step_s=0.1)
        sid2, token2 = open_on(b, "r1")
        close(b, sid2, token2)
    finally:
        relay.heal()  # type: ignore[attr-defined]
        op.close()
        seen_b.close()


def test_redis_restarted_empty_lists_every_rig_again_and_a_session_goes_on(lab):
    """A Redis that lost everything: within 5 s the agent's rig is listed again, the open session's hold and record
    are written again by its replica, and the session is not closed."""
    a, b = str(lab["A"]), str(lab["B"])
    until(lambda: all((rig(x, "r1") or {}).get("state") == "free" for x in (a, b)), 10, step_s=0.1)
    sid, token = open_on(a, "r1")
    op = Stream(a, sid, token)
    try:
        until(lambda: len(op.t) > 50, 10)
        proc = lab["redis"]
        proc.kill()  # type: ignore[attr-defined]
        proc.wait(10)  # type: ignore[attr-defined]
        port = int(str(lab["url"]).rsplit(":", 1)[1].split("/")[0])
        lab["redis"], _ = start_redis(Path(str(lab["where"])), port=port)
        restarted = time.monotonic()
        until(lambda: all((rig(x, "r1") or {}).get("state") == "in_use" for x in (a, b)), 5.0, step_s=0.1)
        assert time.monotonic() - restarted < 5.0
        time.sleep(2.0)  # past the agent's grace for a missing hold: the session was not closed
        s = httpx.get(a + f"/api/sessions/{sid}", timeout=5).json()
        assert s["state"] != "closed", s["events"]
        t = op.t[-1]
        until(lambda: op.t[-1] > t + 0.5, 5)  # its samples still come
        assert (rig(b, "r1") or {}).get("session_id") == sid
    finally:
        op.close()
        close(a, sid, token)
