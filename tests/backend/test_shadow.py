"""The shadow twin beside a running law: a pendulum 20 % heavier than the model is flagged within 2 s of a tap;
the model's own rig is not; the residual is on the stream."""

from __future__ import annotations

import time

import httpx
import pytest

from gantry_core.params import GantryParams

from ..conftest import running_server
from .streams import Stream

TABLE5 = [40.13, -63.95, 19.30, 2.16]


def tapped(tmp_path, overrides, **settings):  # type: ignore[no-untyped-def]
    """Regulate, tap, watch for 3 s of session time: (the tap's time, the stream's shadow_residual events, the
    shadow messages)."""
    settings.setdefault("twin_speed", 4.0)  # the twin's seconds at 4 a second: its physics are the same
    with running_server(tmp_path, twin_overrides=overrides, **settings) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={}).json()
        h = {"Authorization": f"Bearer {s['operator_token']}"}
        st = Stream(base, s["id"], s["operator_token"])
        try:  # to mid-window first: from the start position a tap's room is too small for the regulator
            assert c.post(f"/api/sessions/{s['id']}/commands", json={"type": "centre"}, headers=h).status_code == 200
            st.wait(lambda x: any(e["kind"] == "centred" for e in x.of("event")), 30, "the cart centred")
            r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "regulate", "K": TABLE5}, headers=h)
            assert r.status_code == 200, r.text
            time.sleep(0.5)
            r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "tap", "alpha_dot_rad_s": 1.5708}, headers=h)
            assert r.status_code == 200, r.text
            t_tap = r.json()["t_applied_s"]
            st.wait(lambda x: bool(x.t) and x.t[-1] > t_tap + 3.0, 25, "3 s after the tap")
            events = [e for e in st.of("event") if e["kind"] == "shadow_residual"]
            if settings.get("shadow_trip"):
                assert c.get(f"/api/sessions/{s['id']}").json()["state"] == "tripped"
            return t_tap, events, st.of("shadow")
        finally:
            st.close()
            c.delete(f"/api/sessions/{s['id']}", headers=h)


def test_a_pendulum_20_percent_heavier_than_the_model_is_flagged_within_2_s_of_a_tap(tmp_path, capsys):
    t_tap, events, shadow = tapped(tmp_path / "heavy", {"M_p": GantryParams().M_p * 1.2})
    assert events, "no shadow_residual event"
    with capsys.disabled():
        print(f"\nshadow twin: a pendulum 20 % heavier flagged {events[0]['t_s'] - t_tap:.3f} s after the tap, "
              f"peak residual x_c {1e3 * max(abs(m['x_res_m']) for m in shadow):.2f} mm")
    assert t_tap <= events[0]["t_s"] < t_tap + 2.0
    assert "unlike its model" in events[0]["detail"]
    assert max(abs(m["x_res_m"]) for m in shadow if m["t_s"] > t_tap) > 1e-3


def test_the_models_own_rig_raises_nothing_and_its_residual_is_its_encoders(tmp_path, capsys):
    t_tap, events, shadow = tapped(tmp_path / "model", {})
    assert events == []
    after = [m for m in shadow if m["t_s"] > t_tap]
    with capsys.disabled():
        print(f"\nshadow twin on the model's own rig: peak residual x_c {1e3 * max(abs(m['x_res_m']) for m in after):.3f}"
              f" mm, alpha {max(abs(m['alpha_res_rad']) for m in after) * 57.2958:.3f} deg")
    assert len(after) > 50  # the residual streams with the samples (25 a second)
    assert max(abs(m["x_res_m"]) for m in after) < 0.2e-3  # a few counts of 22.75 um
    assert max(abs(m["alpha_res_rad"]) for m in after) == pytest.approx(0, abs=0.004)  # a few counts of 1.5 mrad


def test_a_rig_configured_so_trips_on_the_residual(tmp_path):
    _, events, _ = tapped(tmp_path / "trip", {"M_p": GantryParams().M_p * 1.2}, shadow_trip=True)
    assert events and "unlike its model" in events[0]["detail"]  # the trip's own event, the motor off
