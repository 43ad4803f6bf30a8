"""Runs on a real server: exact windows, measurements beside the twin's prediction, sweeps, aborts."""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
import pytest

from backend.clock import JumpClock
from gantry_core import LinearModel, frequency_response, pendulum_frequency
from gantry_core.twin import RigConfig

from ..conftest import INSTRUCTOR, running_server
from .streams import Stream

K5 = [40.13189, -63.95054, 19.30092, 2.16577]
K8 = [112.42403, -28.21741, 31.30202, 8.97255, -134.13227]
W_N = 4.8065
COUNT_RAD = RigConfig().K_EP  # one count of the pendulum's encoder


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@contextmanager
def cpu_hogs(n: int = 2) -> Iterator[None]:
    """n processes spinning for as long as the block lasts: both cores busy."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


class Op:
    """A session with its operator connected (the stream's heartbeats), as the page is."""

    def __init__(self, client: httpx.Client, base: str, unattended: bool = False) -> None:
        # a perfect twin (a student's is imperfect by default): these tests compare measured with predicted
        r = client.post("/api/sessions", json={"backend": "sim", "imperfect": False})
        assert r.status_code == 201, r.text
        self.c, self.id, self.token = client, r.json()["id"], r.json()["operator_token"]
        self.unattended = unattended
        self.stream = Stream(base, self.id, self.token)
        self.stream.wait(lambda st: len(st.t) > 20, 10, "first samples")

    def run(self, plan: dict, expect: int = 202, unattended: bool = False) -> httpx.Response:
        # unattended (the twin only): the server keeps the session alive, as well as this client's heartbeats. On
        # the fast twin, this client shares its process and GIL with a server moving 8x the rig's data, and its
        # heartbeat thread was once starved past the 0.5 s liveness limit (the rig then stopped, as it must).
        body = plan | ({"unattended": True} if unattended or self.unattended else {})
        r = self.c.post(f"/api/sessions/{self.id}/runs", json=body, headers=auth(self.token))
        assert r.status_code == expect, r.text
        return r

    def finish(self, rid: str, timeout_s: float = 180.0) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            run = self.c.get(f"/api/runs/{rid}").json()
            if run["state"] in ("done", "failed", "interrupted"):
                return run
            time.sleep(0.2)
        desc = self.c.get(f"/api/sessions/{self.id}").json()
        raise AssertionError(f"run {rid} still {run['state']} after {timeout_s} s at {run['progress']:.0%}, "
                             f"{run.get('step')}; the session: {desc}")

    def close(self) -> None:
        self.stream.close()
        self.c.delete(f"/api/sessions/{self.id}", headers=auth(self.token))


@pytest.fixture(scope="module")
def fast(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """A server whose twin runs 16 times faster than the wall clock (a sweep of minutes in seconds)."""
    with running_server(tmp_path_factory.mktemp("fast"), twin_speed=16.0) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        c.base = base  # type: ignore[attr-defined]
        yield c


@pytest.fixture
def op(fast: httpx.Client) -> Iterator[Op]:
    o = Op(fast, fast.base, unattended=True)  # type: ignore[attr-defined]
    yield o
    o.close()


def metric(run: dict, name: str) -> tuple[float, float]:
    m = run["result"]["metrics"][name]
    return m["measured"], m["predicted"]


@pytest.mark.slow
@pytest.mark.realtime  # two CPU hogs for the run's 10 s: a load test (the default tier's other worker would share them)
def test_a_tap_run_under_full_cpu_load_measures_what_the_twin_predicts(client, server):
    """Both cores busy for the whole run: the window still starts at the tap's own sample."""
    with cpu_hogs(2):
        o = Op(client, server)
        try:
            rid = o.run({"plan": "tap_response", "K": K5}).json()["id"]
            run = o.finish(rid)
        finally:
            o.close()
    assert run["state"] == "done", run["reason"]
    t0 = run["t_stimulus_s"]
    assert abs(t0 * 1000 - round(t0 * 1000)) < 1e-6, "the stimulus is a sample of the 1 kHz clock"
    x0 = run["prediction"]["start_state"]
    assert x0[3] == pytest.approx(math.pi / 2, abs=0.02), "the prediction starts from the state just after the tap"
    # the recording at full rate: the pendulum still up to the tap's sample, moving from the next ones on
    rec = client.get(f"/api/recordings/{run['recording_id']}").json()
    assert rec["plan"]["plan"] == "tap_response" and rec["plan"]["run_id"] == rid
    csv = client.get(f"/api/recordings/{run['recording_id']}", params={"format": "csv"}).text
    rows = np.loadtxt(csv.splitlines()[2:], delimiter=",")
    t = rows[:, 0] + rec["t_start_s"]
    before = rows[(t > t0 - 0.5) & (t <= t0 + 1e-9), 2]
    after = rows[(t > t0 + 0.0045) & (t < t0 + 0.0055), 2]
    assert np.max(np.abs(before - before[-1])) <= 1.01 * COUNT_RAD
    assert abs(after[0] - before[-1]) >= 4 * COUNT_RAD, "5 ms after the tap the pendulum has moved ~5 counts"
    assert np.all(np.diff(rows[:, 0]) < 1.5e-3), "every sample of the window is there"
    for name in ("peak_alpha_deg", "alpha_settling_time_s"):
        measured, predicted = metric(run, name)
        assert measured == pytest.approx(predicted, rel=0.02), name
    measured, _ = metric(run, "peak_alpha_deg")
    assert measured == pytest.approx(10.79, abs=0.2), "Table 5's tap: 10.8 deg, as the plot shows"
    assert metric(run, "peak_voltage_v")[0] == pytest.approx(3.72, abs=0.1)


@pytest.mark.slow
def test_a_bode_sweep_measures_the_linear_model_at_half_a_volt(op):
    rid = op.run({"plan": "bode_sweep", "amplitude_v": 0.5, "omega_min_rad_s": 2, "omega_max_rad_s": 10,
                  "count": 6, "spacing": "linear"}).json()["id"]
    run = op.finish(rid)
    assert run["state"] == "done", run["reason"]
    pts = run["result"]["points"]
    w = np.array([p["omega_rad_s"] for p in pts])
    np.testing.assert_allclose(w, np.linspace(2, 10, 6), rtol=1e-12)
    model = frequency_response(LinearModel.from_params(), w)  # independent of the server's numbers
    np.testing.assert_allclose([p["gain_rad_per_v"] for p in pts], model.magnitude, rtol=0.05)
    np.testing.assert_allclose([p["phase_deg"] for p in pts], [p["model_phase_deg"] for p in pts], atol=5.0)
    assert all(p["note"] is None for p in pts)
    # the last word on the stream is "done" at 1.0, unless the stream told this client it dropped frames
    # (a slow client loses its oldest frames, run messages too: the page also polls GET /api/runs/{id}); the
    # REST answer may say "done" a moment before the stream's message has reached this client
    deadline = time.monotonic() + 15.0
    while not (any(m["id"] == rid and m["state"] == "done" for m in op.stream.of("run")) or op.stream.of("dropped")):
        assert time.monotonic() < deadline, "the stream never said the run was done"
        time.sleep(0.05)
    progress = [m["progress"] for m in op.stream.of("run") if m["id"] == rid]
    assert progress == sorted(progress) and len(progress) >= 6
    dropped = op.stream.of("dropped")
    assert (progress[-1] == 1.0 and op.stream.of("run")[-1]["state"] == "done") or dropped, progress[-3:]
    curve = run["prediction"]
    assert len(curve["omega_rad_s"]) == 200 and curve["omega_n_rad_s"] == pytest.approx(W_N, abs=1e-3)


@pytest.mark.slow
def test_a_large_sine_at_resonance_says_it_is_beyond_the_linear_range(op):
    run = op.finish(op.run({"plan": "sine_test", "amplitude_v": 3.0, "omega_rad_s": W_N}).json()["id"])
    assert run["state"] == "done", run["reason"]
    r = run["result"]
    assert r["model_gain_rad_per_v"] == pytest.approx(0.842, abs=0.002)  # the report's Bode magnitude
    assert r["gain_rad_per_v"] < 0.5 * r["model_gain_rad_per_v"], "a 55 deg swing is far from linear"
    assert r["gain_rad_per_v"] == pytest.approx(r["twin_gain_rad_per_v"], rel=0.05)
    assert r["note"] and "beyond the linear range" in r["note"]
    assert 0.2 < r["linear_limit_v"] < 1.0 and 10 < r["linear_limit_alpha_deg"] < 35
    assert r["alpha_amplitude_deg"] == pytest.approx(55, abs=3)


def test_an_aborted_run_is_interrupted_with_the_motor_at_0_v(op):
    rid = op.run({"plan": "sine_test", "amplitude_v": 1.0, "omega_rad_s": 3.0}).json()["id"]
    op.stream.wait(lambda st: any(m.get("mode") == "sine" for m in st.of("state")), 60, "the sine to start")
    r = op.c.delete(f"/api/runs/{rid}", headers=auth(op.token))
    assert r.status_code == 200, r.text
    run = r.json()
    assert run["state"] == "interrupted" and "aborted" in run["reason"]
    assert run["result"] is None and run["prediction"] is None
    s = op.c.get(f"/api/sessions/{op.id}").json()
    assert s["mode"] == "off" and s["state"] == "idle"
    t_end = s["t_s"]
    op.stream.wait(lambda st: st.t and st.t[-1] > t_end + 1.0, 10, "a second of samples after the abort")
    _, _, _, v = op.stream.since(t_end + 0.05)
    assert v and max(abs(x) for x in v) == 0.0
    again = op.c.delete(f"/api/runs/{rid}", headers=auth(op.token))
    assert again.status_code == 409 and "interrupted already" in again.json()["detail"]


def test_one_run_at_a_time_and_only_the_operator(op):
    r = op.c.post(f"/api/sessions/{op.id}/runs", json={"plan": "centre"})
    assert r.status_code == 401
    rid = op.run({"plan": "sine_test", "omega_rad_s": 3.0}).json()["id"]
    second = op.run({"plan": "centre"}, expect=409).json()["detail"]
    assert rid in second and "not queued" in second
    op.c.delete(f"/api/runs/{rid}", headers=auth(op.token))


@pytest.mark.parametrize(("plan", "field"), [
    ({"plan": "bode_sweep", "omegas_rad_s": [3.0], "count": 4}, "not both"),
    ({"plan": "bode_sweep", "omega_min_rad_s": 5, "omega_max_rad_s": 2, "count": 4}, "omega_min_rad_s"),
    ({"plan": "sine_test", "omega_rad_s": 0.1}, "omega_rad_s"),
    ({"plan": "tap_response", "K": [1, 2, 3]}, "K"),
    ({"plan": "free_swing", "alpha0_deg": 0.2}, "alpha0_deg"),
    ({"plan": "juggle"}, "plan"),
    ({"plan": "centre", "notebook_id": "nope"}, "notebook_id"),
    ({"plan": "tap_response", "K": [1e308, 0, 0, 0]}, "K"),
    ({"plan": "step_response", "K": [1e6, -28.2, 31.3, 9.0, -134.1]}, "K"),
], ids=["both-kinds", "empty-range", "slow-omega", "short-K", "no-swing", "unknown-plan", "no-notebook", "absurd-K5",
        "absurd-K8"])
def test_bad_plans_are_422_naming_the_field(op, plan, field):
    r = op.c.post(f"/api/sessions/{op.id}/runs", json=plan, headers=auth(op.token))
    assert r.status_code == 422, r.text
    assert field in r.text
    if plan.get("K") and len(plan["K"]) in (4, 5):  # absurd gains: refused before the run moves the cart
        assert r.json()["detail"][0]["loc"] == ["body", "K"], r.text
        assert op.c.get(f"/api/sessions/{op.id}").json()["mode"] == "off"


@pytest.mark.slow
def test_free_swing_and_step_runs(op):
    fs = op.finish(op.run({"plan": "free_swing", "alpha0_deg": 8, "duration_s": 10}).json()["id"])
    assert fs["state"] == "done", fs["reason"]
    wp = pendulum_frequency(__import__("gantry_core").GantryParams())
    assert fs["result"]["omega_p_eq11_rad_s"] == pytest.approx(4.7543, abs=2e-4)
    assert fs["result"]["omega_p_rad_s"] == pytest.approx(wp, rel=0.01)
    assert fs["result"]["omega_p_rad_s"] == pytest.approx(fs["prediction"]["omega_p_rad_s"], rel=0.002)
    st = op.finish(op.run({"plan": "step_response", "K": K8, "target_m": 0.5, "start_m": 0.0}).json()["id"])
    assert st["state"] == "done", st["reason"]
    assert st["prediction"]["start_state"][0] == pytest.approx(0.0, abs=0.004), "moved to start_m first"
    assert metric(st, "x_final_m")[0] == pytest.approx(0.5, abs=0.005)
    for name in ("alpha_settling_time_s", "x_settling_time_s", "x_overshoot_pct"):
        measured, predicted = metric(st, name)
        assert measured == pytest.approx(predicted, rel=0.02, abs=0.05), name
    assert metric(st, "alpha_settling_time_s")[0] == pytest.approx(2.19, abs=0.15), "Table 8's 2.19 s"
    assert op.c.get("/api/runs", params={"session_id": op.id}).json()[-1]["id"] == st["id"]


def test_runs_left_running_by_a_stopped_server_are_interrupted(tmp_path: Path):
    from backend.store.runs import RunStore

    store = RunStore(tmp_path / "g.sqlite3")
    run = {c: None for c in ("t_start_s", "t_stimulus_s", "t_end_s", "prediction", "result", "recording_id", "reason",
                             "notebook_id", "rig_params")}
    store.save(run | {"id": "r1", "session_id": "s", "plan": "centre", "params": {}, "state": "running",
                      "progress": 0.4, "created_at": 1.0, "backend": "sim"})
    assert RunStore(tmp_path / "g.sqlite3").interrupt_unfinished("server stopped") == 1
    assert store.run("r1")["state"] == "interrupted"


def test_a_stop_during_a_run_interrupts_it_and_nothing_is_measured(op):
    rid = op.run({"plan": "sine_test", "amplitude_v": 0.5, "omega_rad_s": 3.0}).json()["id"]
    op.stream.wait(lambda st: any(m.get("mode") == "sine" for m in st.of("state")), 60, "the sine to start")
    r = op.c.post(f"/api/sessions/{op.id}/commands", json={"type": "stop"}, headers=auth(op.token))
    assert r.status_code == 200
    run = op.finish(rid, 30)
    assert run["state"] == "interrupted" and "the motor was stopped" in run["reason"]
    assert run["result"] is None


def test_an_unattended_run_is_for_the_twin_only(fake_quanser, tmp_path: Path):
    with running_server(tmp_path, backend="quanser") as base, httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR).json()
        r = c.post(f"/api/sessions/{s['id']}/runs", json={"plan": "centre", "unattended": True},
                   headers=auth(s["operator_token"]))
        assert r.status_code == 422 and "operator present" in r.text
        assert r.json()["detail"][0]["loc"] == ["body", "unattended"]
        c.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))


