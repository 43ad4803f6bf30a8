"""Live sessions against a real uvicorn server with real websocket clients."""

from __future__ import annotations

import io
import json
import logging
import math
import socket
import time
from collections.abc import Iterator
from typing import Any
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest
from scipy.io import loadmat
from websockets.sync.client import connect as ws_connect

from backend.clock import JumpClock
from backend.settings import Settings

from ..conftest import running_server
from .streams import Stream, stored_whole

K5 = [40.13189, -63.95054, 19.30092, 2.16577]
K8 = [112.42403, -28.21741, 31.30202, 8.97255, -134.13227]


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def opened(client: httpx.Client, server: str) -> Iterator[dict[str, Any]]:
    r = client.post("/api/sessions", json={"backend": "sim"})
    assert r.status_code == 201, r.text
    s = r.json()
    stream = Stream(server, s["id"], s["operator_token"])
    stream.wait(lambda st: len(st.t) > 50, 10, "first samples")
    s["stream"] = stream
    s["cmd"] = lambda body: client.post(f"/api/sessions/{s['id']}/commands", json=body, headers=auth(s["operator_token"]))
    yield s
    stream.close()
    client.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))


@pytest.fixture
def session(client: httpx.Client, server: str) -> Iterator[dict[str, Any]]:
    """A twin session at the wall's pace (the realtime tests' streams and backpressure are about that pace)."""
    yield from opened(client, server)


@pytest.fixture(scope="module")
def fast(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[httpx.Client, str]]:
    with running_server(tmp_path_factory.mktemp("fast"), twin_speed=4.0) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        yield c, base


@pytest.fixture
def quick(fast: tuple[httpx.Client, str]) -> Iterator[dict[str, Any]]:
    """A twin session at 4 times the wall's pace: a tap's 4 s or a move's 5 s of the twin in about a second of the
    wall's (its samples, and so what the tests read of them, are the same at any speed)."""
    yield from opened(*fast)


@pytest.mark.realtime  # the twin's pacing: 25 messages a second of the wall's
def test_stream_rate(session):
    st = session["stream"]
    n0, t0 = len(st.of("samples")), time.monotonic()
    time.sleep(2.0)
    msgs = st.of("samples")[n0:]
    dt = time.monotonic() - t0
    assert len(msgs) / dt >= 20, f"{len(msgs) / dt:.1f} messages/s"
    assert sum(len(m["t_s"]) for m in msgs) / dt >= 200
    assert st.of("hello")[-1]["role"] == "operator"


def centre(session) -> None:
    """The cart starts 0.1 m from the left stop: a regulator needs room for its taps, so centre it first."""
    st = session["stream"]
    r = session["cmd"]({"type": "centre"})
    assert r.status_code == 200, r.text
    st.wait(lambda s: any(e["kind"] == "centred" for e in s.of("event")), 15, "the cart to be centred")
    assert abs(st.x[-1] - 0.275) < 0.005


def test_regulate_from_the_start_position_is_refused_for_lack_of_room(session):
    r = session["cmd"]({"type": "regulate", "K": K5})
    assert r.status_code == 422
    msg = r.json()["detail"][0]["msg"]
    assert "room" in msg and "'centre'" in msg and r.json()["detail"][0]["loc"] == ["body", "K"]


def test_regulate_table5_and_tap_returns_alpha_to_zero(quick):
    session = quick
    st = session["stream"]
    centre(session)
    r = session["cmd"]({"type": "regulate", "K": K5})
    assert r.status_code == 200, r.text
    assert r.json()["session"]["state"] == "running"
    t_tap = st.t[-1]
    assert session["cmd"]({"type": "tap", "alpha_dot_rad_s": math.pi / 2}).status_code == 200
    st.wait(lambda s: any(abs(a) > math.radians(5) for a in s.since(t_tap)[2]), 10, "the tap to swing the pendulum")
    st.wait(lambda s: s.t[-1] > t_tap + 4.0, 20, "4 s after the tap")
    _, _, alpha, _ = st.since(t_tap + 3.5)
    assert max(abs(a) for a in alpha) < math.radians(0.5)


def test_track_table8_settles_at_half_a_metre(quick):
    session = quick
    st = session["stream"]
    assert session["cmd"]({"type": "track", "K": K8, "target_m": 0.5}).status_code == 200
    t0 = st.t[-1]
    st.wait(lambda s: s.t[-1] > t0 + 5.0, 25, "5 s of tracking")
    _, x, _, _ = st.since(t0 + 4.0)
    assert max(abs(v - 0.5) for v in x) < 0.005


