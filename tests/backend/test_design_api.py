"""The design API over httpx: in-process (ASGI transport) and against a real uvicorn server."""

from __future__ import annotations

import asyncio
import base64
import math
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from numpy.testing import assert_allclose

from backend.settings import Settings
from backend.web.app import create_app
from gantry_core.twin import IntegralTracker, Scenario, simulate

TABLE5 = {"poles": ["-1.8182+1.9067j", "-1.8182-1.9067i", -10, -20], "K": [40.13, -63.95, 19.30, 2.16]}
TABLE7 = {"poles": [[-1.8182, 1.9067], [-1.8182, -1.9067], -10, -20, -30], "K": [847.6, 7.2, 237.5, 88.4, -1204.0]}
TABLE8 = {"poles": ["-2+2j", "-2-2j", "-7+3j", "-7-3j", -10], "K": [112.4, -28.2, 31.3, 9.0, -134.1]}


class AsgiClient:
    """httpx's ASGI transport (async only) driven from sync tests on an event loop of its own."""

    def __init__(self, app: object) -> None:
        self._loop = asyncio.new_event_loop()
        self._lifespan = app.router.lifespan_context(app)  # type: ignore[attr-defined]  # the pool, the rig process
        self._loop.run_until_complete(self._lifespan.__aenter__())
        self._client = httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1")  # type: ignore[arg-type]

    def get(self, url: str, **kw: object) -> httpx.Response:
        return self._loop.run_until_complete(self._client.get(url, **kw))  # type: ignore[arg-type]

    def post(self, url: str, **kw: object) -> httpx.Response:
        return self._loop.run_until_complete(self._client.post(url, **kw))  # type: ignore[arg-type]

    def close(self) -> None:
        self._loop.run_until_complete(self._client.aclose())
        self._loop.run_until_complete(self._lifespan.__aexit__(None, None, None))
        self._loop.close()