def test_a_run_on_a_frozen_rig_fails_saying_its_samples_stopped(tmp_path: Path, monkeypatch):
    """The rig process frozen (SIGSTOP) mid-run, its session neither tripped nor closed as the server sees it:
    the run does not wait for ever on a clock that has stopped; it fails, naming what it was doing. The lab's
    clock is jumped past the 10 s of silence instead of waiting for them; the rig is woken once the run has seen
    the silence, so the run's end (motor off, recording stopped) is answered, not waited out (2 s each)."""
    from backend.runs import context

    saw_silence = threading.Event()
    moving = context.RunContext._clock_moving

    def watched(self: context.RunContext) -> None:  # the run's own check, told to the test when it fails
        try:
            moving(self)
        except context.RunFailedError:
            saw_silence.set()
            raise

    monkeypatch.setattr(context.RunContext, "_clock_moving", watched)
    clock = JumpClock()
    before = set(multiprocessing.active_children())
    with running_server(tmp_path, clock, twin_speed=4.0) as base, httpx.Client(base_url=base, timeout=30) as c:
        rig = next(p for p in multiprocessing.active_children() if p not in before and p.name == "gantry-twin-rig")
        o = Op(c, base, unattended=True)
        try:
            rid = o.run({"plan": "tap_response", "K": K5}).json()["id"]
            o.stream.wait(lambda st: any(m.get("mode") == "centre" for m in st.of("state")), 30, "the re-centring")
            # the rig publishes the new mode a moment before it answers the command: frozen in between, the
            # run fails on the unanswered command (seen once in CI), not on the stopped clock this test is about
            time.sleep(0.2)
            os.kill(rig.pid, signal.SIGSTOP)
            try:
                step = c.get(f"/api/runs/{rid}").json()["step"]  # re-centring, or waiting for the rest after it
                assert step in ("re-centring the cart", "waiting for the pendulum to come to rest"), step
                assert not saw_silence.wait(0.3)  # a moment's silence is not a stopped clock
                clock.jump(context.CLOCK_STALL_S + 1.0)
                assert saw_silence.wait(5), "the run never noticed that its samples had stopped"
            finally:
                os.kill(rig.pid, signal.SIGCONT)
            run = o.finish(rid, 30)
        finally:
            o.close()
    assert run["state"] == "failed", run
    assert "no samples from the rig for 11 s" in run["reason"] and f"while {step})" in run["reason"], run["reason"]
    assert run["step"] is None and run["result"] is None