def test_sine_predicted_to_leave_the_window_is_refused_with_its_travel(session):
    r = session["cmd"]({"type": "sine", "amplitude_v": 10, "omega_rad_s": 1})
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "amplitude_v"] and "travel" in d["msg"] and "lower the amplitude" in d["msg"]
    assert session["stream"].v[-1] == 0.0


def test_worn_twin_trips_the_window_before_the_stop_then_409_until_reset(tmp_path):
    """The rig's physics differ from the model its envelope predicts with (B_eq 2 instead of 5.4): the
    prediction lets a 6 V, 3 rad/s sine through, the window and its coasting guard stop the cart in time."""
    with running_server(tmp_path, twin_overrides={"B_eq": 2.0}, twin_speed=4.0) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "sim"}).json()
        st = Stream(base, s["id"], s["operator_token"])
        h = auth(s["operator_token"])
        try:
            assert c.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 6, "omega_rad_s": 3},
                          headers=h).status_code == 200
            st.wait(lambda s: any(e["kind"] == "x_limit" for e in s.of("event")), 30, "the window's trip")
            trip = next(e for e in st.of("event") if e["kind"] == "x_limit")
            st.wait(lambda s: s.t[-1] > trip["t_s"] + 1.5, 15, "1.5 s after the trip")
            t, _x, _, v = st.since(trip["t_s"] + 0.002)
            assert t and all(val == 0.0 for val in v)
            assert max(st.x) < 0.714 - 0.03  # well short of the right end stop
            assert not any(e["kind"] == "end_stop" for e in st.of("event"))
            assert any(m["state"] == "tripped" for m in st.of("state"))
            refused = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 1, "omega_rad_s": 3},
                             headers=h)
            assert refused.status_code == 409 and "reset" in refused.json()["detail"]
            reset = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "reset"}, headers=h)
            assert reset.json()["session"]["state"] == "idle"
        finally:
            st.close()


def test_observer_watches_but_cannot_command(session, client, server):
    obs = Stream(server, session["id"])
    try:
        obs.wait(lambda s: len(s.t) > 20, 5, "observer samples")
        assert obs.of("hello")[0]["role"] == "observer"
        url = f"/api/sessions/{session['id']}/commands"
        assert client.post(url, json={"type": "stop"}).status_code == 401
        assert client.post(url, json={"type": "stop"}, headers=auth("not-the-token")).status_code == 403
        assert client.delete(f"/api/sessions/{session['id']}").status_code == 401
    finally:
        obs.close()


def test_operator_socket_closing_while_driving_holds_the_twin(client, server):
    """On the twin a lost operator holds it (backend.rig.hold; a board stops its motor: test_lab_edges.py): the
    twin's clock stops at once, and the session closes cleanly while it holds."""
    s = client.post("/api/sessions", json={"backend": "sim"}).json()
    op = Stream(server, s["id"], s["operator_token"])
    obs = Stream(server, s["id"])
    try:
        obs.wait(lambda st: len(st.t) > 20, 5, "samples")
        client.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 2, "omega_rad_s": 3},
                    headers=auth(s["operator_token"]))
        obs.wait(lambda st: any(abs(v) > 1 for v in st.v[-50:]), 3, "the motor driven")
        t_close = obs.t[-1]
        op.close()
        obs.wait(lambda st: any(e["kind"] == "held" for e in st.of("event")), 3, "held")
        held = next(e for e in obs.of("event") if e["kind"] == "held")
        assert held["t_s"] - t_close < 1.5 and "connection closed" in held["detail"]  # the close, not the liveness
        time.sleep(0.3)
        assert obs.t[-1] <= held["t_s"] + 1e-9, "no sample after the hold"
        assert client.get(f"/api/sessions/{s['id']}").json()["state"] == "running"
        assert client.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"])).status_code == 200
        assert client.get(f"/api/sessions/{s['id']}").json()["state"] == "closed"
    finally:
        obs.close()
        client.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))


def test_rest_operator_without_heartbeat_is_held_on_the_twin(client, server):
    s = client.post("/api/sessions", json={"backend": "sim"}).json()
    obs = Stream(server, s["id"])
    try:
        client.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 1, "omega_rad_s": 3},
                    headers=auth(s["operator_token"]))
        obs.wait(lambda st: any(e["kind"] == "held" for e in st.of("event")), 10, "held")
        assert "no sign of the operator" in next(e for e in obs.of("event") if e["kind"] == "held")["detail"]
        # a heartbeat by REST brings the operator back: the twin goes on
        client.post(f"/api/sessions/{s['id']}/heartbeat", headers=auth(s["operator_token"]))
        obs.wait(lambda st: any(e["kind"] == "resumed" for e in st.of("event")), 10, "resumed")
    finally:
        obs.close()
        client.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))


