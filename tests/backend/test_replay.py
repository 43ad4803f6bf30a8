"""The replay rig: a stored recording played at 1 kHz, watched like a rig, refusing to drive anything."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from numpy.testing import assert_allclose

from backend.clock import VirtualClock
from backend.rig.replay import CHUNK_ROWS, RecordingError, Replay, load
from gantry_core.twin import RigConfig
from tests.backend.lab_procs import Proc, replica, until
from tests.backend.streams import Stream


def recording(where: Path, n: int = 500) -> tuple[Path, np.ndarray]:
    """A recording as the recordings API's CSV gives it (its header and column line), 0.5 s at 1 kHz."""
    t = np.arange(n) / 1000.0
    rows = np.column_stack([t, 0.1 * np.sin(7 * t), 0.2 * np.cos(5 * t), np.linspace(-1, 1, n)])
    p = where / "run.csv"
    with p.open("w") as f:
        f.write("# gantry-lab recording r1 'step', sim, 1000 Hz, controller {}\nt_s,x_m,alpha_rad,v\n")
        np.savetxt(f, rows, delimiter=",", fmt="%.9g")
    return p, rows


def test_a_replay_plays_the_recordings_rows_at_1_khz_and_loops_on_a_virtual_clock(tmp_path: Path) -> None:
    path, rows = recording(tmp_path)
    got, label, rate = load(str(path))
    assert (label, rate) == ("run", 1000.0)
    assert_allclose(got, rows, rtol=0, atol=1e-9)

    async def main() -> tuple[list[dict[str, Any]], list[float], dict[str, Any], dict[str, Any], dict[str, Any]]:
        clock = VirtualClock(autojump=True)
        out: list[dict[str, Any]] = []
        when: list[float] = []

        def said(msg: dict[str, Any]) -> None:
            out.append(msg)
            when.append(clock.now())

        rp = Replay(got, label, rate, said, clock)
        rp.handle({"op": "open", "sid": "s1", "re": 1})
        await clock.sleep(1.2505)  # 2.5 passes of the 0.5 s recording
        rp.handle({"op": "command", "sid": "s1", "cmd": {"type": "regulate"}, "re": 2})
        rp.handle({"op": "command", "sid": "s1", "cmd": {"type": "stop"}, "re": 3})
        rp.handle({"op": "close", "sid": "s1", "re": 4})
        replies = {m["re"]: m for m in out if "re" in m}
        return out, when, replies[1], replies[2], replies[3]

    t0 = time.monotonic()
    out, when, opened, refused, stopped = asyncio.run(main())
    assert time.monotonic() - t0 < 1.0  # 1.25 s of playing, in no wall time
    assert opened["ok"] and opened["session"]["backend"] == "replay" and opened["session"]["sample_rate_hz"] == 1000.0
    # the page draws the rig's limits as the agent's rig is configured, and no law
    rig = RigConfig()
    assert opened["session"]["controller"] == {"type": "off"} and opened["session"]["mode"] == "off"
    assert opened["session"]["window_m"] == list(rig.window_m) and opened["session"]["v_max"] == rig.v_max
    chunks = [m for m in out if m.get("type") == "rows"]
    played = np.concatenate([np.frombuffer(m["rows"], dtype=np.float64).reshape(-1, 4) for m in chunks])
    # chunks of 40 (a pass ends with one of 20): by 1.25 s the one that ends at 1.24 s is the last due
    assert len(played) == 1240 and all(len(np.frombuffer(m["rows"]).reshape(-1, 4)) <= CHUNK_ROWS for m in chunks)
    for lap in range(3):  # the recording's rows exactly, again and again, the session's time running on
        part = played[500 * lap: 500 * (lap + 1)]
        assert_allclose(part[:, 1:], rows[: len(part), 1:], rtol=0, atol=1e-9)
        assert_allclose(part[:, 0], rows[: len(part), 0] + 0.5 * lap, rtol=0, atol=1e-9)
    # each chunk when its last row is due (1 kHz), not before
    due = [float(np.frombuffer(m["rows"]).reshape(-1, 4)[-1, 0]) + 0.001 for m in chunks]
    assert_allclose([w for w, m in zip(when, out, strict=True) if m.get("type") == "rows"], due, rtol=0, atol=1e-9)
    assert refused == {"re": 2, "ok": False, "status": 409, "field": "",
                       "msg": "this rig plays a recording ('run'): it cannot drive the motor or close a loop; watch it, "
                              "or open a session on a twin or a board to drive one"}
    assert stopped["ok"] and stopped["accepted"] == "stop"
    assert out[-1]["re"] == 4 and out[-1]["session"]["state"] == "closed"