def test_a_run_that_overruns_its_time_fails_naming_its_step(op, monkeypatch):
    """Whatever a run waits for, it ends: past 3 x its length (at the session's speed) + a minute it fails with
    the motor off. Here the budget is cut to 0.2 s, which a tap run (a re-centring first) cannot meet."""
    from backend.runs import manager

    monkeypatch.setattr(manager, "BUDGET_FACTOR", 0.0)
    monkeypatch.setattr(manager, "BUDGET_MARGIN_S", 0.2)
    t0 = time.monotonic()
    run = op.finish(op.run({"plan": "tap_response", "K": K5}).json()["id"], 30)
    assert run["state"] == "failed" and run["reason"].startswith("the run did not end within 0.2 s (it was "), run
    assert time.monotonic() - t0 < 30  # ended, not hung
    s = op.c.get(f"/api/sessions/{op.id}").json()
    assert s["mode"] == "off" and s["state"] == "idle"


def test_a_sweeps_save_after_its_last_point_never_lands_after_its_final_write(op, monkeypatch):
    """A sweep stores itself after each point; the save after the last one (100 %, still "running") went to the
    thread pool just before the run's final write, and when it landed second the stored run stayed "running"
    for good (CI saw a sweep "running at 100 %" twice). Here that save is held in its thread until the run's
    final write has been asked for (readers see it "done"): the final write waits for it, and the stored run is
    the finished one. On the code before the fix the final write went ahead and this save landed over it."""
    import threading

    from backend.store.runs import RunStore

    save, late = RunStore.save, threading.Event()

    def held_after_a_point(self, run):  # type: ignore[no-untyped-def]
        points = (run.get("result") or {}).get("points") if run["plan"] == "bode_sweep" else None
        if run["state"] == "running" and points and len(points) == 2:
            deadline = time.monotonic() + 60  # a bound on the hold, not a measure: it ends at the final write
            while httpx.get(f"{op.c.base_url}/api/runs/{run['id']}", timeout=10).json()["state"] == "running":
                assert time.monotonic() < deadline, "the run's final write was never asked for"
                time.sleep(0.02)
            save(self, run)
            late.set()
            return
        save(self, run)

    monkeypatch.setattr(RunStore, "save", held_after_a_point)
    rid = op.run({"plan": "bode_sweep", "omegas_rad_s": [12.0, 14.0], "amplitude_v": 2.0}).json()["id"]
    run = op.finish(rid, timeout_s=120)
    assert run["state"] == "done", run["reason"]
    assert late.wait(30), "the save after the last point was made"
    stored = op.c.get(f"/api/runs/{rid}").json()  # from the database now: the run is over
    assert (stored["state"], len(stored["result"]["points"])) == ("done", 2), (stored["state"], stored["progress"])