def test_design_predicted_to_crash_is_refused(session):
    # Table 8's gains overshoot by ~2.3 %: a 0.59 m target would carry the cart past the window's 0.6 m
    r = session["cmd"]({"type": "track", "K": K8, "target_m": 0.59})
    assert r.status_code == 422
    assert "x limit" in r.json()["detail"][0]["msg"] and r.json()["detail"][0]["loc"] == ["body", "K"]
    outside = session["cmd"]({"type": "track", "K": K8, "target_m": 0.6})
    assert outside.status_code == 422 and outside.json()["detail"][0]["loc"] == ["body", "target_m"]


@pytest.mark.parametrize(("body", "status"), [
    ({"type": "regulate", "K": [1, 2, 3]}, 422), ({"type": "track", "K": K8, "target_m": 0.9}, 422),
    ({"type": "sine", "amplitude_v": 11, "omega_rad_s": 1}, 422), ({"type": "fly"}, 422),
    ({"type": "stop", "extra": 1}, 422),
], ids=["K length", "target beyond X_MAX", "voltage", "unknown", "extra field"])
def test_invalid_commands(session, body, status):
    assert session["cmd"](body).status_code == status


def test_record_download_and_survive_restart(tmp_path):
    with running_server(tmp_path, twin_speed=4.0) as base, httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "sim"}).json()
        op = Stream(base, s["id"], s["operator_token"])
        h = auth(s["operator_token"])
        c.post(f"/api/sessions/{s['id']}/commands", json={"type": "release", "alpha0_deg": 10}, headers=h)
        r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "record", "label": "free swing", "duration_s": 3},
                   headers=h)
        assert r.status_code == 200
        op.wait(lambda st: any(m["state"] == "stopped" for m in st.of("recording")), 8, "the 3 s recording to end")
        op.close()
        rec = c.get("/api/recordings", params={"session_id": s["id"]}).json()[0]
        stored_whole(c, rec["id"])  # the writer commits at least every 0.5 s
        csv = c.get(f"/api/recordings/{rec['id']}", params={"format": "csv"})
        rows = np.loadtxt(io.StringIO(csv.text), delimiter=",", comments="#", skiprows=2)
        assert abs(len(rows) - 3000) <= 2 and np.allclose(np.diff(rows[:, 0]), 1e-3)
        assert np.ptp(rows[:, 2]) > math.radians(15)  # the pendulum swung
        mat = loadmat(io.BytesIO(c.get(f"/api/recordings/{rec['id']}", params={"format": "mat"}).content))
        assert abs(mat["t"].size - 3000) <= 2 and mat["alpha"].shape == mat["t"].shape
        c.delete(f"/api/sessions/{s['id']}", headers=h)
    with running_server(tmp_path) as base, httpx.Client(base_url=base, timeout=30) as c:
        again = c.get("/api/recordings", params={"session_id": s["id"]}).json()  # anonymous practice: by its id
        assert [r["label"] for r in again] == ["free swing"]
        data = c.get(f"/api/recordings/{rec['id']}").json()
        assert abs(len(data["t_s"]) - 3000) <= 2 and data["controller"]["mode"] == "free_swing"


def test_unknown_session_and_recording(client):
    assert client.get("/api/sessions/nope").status_code == 404
    assert client.get("/api/recordings/99999").status_code == 404
    assert client.get("/api/recordings/1", params={"format": "xls"}).status_code == 422
    assert client.post("/api/sessions", json={"backend": "quanser"}).status_code == 422


