"""Calibration through the server: a twin whose friction is not the model's, its runs, the fit, and acceptance
on a board (its model for every later session)."""

from __future__ import annotations

import time
from typing import Any

import httpx
import pytest

from gantry_core.params import GantryParams

from ..conftest import INSTRUCTOR, running_server
from .streams import Stream

MODEL = GantryParams()
TRUE = {"B_eq": MODEL.B_eq * 1.3, "B_p": MODEL.B_p * 0.7}  # the rig's friction: 30 % off the model's, each way


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def run(c: httpx.Client, s: dict[str, Any], plan: dict[str, Any], unattended: bool = True) -> dict[str, Any]:
    """The plan's run, done (unattended on a twin: no operator stream needed; a board's needs its operator)."""
    r = c.post(f"/api/sessions/{s['id']}/runs", json={**plan, "unattended": unattended},
               headers=auth(s["operator_token"]))
    assert r.status_code == 202, r.text
    deadline = time.monotonic() + 120
    mine = auth(s["operator_token"])  # a board's runs are its operator's and the instructor's to read
    while (got := c.get(f"/api/runs/{r.json()['id']}", headers=mine).json())["state"] in ("queued", "running"):
        assert time.monotonic() < deadline, got
        time.sleep(0.2)
    assert got["state"] == "done", got["reason"]
    return got


def test_the_fit_of_a_twins_runs_finds_its_friction_and_predicts_better(tmp_path):
    with running_server(tmp_path, twin_speed=4.0, twin_overrides=TRUE) as base, \
            httpx.Client(base_url=base, timeout=60) as c:
        s = c.post("/api/sessions", json={}).json()
        swing = run(c, s, {"plan": "free_swing", "alpha0_deg": 10, "duration_s": 20})
        sine = run(c, s, {"plan": "sine_test", "amplitude_v": 1.0, "omega_rad_s": 4.0, "settle_s": 5, "cycles": 8})
        tap = run(c, s, {"plan": "tap_response", "K": [40.13, -63.95, 19.30, 2.16], "duration_s": 8})
        r = c.post("/api/calibrate", json={"run_ids": [swing["id"], sine["id"], tap["id"]]})
        assert r.status_code == 200, r.text
        cal = r.json()
        assert cal["model"]["B_eq"] == pytest.approx(MODEL.B_eq) and cal["model"]["B_p"] == pytest.approx(MODEL.B_p)
        assert cal["fitted"]["B_eq"] == pytest.approx(TRUE["B_eq"], rel=0.05)
        assert cal["fitted"]["B_p"] == pytest.approx(TRUE["B_p"], rel=0.05)
        assert cal["fitted"]["gain"] == pytest.approx(1.0, rel=0.05)
        assert all(v > 0 for v in cal["std"].values())
        before = [p["rms_alpha_deg_before"] for p in cal["per_run"]]
        after = [p["rms_alpha_deg_after"] for p in cal["per_run"]]
        assert [p["plan"] for p in cal["per_run"]] == ["free_swing", "sine_test", "tap_response"]
        assert all(a < b / 2 for a, b in zip(after, before, strict=True)), (before, after)
        # bad requests name the field
        bad = c.post("/api/calibrate", json={"run_ids": ["nope"]})
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "run_ids"
        bad = c.post("/api/calibrate", json={"run_ids": [swing["id"]], "names": ["friction"]})
        assert bad.status_code == 422 and "names" in str(bad.json()["detail"][0]["loc"])
        # the twin is its own model: nothing to accept there
        refused = c.post("/api/rig/calibration", json={"fitted": cal["fitted"]}, headers=auth(s["operator_token"]))
        assert refused.status_code == 409 and "twin is its own model" in refused.json()["detail"]


def test_an_accepted_calibration_is_the_boards_model_for_later_sessions(fake_quanser, tmp_path):
    with running_server(tmp_path, backend="quanser") as base, httpx.Client(base_url=base, timeout=60) as c:
        s = c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR).json()
        op = Stream(base, s["id"], s["operator_token"])
        try:
            nobody = c.post("/api/rig/calibration", json={"fitted": TRUE})
            assert nobody.status_code == 401  # the board's operator accepts, no one else
            absurd = c.post("/api/rig/calibration", json={"fitted": {"M_p": 1e6}}, headers=auth(s["operator_token"]))
            assert absurd.status_code == 422 and "not a calibration of this rig" in absurd.text
            r = c.post("/api/rig/calibration", json={"fitted": {**TRUE, "gain": 1.0}}, headers=auth(s["operator_token"]))
            assert r.status_code == 200, r.text
            assert c.get("/api/rig/calibration").json()["fitted"] == pytest.approx({**TRUE, "gain": 1.0})
        finally:
            op.close()
            c.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))
        s = c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR).json()
        op = Stream(base, s["id"], s["operator_token"])
        try:
            got = run(c, s, {"plan": "centre"}, unattended=False)
            assert got["rig_params"]["B_eq"] == pytest.approx(TRUE["B_eq"])
            assert got["rig_params"]["B_p"] == pytest.approx(TRUE["B_p"])
        finally:
            op.close()
            c.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))

