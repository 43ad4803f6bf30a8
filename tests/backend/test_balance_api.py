"""The inverted pendulum over the API (issue #30, part 3): GET /api/labs lists it, POST /api/gains designs its
balance (the courseware's LQR about upright), a twin session of kind ip02_sip balances and recovers a tap in the
balance_tap run beside the twin's prediction, and 25 deg from upright is refused before a volt."""

from __future__ import annotations

import math
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from gantry_core.sip import balance_gains

from ..conftest import running_server
from .streams import Stream
from .test_runs import auth

COURSEWARE_K = [-41.83, 182.72, -46.56, 25.96]  # tests/core/test_sip.py: python-control on eq. (1)'s Jacobian


@pytest.fixture(scope="module")
def fast(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    with running_server(tmp_path_factory.mktemp("sip"), twin_speed=8.0) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        c.base = base  # type: ignore[attr-defined]
        yield c


def sip(c: httpx.Client, alpha0_deg: float) -> tuple[str, str, Stream]:
    r = c.post("/api/sessions", json={"backend": "sim", "imperfect": False, "kind": "ip02_sip",
                                      "alpha0_deg": alpha0_deg})
    assert r.status_code == 201, r.text
    sid, token = r.json()["id"], r.json()["operator_token"]
    st = Stream(c.base, sid, token)  # type: ignore[attr-defined]
    st.wait(lambda s: len(s.t) > 20, 10, "first samples")
    return sid, token, st


def test_the_labs_list_the_inverted_pendulum_with_its_run_and_its_inputs(fast):
    labs = {lab["key"]: lab for lab in fast.get("/api/labs").json()}
    assert list(labs) == ["gantry", "crane", "inverted"] and labs["inverted"]["rig"] == "ip02_sip"
    (part,) = labs["inverted"]["parts"]
    (run,) = part["runs"]
    assert run["plan"] == "balance_tap" and run["inputs"]["alpha_dot_rad_s"]["maximum"] == 3
    assert [p["key"] for p in labs["gantry"]["parts"]] == ["i", "ii", "iii", "iv"]  # the course's lab unchanged
    assert [lab["key"] for lab in fast.get("/api/labs", params={"rig": "ip02_sip"}).json()] == ["inverted"]
    assert [lab["key"] for lab in fast.get("/api/labs", params={"rig": "ip02_spg"}).json()] == ["gantry", "crane"]
    assert fast.get("/api/labs", params={"rig": "ip03"}).status_code == 422


def test_the_balance_gains_are_the_courseware_lqr_about_upright(fast):
    r = fast.post("/api/gains", json={"controller": "balance", "method": "lqr"})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["K"] == pytest.approx(COURSEWARE_K, abs=0.01)
    assert max(p[0] for p in out["closed_loop_poles"]) < -1.0
    # a pi/2 rad/s tap, balanced: no window, no stop, no fall predicted (the voltage saturates, as it may)
    assert all("saturation" in w for w in out["warnings"]), out["warnings"]
    weak = fast.post("/api/gains", json={"controller": "balance", "method": "place",
                                        "poles": [-1, -1.5, -2, -2.5]}).json()  # too slow to catch the tap
    assert any("fall" in w or "x limit" in w for w in weak["warnings"]), weak["warnings"]


def test_a_twin_of_kind_sip_balances_and_recovers_a_tap_as_predicted(fast):
    sid, token, st = sip(fast, 5.0)
    try:
        d = fast.get(f"/api/sessions/{sid}").json()
        assert d["kind"] == "ip02_sip" and d["held_up"] and d["alpha_up_deg"] == pytest.approx(5.0, abs=0.1)
        r = fast.post(f"/api/sessions/{sid}/runs", headers=auth(token),
                      json={"plan": "balance_tap", "K": [float(k) for k in balance_gains()], "unattended": True})
        assert r.status_code == 202, r.text
        run = finish(fast, r.json()["id"])
        assert run["state"] == "done", run["reason"]
        m = run["result"]["metrics"]
        assert m["peak_alpha_deg"]["measured"] == pytest.approx(10.9, abs=1.0)  # tests/core/test_sip.py: 10.9
        assert m["peak_alpha_deg"]["measured"] == pytest.approx(m["peak_alpha_deg"]["predicted"], abs=0.3)
        assert m["max_travel_m"]["measured"] == pytest.approx(m["max_travel_m"]["predicted"], abs=0.01)
        assert m["max_travel_m"]["measured"] < 0.357 and run["prediction"]["events"] == []
        assert run["result"]["alpha_from"] == "upright"
    finally:
        st.close()
        fast.delete(f"/api/sessions/{sid}", headers=auth(token))


def finish(c: httpx.Client, rid: str) -> dict:
    import time

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        run = c.get(f"/api/runs/{rid}").json()
        if run["state"] in ("done", "failed", "interrupted"):
            return run
        time.sleep(0.2)
    raise AssertionError(f"run {rid} still {run['state']}: {run.get('step')}")


def test_25_degrees_from_upright_is_refused_before_any_volt_with_the_reason(fast):
    sid, token, st = sip(fast, 25.0)
    try:
        r = fast.post(f"/api/sessions/{sid}/commands", headers=auth(token),
                      json={"type": "balance", "K": [float(k) for k in balance_gains()]})
        assert r.status_code == 422, r.text
        assert "+25.0 deg from upright" in r.text and "within +/-10 deg" in r.text
        st.wait(lambda s: len(s.t) > 200, 10, "more samples")
        assert not np.any(np.asarray(st.v)) and fast.get(f"/api/sessions/{sid}").json()["mode"] == "off"
    finally:
        st.close()
        fast.delete(f"/api/sessions/{sid}", headers=auth(token))


@pytest.mark.parametrize(("body", "field"), [
    ({"backend": "sim", "alpha0_deg": 5.0}, "alpha0_deg"),
    ({"backend": "sim", "kind": "ip02_sip", "alpha0_deg": 60.0}, "alpha0_deg"),
    ({"backend": "sim", "kind": "inverted"}, "kind"),
])
def test_bad_sip_sessions_are_422_naming_the_field(fast, body, field):
    r = fast.post("/api/sessions", json=body)
    assert r.status_code == 422 and field in r.text, r.text


def test_the_gantrys_session_refuses_balance_naming_the_kind(fast):
    r = fast.post("/api/sessions", json={"backend": "sim", "imperfect": False})
    sid, token = r.json()["id"], r.json()["operator_token"]
    try:
        r = fast.post(f"/api/sessions/{sid}/commands", headers=auth(token),
                      json={"type": "balance", "K": COURSEWARE_K})
        assert r.status_code == 422 and "ip02_sip" in r.text, r.text
    finally:
        fast.delete(f"/api/sessions/{sid}", headers=auth(token))
    assert math.isfinite(COURSEWARE_K[0])


def test_a_board_with_the_sip_mounted_opens_sessions_of_its_kind_only(fake_quanser, tmp_path):
    """GANTRY_BOARD_KIND=ip02_sip: the board's sessions are the inverted pendulum's (its window mid-track, the
    cart without its weight); asking it for the gantry's pendulum, or a twin's start angle, is a 422 naming why."""
    from ..conftest import INSTRUCTOR

    fake_quanser.faults(start_from_left_m=0.407)
    with running_server(tmp_path, backend="quanser", board_kind="ip02_sip") as base, \
            httpx.Client(base_url=base, timeout=60, headers=INSTRUCTOR) as c:
        wrong = c.post("/api/sessions", json={"backend": "quanser", "kind": "ip02_spg"})
        assert wrong.status_code == 422 and "carries the ip02_sip" in wrong.text, wrong.text
        angle = c.post("/api/sessions", json={"backend": "quanser", "kind": "ip02_sip", "alpha0_deg": 5.0})
        assert angle.status_code == 422 and "brought up by hand" in angle.text, angle.text
        r = c.post("/api/sessions", json={"backend": "quanser"})
        assert r.status_code == 201, r.text
        d = r.json()["session"]
        assert d["kind"] == "ip02_sip" and d["window_m"] == pytest.approx([-0.357, 0.357]) and not d["held_up"]
        raised = c.post(f"/api/sessions/{r.json()['id']}/commands", json={"type": "raise", "alpha_deg": 2.0},
                        headers={"Authorization": f"Bearer {r.json()['operator_token']}"})
        assert raised.status_code == 422 and "by hand" in raised.text, raised.text
        c.delete(f"/api/sessions/{r.json()['id']}", headers={"Authorization": f"Bearer {r.json()['operator_token']}"})


def test_the_balance_map_and_its_auto_tune_over_the_api(fast):
    r = fast.post("/api/explore/balance", json={"q_alpha": {"lo": 30, "hi": 1000, "count": 4},
                                                "R": {"lo": 0.005, "hi": 2.0, "count": 4}})
    assert r.status_code == 200, r.text
    out = r.json()
    assert len(out["cells"]) == 16 and out["metric"] == "alpha_settling_time_s"
    assert out["feasible"] == sum(c["feasible"] for c in out["cells"]) and 0 < out["feasible"] < 16
    feasible = [c for c in out["cells"] if c["feasible"]]
    assert out["best"]["metrics"]["alpha_settling_time_s"] == min(c["metrics"]["alpha_settling_time_s"]
                                                                   for c in feasible)
    assert all(c["broken"] for c in out["cells"] if not c["feasible"])
    big = fast.post("/api/explore/balance", json={"R": {"lo": 0.01, "hi": 1, "count": 21}})
    assert big.status_code == 422 and "count" in big.text
    bad = fast.post("/api/explore/balance", json={"q_alpha": {"lo": 100, "hi": 10, "count": 3}})
    assert bad.status_code == 422 and "must be below" in bad.text


def test_the_crane_map_and_its_auto_tune_over_the_api(fast):
    r = fast.post("/api/explore/crane", json={"kp": {"lo": 15, "hi": 60, "count": 3}})
    assert r.status_code == 200, r.text
    out = r.json()
    assert len(out["cells"]) == 12 and {c["inputs"]["shaper"] for c in out["cells"]} == {"none", "zv", "zvd", "ei"}
    tuned = out["best"]
    assert tuned["inputs"]["shaper"] == "zv" and tuned["metrics"]["residual_sway_deg"] <= 1.0
    assert tuned["metrics"]["move_time_s"] == min(c["metrics"]["move_time_s"] for c in out["cells"] if c["feasible"])
    twice = fast.post("/api/explore/crane", json={"shapers": ["zv", "zv"]})
    assert twice.status_code == 422 and "each kind once" in twice.text