@pytest.mark.realtime  # a stalled client's backpressure, and the loop's real time beside it
def test_slow_client_loses_old_frames_is_told_and_slows_nobody(session, client, server, caplog):
    """A watcher that stops reading: the server drops its oldest frames, says so, and the loop and others go on."""
    caplog.set_level(logging.WARNING, logger="gantry.hub")
    url = server.replace("http", "ws", 1) + f"/api/sessions/{session['id']}/stream"
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)  # a tiny window: backpressure within seconds
    u = urlparse(server)
    sock.connect((u.hostname, u.port))
    # without permessage-deflate the stream is ~25 kB/s, so the 16 KiB the kernel may hold (TCP_NOTSENT_LOWAT)
    # and uvicorn's 64 KiB write buffer fill in a few seconds; compressed (browsers) it is ~2 kB/s and takes ~40 s
    with ws_connect(url, sock=sock, max_queue=1, compression=None, ping_interval=None, open_timeout=10) as slow:
        st = session["stream"]
        n0, t0, lag0 = len(st.of("samples")), time.monotonic(), client.get(f"/api/sessions/{session['id']}").json()
        # the slow client reads nothing: wait (in the server's own log) for it to be dropped to the slow rate, ~10 s,
        # then 3 s more (past hub.STALLED_BYTES: it gets nothing more until it reads)
        deadline = time.monotonic() + 40
        while not any("slow stream client" in r.getMessage() for r in caplog.records):
            assert time.monotonic() < deadline, "the server never dropped a frame for the stalled client"
            time.sleep(0.1)
        time.sleep(3.0)
        rate = (len(st.of("samples")) - n0) / (time.monotonic() - t0)
        lag1 = client.get(f"/api/sessions/{session['id']}").json()
        assert rate >= 20, f"the reading client got {rate:.1f} messages/s while another stalled"
        assert lag1["lag_s"] - lag0["lag_s"] < 0.02  # the loop kept real time
        deadline, dropped = time.monotonic() + 20, None
        while dropped is None and time.monotonic() < deadline:
            msg = json.loads(slow.recv(timeout=5))
            if msg["type"] == "dropped":
                dropped = msg["frames"], msg["every"]
        assert dropped == (4, 5), f"the slow client was told {dropped} (frames lost, one in how many it gets)"


def test_idle_session_expires_and_closes(tmp_path):
    """No operator and no command for idle_timeout_s: the session closes (motor off, loop stopped, rig free).
    The lab's clock is jumped over the 15 idle minutes; the reaper looks every second of the wall."""
    clock = JumpClock()
    with running_server(tmp_path, clock) as base, httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "sim"}).json()
        c.post(f"/api/sessions/{s['id']}/commands", json={"type": "release", "alpha0_deg": 5},
               headers=auth(s["operator_token"]))
        watcher = Stream(base, s["id"])  # an observer does not keep a session alive
        try:
            watcher.wait(lambda st: len(st.t) > 20, 10, "the first samples")
            clock.jump(Settings().idle_timeout_s - 10)
            time.sleep(1.0)  # a look of the reaper's
            assert c.get(f"/api/sessions/{s['id']}").json()["state"] != "closed"  # 10 s short of idle
            clock.jump(11)
            watcher.wait(lambda st: any(m["state"] == "closed" for m in st.of("state")), 10, "the session to expire")
            assert c.get(f"/api/sessions/{s['id']}").json()["state"] == "closed"
            r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "stop"}, headers=auth(s["operator_token"]))
            assert r.status_code == 409
        finally:
            watcher.close()


def test_an_older_snapshot_of_the_rig_never_undoes_a_newer_one(tmp_path):
    """A command's reply reaches the event loop after the link's reader thread has handled what the rig sent
    after it (a re-centring's 'centred, motor off' state, say): the reply's older describe() must not put the
    session back in 'centre' (a run waiting for the motor to go off would then wait for a state that never
    comes). Every describe() of the rig is numbered; the proxy keeps the newest."""
    import asyncio

    from backend.lab.hub import Hub
    from backend.lab.session import Session

    described = {"seq": 5, "id": "s", "backend": "sim", "state": "idle", "mode": "off", "t_s": 1.0,
                 "sample_rate_hz": 1000.0}

    class Link:  # the rig's answer to the centre command, numbered before the state the rig published next
        async def request(self, msg, timeout_s=2.0):  # type: ignore[no-untyped-def]
            return {"ok": True, "accepted": "centre", "warnings": [], "session": described | {
                "seq": 6, "state": "running", "mode": "centre", "t_s": 1.2}}

    async def scenario() -> Session:
        s = Session("s", "token", Link(), Hub(asyncio.get_running_loop()), None, "me", dict(described))  # type: ignore[arg-type]
        s.on_message({"type": "state", "sid": "s", **described, "seq": 7, "mode": "off", "t_s": 1.5})
        reply = await s.command({"type": "centre"})
        assert reply["accepted"] == "centre"
        return s

    s = asyncio.run(scenario())
    assert s.describe()["mode"] == "off" and s.describe()["seq"] == 7
    s.on_message({"type": "rows", "sid": "s", "rows": np.array([[1.6, 0.0, 0.0, 0.0]]).tobytes(), "lag_s": 0.0})
    assert s.t_samples_s == 1.6 and s.describe()["t_s"] == 1.6  # the clock a run reads comes from samples only