def test_a_run_whose_last_write_hangs_still_ends_for_its_readers(op, monkeypatch):
    """The end of a run is bounded step by step (backend.runs.manager: FINAL_STEP_S, STORE_WAIT_S): a store that does not answer
    the run's final write does not leave it "running" (CI once saw a run at 100 % for minutes); its end is told
    from the copy kept for readers while the write goes on."""
    import threading

    from backend.runs import manager
    from backend.store.runs import RunStore

    monkeypatch.setattr(manager, "STORE_WAIT_S", 0.5)  # the store's bound only: the rig's steps keep theirs
    release, blocked = threading.Event(), threading.Event()
    save = RunStore.save

    def hangs_at_the_end(self, run):  # type: ignore[no-untyped-def]
        if run["state"] in ("done", "failed", "interrupted") and not release.is_set():
            blocked.set()
            release.wait(60)
        save(self, run)

    monkeypatch.setattr(RunStore, "save", hangs_at_the_end)
    rid = op.run({"plan": "centre"}).json()["id"]
    try:
        assert blocked.wait(30)
        # STOP pressed while the run is ending: the abort waits for the end, it does not cut it short (a cut
        # end left the run "running" for good, and the session refused every run after it)
        stopped = op.c.delete(f"/api/runs/{rid}", headers=auth(op.token))
        assert stopped.status_code in (200, 409), stopped.text
        run = op.finish(rid, timeout_s=20)
        assert run["state"] == "done", run  # told while the write still hangs
        listed = [r for r in op.c.get(f"/api/runs?session_id={op.id}").json() if r["id"] == rid]
        assert [r["state"] for r in listed] == ["done"]
        again = op.run({"plan": "centre"}).json()["id"]  # the session is free for the next run
        assert op.finish(again, timeout_s=60)["state"] == "done"
    finally:
        release.set()


