"""Keys and codes (issue #31, part 6 and the small findings): key checks limited per source, joining limited per
source and longer class codes, Origin by scheme, host and port, the page's headers, NUL inside lists, and the
queue's leave while being called."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import httpx
import pytest
import redis

from backend.lab.people import CODE_ALPHABET, People
from backend.lab.queue.agent import RigQueue
from backend.lab.queue.rules import AgentTicket

from ..conftest import INSTRUCTOR, running_server, warm
from .lab_procs import start_redis


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    with running_server(tmp_path_factory.mktemp("data")) as url:
        yield url


FLOOD = """
import asyncio, sys, httpx
base, source, n, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
sent = [0] * n
async def one(i):
    port = base.rsplit(":", 1)[1]
    async with httpx.AsyncClient(transport=httpx.AsyncHTTPTransport(local_address=source), timeout=30,
                                 headers={"Host": "127.0.0.1:" + port}) as c:
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while loop.time() < end:
            await c.get(base + "/api/classes", headers={"Authorization": f"Bearer wrong-{i}-{sent[i]}-guess-guess"})
            sent[i] += 1
async def main():
    await asyncio.gather(*(one(i) for i in range(n)))
asyncio.run(main())
print(sum(sent))
"""


def flood(base: str, seconds: float, source: str = "127.0.0.2", n: int = 24) -> subprocess.Popen[str]:
    """n connections from another loopback address (and another process), each sending wrong keys as fast as it
    is answered, for ``seconds``; its output is how many it sent."""
    return subprocess.Popen([sys.executable, "-c", FLOOD, base, source, str(n), str(seconds)], stdout=subprocess.PIPE,
                            text=True)


@pytest.mark.realtime  # a promise about the wall clock (1 s) under a real flood
def test_a_flood_of_wrong_keys_from_elsewhere_never_delays_the_right_key(tmp_path):
    """24 connections flood wrong keys from 127.0.0.2 for 6 s; the instructor's first request (its key not yet
    checked: a 50 ms scrypt) from 127.0.0.1 after 3 s of it answers 200 within 1 s. Once, the global bucket of
    10 checks a second refused it (401) or it waited 11.9 s behind the flood."""
    with running_server(tmp_path) as base:
        warm(base)  # its rig and design processes started (a server still importing them answers in seconds)
        proc = flood(base, 6.0)
        try:
            time.sleep(3.0)
            t0 = time.monotonic()
            r = httpx.get(base + "/api/classes", headers=INSTRUCTOR, timeout=30)
            took = time.monotonic() - t0
            health = [httpx.get(base + "/api/health", timeout=30).elapsed.total_seconds() for _ in range(5)]
        finally:
            sent = int(proc.communicate(timeout=60)[0].strip() or 0)
        assert sent > 300, sent  # the flood was on: hundreds of wrong keys (each answered 401)
        assert r.status_code == 200, r.text
        assert took < 1.0, (took, health)


def test_key_checks_are_limited_per_source(tmp_path, monkeypatch):
    """Behind the route: a source's guesses past its burst are refused unchecked; another source is checked at once,
    and a flooding source's unknown bearers are refused without the database (People.screen)."""
    import hashlib

    from backend.lab.limits import SOURCE

    people = People(tmp_path / "p.sqlite3", "the-owners-own-key-123")
    checked: list[str] = []
    real = hashlib.scrypt
    monkeypatch.setattr(hashlib, "scrypt", lambda *a, **k: checked.append(SOURCE.get()) or real(*a, **k))
    SOURCE.set("10.0.0.66")
    assert not any(people.is_instructor(f"guess-{i:03d}-guess-guess") for i in range(50))
    assert 3 <= checked.count("10.0.0.66") <= 3 + 1  # its burst (and at most a second's refill)
    assert people.screen("Bearer another-guess-guess") == (True, None)  # refused on the spot
    SOURCE.set("10.0.0.7")
    assert people.screen("Bearer the-owners-own-key-123") == (False, None)  # a fresh source: checked
    assert people.is_instructor("the-owners-own-key-123") and checked[-1] == "10.0.0.7"
    assert people.screen("Bearer the-owners-own-key-123")[0]  # known from now on, from anywhere