def test_a_stored_recording_is_played_by_its_id(tmp_path: Path) -> None:
    from backend.store.recordings import Storage

    _, rows = recording(tmp_path)
    store = Storage(tmp_path / "gantry.sqlite3")
    store.start_recording("s1", {"id": "r7", "label": "step", "backend": "sim", "sample_rate_hz": 1000.0,
                                 "t_start_s": 10.0, "controller": {}})
    store.put_samples("s1", rows + np.array([10.0, 0, 0, 0]))
    store.stop_recording("r7", 10.5)
    assert store.settle()
    store.close()
    got, label, rate = load("r7", tmp_path / "gantry.sqlite3")
    assert (label, rate) == ("step", 1000.0)
    assert_allclose(got, rows, rtol=0, atol=1e-9)  # its time from its start
    with pytest.raises(RecordingError, match="no recording 'r8'"):
        load("r8", tmp_path / "gantry.sqlite3")


def test_a_recording_that_is_not_one_is_refused_by_name(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m\n0,1\n0.001,2\n")
    with pytest.raises(RecordingError, match="two or more rows of t_s, x_m, alpha_rad, v"):
        load(str(bad))
    for rows, why in (("0,0,0,0\n0,0,0,0\n0,0,0,0\n", "the median spacing is 0 ms"),  # no time passes
                      ("0,0,0,0\n5,0,0,0\n10,0,0,0\n", "the median spacing is 5000 ms"),
                      ("0,0,0,0\n0.001,nan,0,0\n0.002,0,0,0\n", "must be finite")):
        bad.write_text("t_s,x_m,alpha_rad,v\n" + rows)
        with pytest.raises(RecordingError, match=why):
            load(str(bad))
    with pytest.raises(RecordingError, match="no such file"):
        load(str(tmp_path / "nothing.csv"))
    with pytest.raises(RecordingError, match="no such file"):
        load("r123", tmp_path / "gantry.sqlite3")  # no data directory there


def test_a_replay_rig_through_the_broker_streams_its_recording_and_refuses_to_drive_with_409(broker, tmp_path):
    path, rows = recording(tmp_path)
    procs: list[Proc] = []
    try:
        agent = Proc(["rig", "--id", "re1", "--backend", "replay", "--recording", str(path), "--broker", broker],
                     tmp_path / "re1.log")
        procs.append(agent)
        p, base = replica(broker, tmp_path, "A")
        procs.append(p)
        listed = until(lambda: next((r for r in httpx.get(base + "/api/rigs").json()
                                     if r["id"] == "re1" and r["state"] == "free"), None), 30)
        assert listed["kind"] == "replay"
        made = httpx.post(base + "/api/sessions", json={"rig": "re1"}, timeout=30)
        assert made.status_code == 201, made.text
        sid, token = made.json()["id"], made.json()["operator_token"]
        s = Stream(base, sid)
        try:
            until(lambda: len(s.t) >= 150, 10)  # more than one pass (125 frames' worth at 250 Hz)
            with s._lock:
                t, x, a, v = (np.array(z) for z in (s.t, s.x, s.alpha, s.v))
            # what the client received is the recording's rows at the stream's 250 Hz (one in four), in order
            i = np.rint(1000 * t).astype(int) % 500
            assert_allclose(np.diff(t), 0.004, rtol=0, atol=1e-9)
            assert_allclose(np.column_stack([x, a, v]), rows[i, 1:], rtol=0, atol=1e-9)
            hdr = {"Authorization": f"Bearer {token}"}
            drive = ({"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 5.0}, {"type": "regulate", "K": [1.0, 2.0, 3.0, 4.0]})
            for cmd in drive:
                r = httpx.post(base + f"/api/sessions/{sid}/commands", json=cmd, headers=hdr, timeout=10)
                assert r.status_code == 409, r.text
                assert "plays a recording ('run')" in r.json()["detail"] and "drive the motor" in r.json()["detail"]
            r = httpx.post(base + f"/api/sessions/{sid}/commands", json={"type": "stop"}, headers=hdr, timeout=10)
            assert r.status_code == 200 and r.json()["accepted"] == "stop"
        finally:
            s.close()
        assert httpx.delete(base + f"/api/sessions/{sid}", headers=hdr).json()["state"] == "closed"
    finally:
        for proc in procs:
            proc.stop()