def test_a_zv_shaped_move_leaves_under_a_tenth_of_an_unshaped_steps_sway_measured_as_predicted(op):
    """Crane anti-sway on the live twin: the rig steps the cart loop's reference at the shaper's impulses, to the
    sample; the sway left after 0.5 m, unshaped and ZV-shaped, each beside the twin's prediction from its start."""
    from gantry_core import GantryParams, LinearModel
    from gantry_core.twin.moves import crane_mode

    step = op.finish(op.run({"plan": "shaped_move", "shaper": "none"}).json()["id"])
    shaped = op.finish(op.run({"plan": "shaped_move", "shaper": "zv"}).json()["id"])
    assert step["state"] == "done" and shaped["state"] == "done", (step["reason"], shaped["reason"])
    sway = {name: r["result"]["metrics"]["residual_sway_deg"] for name, r in (("step", step), ("zv", shaped))}
    assert sway["step"]["measured"] == pytest.approx(21.0, abs=2.0)
    assert sway["step"]["measured"] == pytest.approx(sway["step"]["predicted"], rel=0.05)
    assert sway["zv"]["measured"] <= sway["step"]["measured"] / 10
    assert sway["zv"]["measured"] == pytest.approx(sway["zv"]["predicted"], abs=0.1)  # an encoder count is 0.088 deg
    omega, zeta = crane_mode(LinearModel.from_params(GantryParams(**shaped["rig_params"])))
    s = shaped["result"]["shaper"]
    assert s["kind"] == "zv" and s["times_s"][1] == pytest.approx(math.pi / (omega * math.sqrt(1 - zeta**2)), rel=1e-9)
    x0 = shaped["prediction"]["start_state"][0]
    assert shaped["result"]["reference"][-1][1] == pytest.approx(x0 + 0.5, abs=1e-9)
    assert shaped["result"]["series"]["x_m"][-1] == pytest.approx(x0 + 0.5, abs=0.003)
    assert shaped["result"]["metrics"]["peak_voltage_v"]["measured"] < 10.0
    assert op.c.get(f"/api/sessions/{op.id}").json()["mode"] == "off"