@pytest.fixture(params=["asgi", "uvicorn"], scope="module")
def api(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    if request.param == "asgi":
        app = create_app(Settings(data_dir=tmp_path_factory.mktemp("asgi")))
        client = AsgiClient(app)
        yield client  # type: ignore[misc]
        client.close()
    else:
        yield request.getfixturevalue("client")


def gains_ok(K, expected):
    K, expected = np.asarray(K), np.asarray(expected)
    assert np.all(np.abs(K - expected) <= np.maximum(0.005 * np.abs(expected), 0.05)), K


def test_health(api):
    r = api.get("/api/health")
    assert r.status_code == 200 and r.json()["status"] == "ok" and r.json()["version"]
    # the warm-up's progress: the one design worker (the default) and the twin's rig process
    w = r.json()["warm_up"]
    assert w["total"] == 2 and 0 <= w["ready"] <= 2 and r.json()["warm"] == (w["ready"] == 2), r.json()


def test_model_default_and_selected(api):
    m = api.get("/api/model").json()
    assert_allclose(m["A"][3][1], -26.1093, rtol=5e-4)
    assert_allclose(m["omega_p_rad_s"], 4.7543, rtol=2e-4)
    assert_allclose([m["omega_n_rad_s"], m["zeta"]], [4.8065, 0.0352], rtol=5e-3)
    assert_allclose(m["transfer_function"]["den"], [1, 11.74, 26.96, 263.4], rtol=1e-3)
    assert m["params"]["M_c"]["unit"] == "kg" and "derived" in m["params"]["M_c"]["meaning"]
    med = api.post("/api/model", json={"pendulum": "medium", "cart_weight": False}).json()
    assert med["params"]["B_eq"]["value"] == 4.3 and med["omega_p_rad_s"] > 6
    explicit = api.post("/api/model", json={"A": m["A"], "B": m["B"]}).json()
    assert explicit["params"] is None and explicit["omega_p_rad_s"] is None
    assert_allclose(explicit["omega_n_rad_s"], m["omega_n_rad_s"])


def test_poles_from_spec(api):
    r = api.post("/api/poles/from-spec", json={"overshoot_pct": 5, "settling_time_s": 2.2, "extra_poles": [-10, "-20"]})
    body = r.json()
    assert_allclose([body["zeta"], body["omega_n_rad_s"]], [0.6901, 2.6346], rtol=2e-4)
    assert_allclose(body["poles"][0], [-1.8182, 1.9067], atol=1e-4)
    assert body["poles"][2:] == [[-10, 0], [-20, 0]]


@pytest.mark.parametrize(("controller", "table"), [("regulator", TABLE5), ("integral", TABLE7), ("integral", TABLE8)],
                         ids=["table 5", "table 7", "table 8"])
def test_gains_reproduce_the_report(api, controller, table):
    r = api.post("/api/gains", json={"controller": controller, "poles": table["poles"]})
    assert r.status_code == 200, r.text
    gains_ok(r.json()["K"], table["K"])
    assert len(r.json()["closed_loop_poles"]) == len(table["poles"])


def test_table7_gains_come_with_the_twins_warning(api):
    w = api.post("/api/gains", json={"controller": "integral", "poles": TABLE7["poles"]}).json()["warnings"]
    assert any("saturation" in x for x in w) and any("chatters" in x for x in w)
    assert api.post("/api/gains", json={"controller": "integral", "poles": TABLE8["poles"]}).json()["warnings"] == []


def test_lqr(api):
    r = api.post("/api/gains", json={"controller": "regulator", "method": "lqr", "Q": np.diag([10, 10, 1, 1]).tolist(),
                                     "R": [[1]]})
    assert r.status_code == 200
    assert all(p[0] < 0 for p in r.json()["closed_loop_poles"])


def test_bode_report_points(api):
    r = api.post("/api/bode", json={"omega_rad_s": [3, 4.8065, 7]}).json()
    assert_allclose(r["magnitude"], [0.064, 0.842, 0.071], rtol=0.01)
    assert_allclose(r["magnitude_db"], [-23.95, -1.49, -22.98], atol=0.03)
    grid = api.post("/api/bode", json={"omega_min_rad_s": 0.1, "omega_max_rad_s": 100, "points": 50}).json()
    assert len(grid["phase_deg"]) == 50 and grid["omega_rad_s"][0] == pytest.approx(0.1)


def test_simulate_tap_and_step(api):
    reg = api.post("/api/simulate", json={"controller": {"type": "regulator", "K": TABLE5["K"]},
                                          "tap": {"alpha_dot_rad_s": math.pi / 2, "at_s": 0.0}, "duration_s": 6}).json()
    assert len(reg["t_s"]) == 6 * 200 and reg["events"] == []
    assert 1.5 < reg["metrics"]["alpha_settling_time_s"] < 3.0
    # each settling time named by its rule; the report's tau_s is the 5 %-of-peak one
    defs = reg["metric_definitions"]
    assert set(defs) == {"alpha_settling_time_s", "alpha_settling_time_peak_error_s"}
    assert "the report's" in defs["alpha_settling_time_s"] and "5 % of its peak" in defs["alpha_settling_time_s"]
    assert defs["alpha_settling_time_peak_error_s"].startswith("α settling time, stepinfo rule: within 5 % of the peak error")
    assert "report's tau_s" in reg["metric_notes"]["alpha_settling_time_peak_error_s"]
    step = api.post("/api/simulate", json={"controller": {"type": "integral", "K": TABLE8["K"], "target_m": 0.5},
                                           "duration_s": 8}).json()
    assert abs(step["metrics"]["x_final_m"] - 0.5) < 0.002
    assert_allclose(step["metrics"]["alpha_settling_time_s"], 2.19, rtol=0.05)
    assert 0 < step["metrics"]["x_overshoot_pct"] < 10 and step["metrics"]["x_settling_time_s"] > 1
    assert step["metric_definitions"]["x_settling_time_s"] == "x_c settling time: within 2 % of the move"


def test_simulate_from_where_the_run_starts(api):
    """Part (iii)'s run starts mid-window (after a centre): predicted from x_c = 0, the auto-tuned regulator's
    tap leaves the window by its left edge (5 cm away); predicted from where the run starts, it does not."""
    tuned = api.post("/api/autotune", json={"controller": "regulator"}).json()
    K = tuned["best"]["K"]
    tap = {"alpha_dot_rad_s": math.pi / 2, "at_s": 0.0}
    body = {"controller": {"type": "regulator", "K": K}, "tap": tap, "duration_s": 8}
    mid = api.post("/api/simulate", json={**body, "start": {"x_m": 0.275}}).json()
    assert [e["kind"] for e in mid["events"] if e["kind"] == "x_limit"] == []
    x = np.asarray(mid["x_m"])
    assert_allclose(x[0], 0.275, atol=1e-4)
    assert -0.05 < x.min() < 0.275 - 0.02 and x.max() < 0.6  # it moves, and stays inside the window
    assert_allclose(x[-1], 0.275, atol=0.005)  # the regulator holds the cart where the run started
    edge = api.post("/api/simulate", json=body).json()
    assert [e["kind"] for e in edge["events"]].count("x_limit") == 1
    many = api.post("/api/simulate/batch", json={"designs": [body["controller"]] * 2, "tap": tap, "duration_s": 8,
                                                 "start": {"x_m": 0.275}}).json()
    assert [r["feasible"] for r in many["results"]] == [mid["events"] == []] * 2
    assert all("x_limit" not in [e["kind"] for e in r["events"]] for r in many["results"])
    # a start with velocities: the state at t = 0 is the one given
    moving = api.post("/api/simulate", json={**body, "tap": None, "start": {
        "x_m": 0.2, "alpha_rad": 0.02, "x_dot_m_s": 0.0, "alpha_dot_rad_s": math.pi / 2}, "output_rate_hz": 1000}).json()
    assert_allclose([moving["x_m"][0], moving["alpha_rad"][0]], [0.2, 0.02], atol=2e-3)


def test_integral_move_predicted_from_its_start(api):
    """Part (iv) from start_m 0.2 to 0.5: the overshoot is measured on the 0.3 m move, not on 0.5 m."""
    body = {"controller": {"type": "integral", "K": TABLE8["K"], "target_m": 0.5}, "duration_s": 8}
    r = api.post("/api/simulate", json={**body, "start": {"x_m": 0.2}}).json()
    assert_allclose([r["x_m"][0], r["metrics"]["x_final_m"]], [0.2, 0.5], atol=2e-3)
    x = np.asarray(r["x_m"])
    assert_allclose(r["metrics"]["x_overshoot_pct"], 100 * max(0.0, x.max() - 0.5) / 0.3, rtol=1e-9)


def test_simulate_f32_encoding_is_the_same_run_in_a_tenth_of_the_bytes(api):
    body = {"controller": {"type": "integral", "K": TABLE8["K"], "target_m": 0.5}, "duration_s": 30}
    plain = api.post("/api/simulate", json=body)
    packed = api.post("/api/simulate", json={**body, "encoding": "f32"})
    assert plain.status_code == packed.status_code == 200
    p, q = plain.json(), packed.json()
    for name in ("t_s", "x_m", "alpha_rad", "voltage_v"):
        got = np.frombuffer(base64.b64decode(q[name]), "<f4")
        assert got.size == len(p[name]) == 6000
        assert_allclose(got, p[name], rtol=2e-7, atol=1e-9 if name != "t_s" else 5e-6)  # float32's resolution
    assert q["metrics"] == p["metrics"] and q["events"] == p["events"]
    assert len(packed.content) < 0.4 * len(plain.content), (len(packed.content), len(plain.content))
    # the very numbers of the twin run in this process
    local = simulate(IntegralTracker(TABLE8["K"], 0.5), Scenario(30.0), output_rate_hz=200.0)
    assert_allclose(p["x_m"], local.x_m, rtol=0, atol=0)
    bad = api.post("/api/simulate", json={**body, "encoding": "msgpack"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "encoding"]


def test_simulate_sine_trips_x_max(api):
    r = api.post("/api/simulate", json={"controller": {"type": "sine", "amplitude_v": 10, "omega_rad_s": 1},
                                        "duration_s": 5}).json()
    assert [e["kind"] for e in r["events"]] == ["x_limit"]


def test_batch(api):
    designs = [{"type": "integral", "K": TABLE8["K"]}, {"type": "integral", "K": TABLE7["K"]}]
    r = api.post("/api/simulate/batch", json={"designs": designs, "duration_s": 8})
    assert r.status_code == 200
    assert [d["feasible"] for d in r.json()["results"]] == [True, False]


BAD = [
    ("/api/gains", {"controller": "regulator", "poles": [-1, -2, -3]}, "expected 4 poles"),
    ("/api/gains", {"controller": "regulator", "poles": ["-1+2j", -2, -3, -4]}, "no partner"),
    ("/api/gains", {"controller": "regulator", "poles": [1, -2, -3, -4]}, "right half-plane"),
    ("/api/gains", {"controller": "regulator", "poles": ["2j", "-2j", -3, -4]}, "imaginary axis"),
    ("/api/gains", {"controller": "regulator", "poles": ["abc", -2, -3, -4]}, "not a complex number"),
    ("/api/gains", {"controller": "regulator", "poles": ["nan", -2, -3, -4]}, "finite"),
    ("/api/gains", {"controller": "regulator", "poles": [-1, -2, -3, -4], "model": {"A": [[0, 1], [0, 0]],
                                                                                   "B": [[0], [0]]}}, "expected 2 poles"),
    ("/api/gains", {"controller": "regulator", "poles": [-1, -2], "model": {"A": [[0, 1], [0, 0]], "B": [[0], [0]]}},
     "not controllable"),
    ("/api/gains", {"controller": "regulator", "poles": [-1], "model": {"A": [[0, 1]], "B": [[1]]}}, "A must be square"),
    ("/api/gains", {"controller": "regulator", "poles": [-1, -2], "model": {"A": [[0, 1], [0, 0]], "B": [[1]]}},
     "B must be a column"),
    ("/api/gains", {"controller": "regulator", "poles": [-1, -2, -3, -4], "colour": "red"}, "Extra inputs"),
    ("/api/gains", {"controller": "regulator"}, "poles are required"),
    ("/api/gains", {"controller": "integral", "method": "lqr", "Q": np.eye(4).tolist(), "R": [[1]]}, "Q must be 5x5"),
    ("/api/model", {"overrides": {"M_p": -1}}, "M_p must be > 0"),
    ("/api/model", {"overrides": {"mass": 1}}, "unknown parameter"),
    ("/api/poles/from-spec", {"overshoot_pct": 150, "settling_time_s": 2}, "overshoot_pct"),
    ("/api/bode", {"omega_min_rad_s": 10, "omega_max_rad_s": 1}, "below omega_max_rad_s"),
    ("/api/bode", {"omega_rad_s": [-1]}, "greater than or equal to 0.001"),
    ("/api/model", {"A": [], "B": [[1.0, 2.0], [], [3.0]]}, "must be"),
    ("/api/model", {"A": [[1.0, 2.0], [3.0]], "B": [1.0, 2.0]}, "must be a matrix of numbers"),
    ("/api/bode", {"omega_rad_s": [5e-324]}, "greater than or equal to 0.001"),
    ("/api/poles/from-spec", {"overshoot_pct": 5e-324, "settling_time_s": 2}, "greater than or equal to 0.01"),
    ("/api/simulate", {"controller": {"type": "regulator", "K": [1, 2, 3]}}, "at least 4"),
    ("/api/simulate", {"controller": {"type": "integral", "K": [1, 2, 3, 4]}}, "at least 5"),
    ("/api/simulate", {"controller": {"type": "sine", "amplitude_v": 1, "omega_rad_s": 1}, "duration_s": 0},
     "greater than 0"),
    ("/api/simulate", {"controller": {"type": "sine", "amplitude_v": 1, "omega_rad_s": 1}, "duration_s": 61},
     "less than or equal to 60"),
    ("/api/simulate", {"controller": {"type": "sine", "amplitude_v": 1, "omega_rad_s": 1}, "sample_rate_hz": 20000},
     "less than or equal to 10000"),
    ("/api/simulate", {"controller": {"type": "sine", "amplitude_v": 1, "omega_rad_s": 1}, "output_rate_hz": -5},
     "greater than or equal to 0.1"),
    ("/api/simulate", {"controller": {"type": "sine", "amplitude_v": 1, "omega_rad_s": 1}, "output_rate_hz": 1e-320},
     "greater than or equal to 0.1"),
    ("/api/simulate", {"controller": {"type": "warp"}}, "does not match any of the expected tags"),
    ("/api/simulate", {"controller": {"type": "sine", "amplitude_v": 1, "omega_rad_s": 1},
                       "tap": {"alpha_dot_rad_s": 1, "at_s": 20}}, "falls after the run ends"),
    ("/api/simulate", {"controller": {"type": "regulator", "K": TABLE5["K"]}, "start": {"x_m": 0.7}},
     "body.start.x_m: the run must start inside the travel window"),
    ("/api/simulate", {"controller": {"type": "regulator", "K": TABLE5["K"]}, "start": {"alpha_dot_rad_s": "fast"}},
     "body.start.alpha_dot_rad_s: Input should be a valid number"),
    ("/api/simulate", {"controller": {"type": "regulator", "K": TABLE5["K"]}, "start": {"x_m": 0.1, "v": 2}},
     "body.start.v: Extra inputs are not permitted"),
    ("/api/simulate", {"controller": {"type": "regulator", "K": TABLE5["K"]}, "start": {"alpha_rad": 3}},
     "body.start.alpha_rad: Input should be less than or equal to 0.5"),
    ("/api/simulate", {"controller": {"type": "free_swing"}, "start": {"x_m": 0.1}}, "body.start: a free swing"),
    ("/api/simulate/batch", {"designs": [{"type": "regulator", "K": TABLE5["K"]}], "start": {"x_m": -0.3}},
     "body.start.x_m: the run must start inside"),
    ("/api/simulate/batch", {"designs": [{"type": "regulator", "K": TABLE5["K"]}] * 10_001}, "at most 10000"),
    ("/api/simulate/batch", {"designs": [{"type": "regulator", "K": TABLE5["K"]}] * 5000, "duration_s": 60},
     "over the limit"),
    ("/api/shaper", {"kind": "pulse"}, "body.kind: Input should be 'zv', 'zvd' or 'ei'"),
    ("/api/shaper", {"kind": "zv", "omega_rad_s": 4.7}, "give both omega_rad_s and zeta"),
    ("/api/shaper", {"kind": "zv", "cart_gains": [-30, 8]}, "cart_gains: kp must be in (0, 200] V/m"),
    ("/api/shaper", {"kind": "zv", "distance_m": -0.3}, "body.distance_m: the move must end inside the travel window"),
    ("/api/shaper", {"kind": "zv", "distance_m": 0.001}, "a move of under 1 cm"),
    ("/api/shaper", {"kind": "zv", "model": {"A": [[0, 1], [-4, 0]], "B": [0, 1]}},
     "body.model: the crane's swing needs the four-state model"),
    ("/api/shaper", {"kind": "zv", "actual": {"A": [[0, 1], [-4, 0]], "B": [0, 1]}}, "actual: the twin needs a rig"),
]


@pytest.mark.parametrize(("path", "body", "match"), BAD, ids=[f"{i}-{b[2][:24]}" for i, b in enumerate(BAD)])
def test_bad_input_is_422_with_a_message(api, path, body, match):
    r = api.post(path, json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    msgs = " | ".join(f"{'.'.join(map(str, d['loc']))}: {d['msg']}" for d in detail)
    assert match in msgs, msgs
    assert all(len(d["loc"]) >= 1 for d in detail)


def test_nan_in_json_is_refused(api):
    r = api.post("/api/gains", content=b'{"controller": "regulator", "poles": [NaN, -2, -3, -4]}',
                 headers={"content-type": "application/json"})
    assert r.status_code == 422


def test_analysis_of_recorded_data(api):
    t = np.arange(0, 20, 0.004)
    alpha = np.round(0.2 * np.cos(4.75 * t) / 0.0015339808) * 0.0015339808
    fs = api.post("/api/analysis/free-swing", json={"t_s": t.tolist(), "alpha_rad": alpha.tolist()}).json()
    assert_allclose(fs["omega_p_rad_s"], 4.75, rtol=0.005)
    assert_allclose(fs["difference_pct"], 100 * (4.75 - 4.7544) / 4.7544, atol=0.5)
    g = api.post("/api/analysis/sine", json={"t_s": t.tolist(), "alpha_rad": (0.19 * np.sin(3 * t - 1)).tolist(),
                                             "omega_rad_s": 3, "amplitude_v": 3}).json()
    assert_allclose([g["gain"], g["phase_deg"]], [0.19 / 3, np.degrees(-1)], rtol=1e-6)
    assert_allclose(g["model_magnitude"], 0.0635, rtol=0.01)
    m = api.post("/api/analysis/metrics", json={"t_s": t.tolist(), "y": (np.exp(-t) * np.sin(5 * t)).tolist()}).json()
    assert m["settling_time_initial_final_s"] is None and "y_final" in m["reasons"]["settling_time_initial_final_s"]
    assert m["settling_time_disturbance_s"] > 2
    bad = api.post("/api/analysis/free-swing", json={"t_s": [0, 1, 2], "alpha_rad": [0, 1]})
    assert bad.status_code == 422 and "as many samples" in bad.text
    flat = api.post("/api/analysis/free-swing", json={"t_s": t.tolist(), "alpha_rad": [0.0] * t.size})
    assert flat.status_code == 422 and "no swing" in flat.text


def test_a_zv_shaper_for_the_labs_half_metre_leaves_under_a_tenth_of_a_steps_sway_on_the_twin(api):
    """Crane anti-sway: the shaper from the model's swing under the cart loop (python-control's poles of
    A - B K, independently), Singer and Seering's ZV, and the twin's 0.5 m move with and without it."""
    import control as ct

    r = api.post("/api/shaper", json={"kind": "zv"})
    assert r.status_code == 200, r.text
    out = r.json()
    m = api.get("/api/model").json()
    poles = ct.poles(ct.ss(np.array(m["A"]) - np.array(m["B"]) @ np.array([[30.0, 0, 8.0, 0]]),
                           np.array(m["B"]), np.eye(4), 0))
    swing = max((p for p in poles if p.imag > 0), key=lambda p: abs(p.imag))
    omega, zeta = abs(swing), -swing.real / abs(swing)
    assert out["designed_from"] == "model" and out["omega_rad_s"] == pytest.approx(omega, rel=1e-6)
    assert out["zeta"] == pytest.approx(zeta, rel=1e-6) and omega == pytest.approx(4.738, abs=0.002)
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert_allclose(out["amplitudes"], [1 / (1 + K), K / (1 + K)], rtol=1e-9)
    assert_allclose(out["times_s"], [0.0, math.pi / (omega * math.sqrt(1 - zeta**2))], rtol=1e-9)
    curve = dict(zip(out["sensitivity"]["ratio"], out["sensitivity"]["residual"], strict=True))
    assert curve[1.0] == pytest.approx(0.0, abs=1e-9) and curve[0.5] == pytest.approx(0.7, abs=0.02)
    assert out["unshaped"]["residual_sway_deg"] == pytest.approx(21.0, abs=1.5)
    assert out["residual_ratio"] <= 0.1 and out["shaped"]["peak_voltage_v"] < 10 and not out["shaped"]["events"]
    assert out["shaped"]["reference"] == [[0.0, pytest.approx(0.5 / (1 + K))], [out["times_s"][1], 0.5]]
    assert out["shaped"]["x_m"][-1] == pytest.approx(0.5, abs=0.002) and len(out["shaped"]["t_s"]) < 500


def test_shaped_for_the_long_pendulum_the_medium_one_sways_as_eq_3_predicts(api):
    out = api.post("/api/shaper", json={"kind": "zvd", "actual": {"pendulum": "medium"}}).json()
    assert out["actual_omega_rad_s"] == pytest.approx(6.51, abs=0.01) and out["omega_rad_s"] < 4.8
    assert out["residual_ratio"] == pytest.approx(out["predicted_residual"], abs=0.05)
    assert 0.15 < out["residual_ratio"] < 0.35  # ZVD 37 % off its frequency: far from nothing, but a quarter


def test_a_shaper_from_a_measured_free_swing(api):
    """A student's part (i) numbers design the shaper: omega_p and the log decrement's damping."""
    out = api.post("/api/shaper", json={"kind": "ei", "omega_rad_s": 4.75, "zeta": 0.02}).json()
    assert out["designed_from"] == "given" and out["omega_rad_s"] == 4.75 and len(out["amplitudes"]) == 3
    assert sum(out["amplitudes"]) == pytest.approx(1.0, abs=1e-12) and out["times_s"][2] == pytest.approx(
        2 * math.pi / (4.75 * math.sqrt(1 - 0.02**2)), rel=0.02)
    assert out["residual_ratio"] <= 0.1


def test_the_shapers_robustness_on_the_twin_with_the_pendulum_up_to_30_percent_off_its_length(api):
    """The robustness sweep: ZVD and EI keep a third of ZV's residual or less wherever the length is off, and
    every shaper cancels the swing it was designed for (a hundredth of a step's)."""
    out = api.post("/api/shaper", json={"kind": "zvd", "model": {"pendulum": "medium"}}).json()
    rob = out["robustness"]
    assert rob["length_error_pct"] == pytest.approx([-30, -20, -10, 0, 10, 20, 30])
    right = rob["length_error_pct"].index(0)
    assert rob["zv"][right] < 0.02 and rob["zvd"][right] < 0.02 and rob["ei"][right] == pytest.approx(0.05, abs=0.02)
    for i, e in enumerate(rob["length_error_pct"]):
        if abs(e) >= 20:
            assert rob["zvd"][i] <= rob["zv"][i] / 3 and rob["ei"][i] <= rob["zv"][i] / 3, (e, rob)
    assert rob["zvd"][right] == pytest.approx(out["residual_ratio"], abs=1e-9)  # the same move as the answer's own


def test_the_labs_are_listed_as_data_with_each_runs_inputs_and_bounds(api):
    """GET /api/labs: the course's gantry lab (its four parts), the crane's and the inverted pendulum's, each run's
    inputs and bounds
    from the server's own plan schemas; every plan a student runs belongs to a part (centring and the rig
    check are the rig's own)."""
    labs = {lab["key"]: lab for lab in api.get("/api/labs").json()}
    assert list(labs) == ["gantry", "crane", "inverted"]
    assert [lab["rig"] for lab in labs.values()] == ["ip02_spg", "ip02_spg", "ip02_sip"]
    assert [p["key"] for p in labs["gantry"]["parts"]] == ["i", "ii", "iii", "iv"]
    assert [p["tables"] for p in labs["gantry"]["parts"]] == [["1"], ["2", "3", "4"], ["5", "6"], ["7", "8"]]
    (crane,) = labs["crane"]["parts"]
    (move,) = crane["runs"]
    assert move["plan"] == "shaped_move" and move["inputs"]["shaper"]["enum"] == ["zv", "zvd", "ei", "none"]
    assert move["inputs"]["distance_m"] | {} == {"default": 0.5, "minimum": -0.6, "maximum": 0.6,
                                              "description": "the move, m, from start_m", "title": "Distance M",
                                              "type": "number"}
    swing = labs["gantry"]["parts"][0]["runs"][0]
    assert swing["plan"] == "free_swing" and swing["inputs"]["alpha0_deg"]["maximum"] == 30
    assert "notebook_id" not in swing["inputs"] and "plan" not in swing["inputs"]
    planned = {r["plan"] for lab in labs.values() for p in lab["parts"] for r in p["runs"]}
    spec = api.get("/openapi.json").json()
    every = {s["properties"]["plan"]["const"] for name, s in spec["components"]["schemas"].items()
             if name.endswith("Plan") and "plan" in s.get("properties", {})}
    assert every - planned == {"centre", "commission"}


def test_the_shaper_keeps_to_the_servers_cpu_budget_and_its_sweep_can_be_left_out(tmp_path):
    """30 moves of the twin (the answer's two and the sweep's 28) are ~240k samples: over a budget of 100k it is a
    422 naming the sweep; without the sweep it fits."""
    from fastapi import HTTPException

    from backend.schemas.shaping import ShaperIn
    from backend.web.routers.shaping import compute_shaper

    small = Settings(data_dir=tmp_path, cpu_budget_steps=100_000)
    with pytest.raises(HTTPException) as refused:
        compute_shaper(ShaperIn(kind="zv"), small)
    assert refused.value.status_code == 422 and "robustness" in str(refused.value.detail)
    assert "30 moves of the twin" in str(refused.value.detail)
    out = compute_shaper(ShaperIn(kind="zv", robustness=False), small)
    assert out.robustness == {"length_error_pct": [-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]}
    assert out.residual_ratio <= 0.1