def test_class_codes_are_longer_and_joining_is_limited_per_source(base):
    code = httpx.post(base + "/api/classes", headers=INSTRUCTOR).json()["code"]
    plain = code.replace("-", "")
    assert len(plain) == 12 and set(plain) <= set(CODE_ALPHABET) and code.count("-") == 2  # 60 bits: ABCD-EFGH-JKLM
    ok = httpx.post(base + "/api/auth/join", json={"code": plain.lower(), "name": "Ada"})  # typed without dashes
    assert ok.status_code == 200, ok.text
    port = int(base.rsplit(":", 1)[1])
    with httpx.Client(transport=httpx.HTTPTransport(local_address="127.0.0.3"), timeout=30,
                      headers={"Host": f"127.0.0.1:{port}"}) as guesser:
        answers = [guesser.post(base + "/api/auth/join", json={"code": f"GUESS{i:04d}", "name": "Eve"}).status_code
                   for i in range(15)]
        assert answers[:10] == [404] * 10 and answers[10:] == [429] * 5, answers
        limited = guesser.post(base + "/api/auth/join", json={"code": code, "name": "Eve"})  # right, but limited
        assert limited.status_code == 429 and int(limited.headers["retry-after"]) >= 1
    again = httpx.post(base + "/api/auth/join", json={"code": code, "name": "Bob"})  # another source: unaffected
    assert again.status_code == 200, again.text


@pytest.mark.parametrize(("origin", "allowed"), [("{base}", True), ("https://127.0.0.1:{port}", False),
                                                  ("http://127.0.0.1:1", False), ("http://localhost:{port}", False),
                                                  ("http://127.0.0.1:{port}/", True)],
                         ids=["same", "https", "other port", "other host", "trailing slash"])
def test_origin_checks_compare_scheme_host_and_port(base, origin, allowed):
    port = base.rsplit(":", 1)[1]
    o = origin.format(base=base, port=port)
    r = httpx.post(base + "/api/auth/leave", headers={"Origin": o})
    assert (r.status_code == 200) is allowed and (r.status_code == 403) is not allowed, (o, r.status_code, r.text)


def test_every_answer_says_no_framing_and_its_content_policy(base):
    for path in ("/", "/api/health", "/docs"):
        r = httpx.get(base + path)
        assert r.status_code == 200 and r.headers["x-frame-options"] == "DENY", path
        csp = r.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in csp and "object-src 'none'" in csp, csp
        assert ("'unsafe-inline'" in csp.split("script-src", 1)[1].split(";")[0]) is (path == "/docs"), csp


def test_a_nul_inside_a_list_is_a_422_naming_the_field(base):
    r = httpx.post(base + "/api/calibrate", json={"run_ids": ["a\u0000b"]}, headers=INSTRUCTOR)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "run_ids"], r.text
    r = httpx.post(base + "/api/calibrate", json={"run_ids": ["a\u0000b"]})
    assert r.status_code in (401, 403, 422), r.text


def test_leaving_while_being_called_ends_the_turn_it_was_given(tmp_path: Path):
    """The clerk has taken the ticket off the queue and is opening its session (slow) when the student leaves:
    the leave waits for the call and ends the turn it gives. Once the leave answered 'waiting, position 0,
    wait -1200 s' and the rig was granted anyway."""
    proc, url = start_redis(tmp_path)
    try:
        asyncio.run(_leave_while_called(redis.Redis.from_url(url)))
    finally:
        proc.terminate()
        proc.wait(10)


async def _leave_while_called(r: redis.Redis) -> None:
    from backend.lab.people import Principal

    session = SimpleNamespace(id="s1", mirror=False, state=None)
    broker = SimpleNamespace(r=r, replica_id="A", turns={}, rig=lambda rid: None)
    lab = SimpleNamespace(broker=broker, settings=SimpleNamespace(slot_s=1200.0, turn_timeout_s=60.0, turn_grace_s=60.0),
                          sessions={"s1": session})
    q = RigQueue(lab, "q1")  # type: ignore[arg-type]
    ended: list[tuple[str, str]] = []

    async def end(t, s, state, reason):  # type: ignore[no-untyped-def]  # the hand-over itself is test_broker_queue's
        ended.append((t.id, state))
        q._save(t, state, reason)

    q._end = end  # type: ignore[method-assign]
    t = AgentTicket("t1", Principal("student", "ada", "Ada"), created_wall_s=time.time())
    q._save(t, "waiting")
    r.rpush(q._q, t.id)
    r.lrem(q._q, 1, t.id)  # the clerk's call has begun (_grant): off the queue, the turn claimed
    r.set(q._turn, t.id)

    async def granted_later() -> None:
        await asyncio.sleep(0.5)  # the session opening
        t.session_id, t.token, t.called_wall_s = "s1", "tok", time.time()
        q._save(t, "granted", "")

    call = asyncio.create_task(granted_later())
    await asyncio.wait_for(q.leave(AgentTicket("t1", t.owner, created_wall_s=t.created_wall_s)), 10)
    await call
    final = q.ticket("t1")
    assert final is not None and final.state == "done" and ended == [("t1", "done")], (final, ended)