def test_a_move_that_would_leave_the_travel_window_is_refused_before_a_volt(op):
    r = op.c.post(f"/api/sessions/{op.id}/commands", headers=auth(op.token),
                  json={"type": "move", "cart_gains": [30, 8], "steps": [[0, 0.4], [0.66, 0.9]]})
    assert r.status_code == 422, r.text
    assert "the move would end at" in r.text and "outside the travel window" in r.text
    r = op.c.post(f"/api/sessions/{op.id}/commands", headers=auth(op.token),
                  json={"type": "move", "cart_gains": [30, 8], "steps": [[0.5, 0.1]]})
    assert r.status_code == 422 and "the first at 0 s" in r.text, r.text
    assert op.c.get(f"/api/sessions/{op.id}").json()["mode"] == "off"


def test_a_move_stopped_halfway_takes_none_of_its_later_steps(client, server):
    """The rig's later steps act only while its mode is "move": after a stop, the cart loop never comes back,
    and a tap is refused while a move is under way. On a twin at the wall's pace, the later step 5 s on: the
    stop, the next request, comes well before it."""
    o = Op(client, server)
    try:
        r = o.c.post(f"/api/sessions/{o.id}/commands", headers=auth(o.token),
                     json={"type": "move", "cart_gains": [30, 8], "steps": [[0, 0.02], [5.0, 0.1]]})
        assert r.status_code == 200, r.text
        assert r.json()["session"]["mode"] == "move" and r.json()["session"]["controller"]["type"] == "regulate"
        later = r.json()["t_applied_s"] + 5.0
        tap = o.c.post(f"/api/sessions/{o.id}/commands", headers=auth(o.token),
                       json={"type": "tap", "alpha_dot_rad_s": 0.5})
        assert tap.status_code == 422 and "a move is under way" in tap.text, tap.text
        stop = o.c.post(f"/api/sessions/{o.id}/commands", headers=auth(o.token), json={"type": "stop"})
        assert stop.status_code == 200 and stop.json()["session"]["t_s"] < later, stop.text
        o.stream.wait(lambda st: st.t[-1] > later + 0.5, 30, "the twin past the later step's time")
        s = o.c.get(f"/api/sessions/{o.id}").json()
        assert s["mode"] == "off" and s["controller"]["type"] == "off", s["controller"]
    finally:
        o.close()


