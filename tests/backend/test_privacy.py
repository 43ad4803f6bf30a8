"""Private data (issue #31, part 5) on a real server: a signed-in student's runs and recordings are theirs and the
instructor's; anonymous twin practice stays open to whoever holds its ids; session lists give the public only
what an observer needs."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from backend.web.routers.sessions import OBSERVED

from ..conftest import INSTRUCTOR, running_server, warm


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A server at 10x twin speed; Ada's session (signed in) and an anonymous one, each with a finished
    centring run and a recording."""
    with running_server(tmp_path_factory.mktemp("data"), twin_speed=10.0) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        warm(base)
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        people = {}
        for name in ("Ada", "Bob"):
            people[name] = bearer(c.post("/api/auth/join", json={"code": code, "name": name}).json()["token"])
            c.cookies.clear()  # a script's student: the bearer, not the page's cookie
        out: dict[str, Any] = {"c": c, **people}
        for who, h in (("ada", people["Ada"]), ("anon", {})):
            s = c.post("/api/sessions", json={"backend": "sim"}, headers=h).json()
            op = bearer(s["operator_token"])
            run = c.post(f"/api/sessions/{s['id']}/runs", json={"plan": "centre", "unattended": True}, headers=op)
            assert run.status_code == 202, run.text
            deadline = time.monotonic() + 60
            while (got := c.get(f"/api/runs/{run.json()['id']}", headers=INSTRUCTOR).json())["state"] in (
                    "queued", "running"):
                assert time.monotonic() < deadline, got
                time.sleep(0.1)
            assert got["state"] == "done", got
            out[who] = {"session": s["id"], "op": op, "run": got["id"], "recording": got["recording_id"]}
        yield out


def test_anonymous_lists_hold_nothing_of_a_signed_in_students(lab):
    c, ada = lab["c"], lab["ada"]
    recs, runs = c.get("/api/recordings"), c.get("/api/runs")
    assert recs.status_code == 200 and runs.status_code == 200
    assert ada["session"] not in {r["session_id"] for r in recs.json() + runs.json()}
    assert recs.json() == [] and runs.json() == []  # without a session, one's own: anyone has none
    for url in ("/api/recordings", "/api/runs"):
        r = c.get(url, params={"session_id": ada["session"]})
        assert r.status_code == 401 and "sign in" in r.json()["detail"], r.text
        assert c.get(url, params={"session_id": ada["session"]}, headers=lab["Bob"]).status_code == 403


def test_a_students_recording_is_theirs_and_the_instructors(lab):
    c, ada = lab["c"], lab["ada"]
    url = f"/api/recordings/{ada['recording']}"
    anyone = c.get(url, params={"format": "csv"})
    assert anyone.status_code == 401 and anyone.headers["www-authenticate"] == "Bearer"
    assert c.get(url, params={"format": "csv"}, headers=lab["Bob"]).status_code == 403
    for h in (lab["Ada"], INSTRUCTOR, ada["op"]):  # she, the instructor, her session's operator token
        r = c.get(url, params={"format": "csv"}, headers=h)
        assert r.status_code == 200 and r.text.startswith("#"), r.text[:200]
    assert c.get(f"/api/runs/{ada['run']}").status_code == 401
    assert c.get(f"/api/runs/{ada['run']}", headers=lab["Bob"]).status_code == 403
    assert c.get(f"/api/runs/{ada['run']}", headers=lab["Ada"]).json()["id"] == ada["run"]
    mine = c.get("/api/recordings", headers=lab["Ada"]).json()
    assert {r["session_id"] for r in mine} == {ada["session"]}  # her own, not the anonymous one
    assert {r["session_id"] for r in c.get("/api/runs", headers=INSTRUCTOR).json()} == {
        ada["session"], lab["anon"]["session"]}


def test_anonymous_practice_stays_open_by_its_ids(lab):
    c, anon = lab["c"], lab["anon"]
    assert c.get(f"/api/recordings/{anon['recording']}", params={"format": "csv"}).status_code == 200
    assert c.get(f"/api/runs/{anon['run']}").status_code == 200
    listed = c.get("/api/recordings", params={"session_id": anon["session"]}).json()
    assert [r["id"] for r in listed] == [anon["recording"]]
    assert [r["id"] for r in c.get("/api/recordings", headers=anon["op"]).json()] == [anon["recording"]]


def test_session_lists_give_the_public_only_what_an_observer_needs(lab):
    c, ada = lab["c"], lab["ada"]
    public = c.get("/api/sessions").json()
    assert {s["id"] for s in public} >= {ada["session"], lab["anon"]["session"]}
    assert all(set(s) <= set(OBSERVED) for s in public), public
    assert all("controller" not in s and "recording" not in s for s in public)
    full = {s["id"]: s for s in c.get("/api/sessions", headers=INSTRUCTOR).json()}
    assert "controller" in full[ada["session"]] and "window_m" in full[ada["session"]]
    hers = {s["id"]: s for s in c.get("/api/sessions", headers=lab["Ada"]).json()}
    assert "controller" in hers[ada["session"]] and "controller" not in hers[lab["anon"]["session"]]
