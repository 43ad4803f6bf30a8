"""The rough edges of the lab's parts (#27) on a real server: the sweep that works by default, a twin that waits
for its student (and a board that does not)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest

from gantry_core import GantryParams, LinearModel, coupled_mode
from gantry_core.twin import RigConfig, Scenario, SineVoltage, simulate
from gantry_core.twin.runs import auto_settle_s, log_points, sine_length_s

from ..conftest import INSTRUCTOR, running_server
from .conftest import commissioned, double_writes
from .streams import Stream
from .test_runs import K5, Op, auth

W_N = 4.8065


@pytest.fixture(scope="module")
def fastest(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """A server whose twin runs 20 times faster than the wall clock (the default sweep's 5 minutes in 16 s)."""
    with running_server(tmp_path_factory.mktemp("edges"), twin_speed=20.0) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        c.base = base  # type: ignore[attr-defined]
        yield c


@pytest.fixture
def op(fastest: httpx.Client) -> Iterator[Op]:
    o = Op(fastest, fastest.base, unattended=True)  # type: ignore[attr-defined]
    yield o
    o.close()


@pytest.mark.slow
def test_a_sweep_with_nothing_but_its_plan_ends_done(op):
    """{"plan": "bode_sweep"}: 9 points log-spaced over 2-10 rad/s with omega_n among them, at the largest
    amplitude the twin keeps inside the window at every point; the progress names each point's frequency;
    Table 4 lists the points by omega, a sine test run before the sweep in its place."""
    nb = op.c.post("/api/notebooks", json={"title": "edges"}).json()["id"]
    first = op.finish(op.run({"plan": "sine_test", "amplitude_v": 0.5, "omega_rad_s": 7.5, "notebook_id": nb})
                      .json()["id"])
    assert first["state"] == "done", first["reason"]
    r = op.run({"plan": "bode_sweep", "notebook_id": nb})
    assert r.json()["state"] == "queued"
    run = op.finish(r.json()["id"], timeout_s=300)
    assert run["state"] == "done", run["reason"]
    res = run["result"]
    w = [p["omega_rad_s"] for p in res["points"]]
    assert len(w) == 9 and w[0] == pytest.approx(2.0) and w[-1] == pytest.approx(10.0)
    assert min(abs(x - W_N) for x in w) < 1e-3, "omega_n is one of the points"
    ratios = np.diff(np.log(w))
    assert ratios.max() / ratios.min() < 1.3, "log-spaced: each step about the same ratio"
    np.testing.assert_allclose(w, log_points(2.0, 10.0, 9, coupled_mode(LinearModel.from_params())[0]), rtol=1e-12)

    v = res["amplitude_v"]
    assert {p["amplitude_v"] for p in res["points"]} == {v}
    chosen = res["amplitude_chosen"]
    assert chosen["amplitude_v"] == v and chosen["limited_by_omega_rad_s"] == pytest.approx(2.0)
    # the largest: 10 % more than the 90 % kept (and a rounding step) leaves the window at 2 rad/s, from mid-window
    rig, settle = RigConfig(), auto_settle_s(LinearModel.from_params())
    over = simulate(SineVoltage(v / 0.9 + 0.1, 2.0), Scenario(sine_length_s(2.0, settle, 5) + 1.0,
                                                                initial_state=(0.275, 0.0, 0.0, 0.0)), GantryParams(), rig)
    assert any(e.kind == "x_limit" for e in over.events)
    assert 1.0 < v < 3.0, "3 V (the old default) leaves the window at 2 rad/s"

    steps = {m.get("step") for m in op.stream.of("run") if m["id"] == run["id"]}
    if not op.stream.of("dropped"):  # a slow client loses its oldest frames: the page also polls
        for i, x in enumerate(w):
            assert any(s and s.startswith(f"point {i + 1} of 9, {x:.3g} rad/s: ") for s in steps), (i, sorted(steps))

    t4 = next(t for t in op.c.get(f"/api/notebooks/{nb}").json()["tables"] if t["id"] == "table4")
    omegas = [row[0] for row in t4["rows"]]
    assert omegas == sorted(omegas) and len(omegas) == 10 and 7.5 in omegas


def finish(c: httpx.Client, rid: str, timeout_s: float) -> dict:
    deadline = time.monotonic() + timeout_s
    while (run := c.get(f"/api/runs/{rid}").json())["state"] not in ("done", "failed", "interrupted"):
        assert time.monotonic() < deadline, (run["state"], run.get("step"))
        time.sleep(0.2)
    return run


def states(st: Stream) -> list[str]:
    return [m["state"] for m in st.of("state")] + [m["state"] for m in st.of("hello")]


@pytest.mark.realtime
@pytest.mark.slow
def test_a_twin_run_whose_operator_drops_for_2_s_holds_and_ends_done(client, server):
    """The operator's stream closes mid-tap-response (a reload, a lost Wi-Fi) and comes back 2 s later: the twin
    held (its clock stopped, no sample made) instead of tripping, resumed, and the run ends done; its window has
    every sample, and measured equals the twin's prediction as without the drop."""
    s = client.post("/api/sessions", json={"backend": "sim"}).json()
    sid, token = s["id"], s["operator_token"]
    op, obs = Stream(server, sid, token), Stream(server, sid)
    try:
        obs.wait(lambda st: len(st.t) > 20, 10, "samples")
        rid = client.post(f"/api/sessions/{sid}/runs", json={"plan": "tap_response", "K": K5},
                          headers=auth(token)).json()["id"]
        obs.wait(lambda st: any((m.get("step") or "").startswith("recording the response") for m in st.of("run")),
                 60, "the tap's response being recorded")
        time.sleep(0.5)
        op.close()  # the page goes away
        # (on a loaded machine the twin may also have held a moment for heartbeats that came late: as it should)
        obs.wait(lambda st: any(e["kind"] == "held" and "closed" in e["detail"] for e in st.of("event")), 3,
                 "the twin holding")
        held = next(e for e in obs.of("event") if e["kind"] == "held" and "closed" in e["detail"])
        assert "within 60 s" in held["detail"]
        t_held = obs.t[-1]
        time.sleep(2.0)  # the operator away for 2 s: the twin's clock has stopped
        assert obs.t[-1] == t_held, "no sample while the twin holds"
        desc = client.get(f"/api/sessions/{sid}").json()
        assert desc["state"] == "running" and desc["hold"]["held"] and desc["hold"]["grace_s"] == 60
        assert client.get(f"/api/runs/{rid}").json()["state"] == "running"
        op = Stream(server, sid, token)  # back: the page reloaded
        obs.wait(lambda st: any(e["kind"] == "resumed" and e["t_s"] >= held["t_s"] for e in st.of("event")), 3,
                 "the twin resuming")
        run = finish(client, rid, 60)
        assert run["state"] == "done", run["reason"]
        assert "tripped" not in states(obs) and "tripped" not in states(op)
        assert not any(e["kind"] == "operator_lost" for e in obs.of("event"))
        resumed = next(e for e in obs.of("event") if e["kind"] == "resumed" and e["t_s"] >= held["t_s"])
        assert resumed["t_s"] == pytest.approx(held["t_s"], abs=2e-3) and "after 2." in resumed["detail"]
        # every sample of the run's window, 1 ms apart across the pause; and the twin's figures as predicted
        t = np.asarray(obs.since(run["t_stimulus_s"])[0])
        t = t[t <= run["t_stimulus_s"] + 8.0]
        assert np.all(np.diff(t) < 1.5 * 4e-3)  # the observer's 250 Hz, no gap at the hold
        m = run["result"]["metrics"]
        defs = run["result"]["definitions"]  # each settling time by its rule, the report's tau_s said so
        assert [k for k, v in defs.items() if "τ_s, the report's" in v] == ["alpha_settling_time_s"]
        assert set(defs) == {"alpha_settling_time_s", "alpha_settling_time_peak_error_s",
                             "alpha_settling_time_initial_final_s"}
        for name in ("peak_alpha_deg", "alpha_settling_time_s", "peak_voltage_v"):
            assert m[name]["measured"] == pytest.approx(m[name]["predicted"], rel=0.02), name
        hold = client.get(f"/api/sessions/{sid}").json()["hold"]
        assert hold["held"] is False and hold["count"] >= 1 and hold["total_s"] >= 2.0
    finally:
        op.close()
        obs.close()
        client.delete(f"/api/sessions/{sid}", headers=auth(token))


@pytest.mark.realtime
def test_on_the_board_double_the_same_drop_still_stops_the_motor_within_0_6_s(tmp_path: Path, monkeypatch):
    """quanser-emulated (the HIL double over the twin): the operator's stream drops while a sine drives the
    motor; the board writes 0 V within 0.6 s and the session trips (operator_lost); back 2 s later, it is still
    tripped, and nothing held."""
    writes = tmp_path / "writes.log"
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_LOG", str(writes))
    commissioned(tmp_path / "data", board="q2_usb:0 (emulated)")
    with running_server(tmp_path / "data", backend="quanser", quanser_sdk="emulated") as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR).json()
        sid, token = s["id"], s["operator_token"]
        op, obs = Stream(base, sid, token), Stream(base, sid)
        try:
            obs.wait(lambda st: len(st.t) > 20, 10, "samples")
            r = c.post(f"/api/sessions/{sid}/commands", json={"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 3},
                       headers=auth(token))
            assert r.status_code == 200, r.text
            obs.wait(lambda st: any(abs(v) > 0.5 for v in st.v[-50:]), 5, "the motor driven")
            assert r.json()["session"]["hold"] is None  # a board never holds
            dropped = time.monotonic()
            op.close()
            obs.wait(lambda st: any(e["kind"] == "operator_lost" for e in st.of("event")), 3, "operator_lost")
            zero = next(t for t, v in board_writes(writes) if t > dropped and v == 0.0)
            assert zero - dropped <= 0.6, zero - dropped
            time.sleep(2.0)
            op = Stream(base, sid, token)
            op.wait(lambda st: bool(st.of("hello")) and st.of("hello")[-1]["role"] == "operator", 5, "the operator back")
            desc = c.get(f"/api/sessions/{sid}").json()
            assert desc["state"] == "tripped" and desc["mode"] == "off"
            assert not any(e["kind"] in ("held", "resumed") for e in obs.of("event"))
            assert all(v == 0.0 for _, v in board_writes(writes) if _ > zero)
        finally:
            op.close()
            obs.close()
            c.delete(f"/api/sessions/{sid}", headers=auth(token))


def board_writes(log: Path) -> list[tuple[float, float]]:
    """The double's voltage writes (its closings left out)."""
    return [(t, v) for t, v in double_writes(log) if v is not None]


@pytest.mark.slow
def test_an_imperfect_twin_measures_what_a_rig_would_and_says_how_it_differs(fastest):
    """A student's twin by default (a script's on asking): friction, motor and pendulum drawn within the
    tolerances from a seed, noisy encoders; measured and predicted then differ as on a rig (the nominal model
    predicts), and the run's result carries the seed and the spread for the report. An anonymous session's twin
    stays perfect unless it asks."""
    from gantry_core.twin.imperfect import TOLERANCES

    c = fastest
    anyone = c.post("/api/sessions", json={"backend": "sim"}).json()
    assert anyone["session"]["imperfection"] is None
    c.delete(f"/api/sessions/{anyone['id']}", headers=auth(anyone["operator_token"]))
    code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
    token = c.post("/api/auth/join", json={"code": code, "name": "Ada"}).json()["token"]
    c.cookies.clear()
    ada = c.post("/api/sessions", json={"backend": "sim"}, headers=auth(token)).json()
    assert ada["session"]["imperfection"] is not None  # a student's: on by default
    c.delete(f"/api/sessions/{ada['id']}", headers=auth(ada["operator_token"]))
    opted_out = c.post("/api/sessions", json={"backend": "sim", "imperfect": False}, headers=auth(token)).json()
    assert opted_out["session"]["imperfection"] is None
    c.delete(f"/api/sessions/{opted_out['id']}", headers=auth(opted_out["operator_token"]))

    o = Op.__new__(Op)
    r = c.post("/api/sessions", json={"backend": "sim", "imperfect": True})
    o.c, o.id, o.token, o.unattended = c, r.json()["id"], r.json()["operator_token"], True
    o.stream = Stream(c.base, o.id, o.token)  # type: ignore[attr-defined]
    try:
        imp = r.json()["session"]["imperfection"]
        assert isinstance(imp["seed"], int) and set(imp["drawn"]) == set(TOLERANCES)
        for name, d in imp["drawn"].items():
            assert abs(d["value"] / d["nominal"] - 1) <= TOLERANCES[name] + 1e-12, name
            assert d["deviation_pct"] == pytest.approx(100 * (d["value"] / d["nominal"] - 1))
        assert imp["noise"]["alpha_rad_std"] == pytest.approx(0.5 * RigConfig().K_EP)
        run = o.finish(o.run({"plan": "tap_response", "K": [40.13189, -63.95054, 19.30092, 2.16577]}).json()["id"])
        assert run["state"] == "done", run["reason"]
        assert run["result"]["imperfection"] == imp
        m = run["result"]["metrics"]
        diffs = {k: abs(m[k]["measured"] / m[k]["predicted"] - 1)
                 for k in ("alpha_settling_time_s", "peak_voltage_v", "max_travel_m", "peak_alpha_deg")}
        # not equal to 4-5 digits (the peak angle, a few ms after the tap, is within a count or two); as a rig, not wild
        assert sum(d > 2e-3 for d in diffs.values()) >= 2 and all(d < 0.3 for d in diffs.values()), diffs
    finally:
        o.close()