def test_a_move_whose_path_leaves_the_window_is_refused_though_its_end_lies_inside(op):
    """The rig vets the whole move on the twin: a stiff loop without damping overshoots 0.55 m past the edge."""
    r = op.c.post(f"/api/sessions/{op.id}/commands", headers=auth(op.token),
                  json={"type": "move", "cart_gains": [200, 0], "steps": [[0, 0.5]]})
    assert r.status_code == 422, r.text
    assert "refused: the twin predicts that this move" in r.text and "x limit" in r.text, r.text
    assert op.c.get(f"/api/sessions/{op.id}").json()["mode"] == "off"


def test_a_shaped_move_designed_from_a_free_swings_numbers(op):
    """Part (i)'s measured omega_p and zeta design the shaper (the page's "design from my free swing")."""
    run = op.finish(op.run({"plan": "shaped_move", "shaper": "zvd", "omega_rad_s": 4.75, "zeta": 0.02}).json()["id"])
    assert run["state"] == "done", run["reason"]
    s = run["result"]["shaper"]
    assert s["designed_from"] == "given" and s["omega_rad_s"] == 4.75 and s["zeta"] == 0.02
    assert s["times_s"][2] == pytest.approx(2 * math.pi / (4.75 * math.sqrt(1 - 0.02**2)), rel=1e-9)
    # 0.3 % off the swing under the cart loop (4.738 rad/s): ZVD does not mind
    assert run["result"]["metrics"]["residual_sway_deg"]["measured"] < 0.5
