"""The design explorer over a real uvicorn server: the map streamed as its cells arrive, auto-tune, the caps."""

from __future__ import annotations

import json
import time

import httpx
import numpy as np
import pytest

from gantry_core import LinearModel, place_gains
from gantry_core.explore import scenario
from gantry_core.twin import Regulator, RigConfig, simulate

from ..conftest import running_server

MAP8 = {"controller": "integral", "x": {"param": "omega_n_rad_s", "lo": 1.5, "hi": 4.0, "count": 11},
        "y": {"param": "extra_scale", "lo": 0.4, "hi": 2.4, "count": 11}}


def stream(client: httpx.Client, body: dict[str, object]) -> tuple[list[dict[str, object]], list[float]]:
    """Every line of the map's stream, and when (s after the request) each arrived."""
    lines, when, t0 = [], [], time.monotonic()
    with client.stream("POST", "/api/explore", json=body) as r:
        assert r.status_code == 200, r.read()
        assert r.headers["content-type"].startswith("application/x-ndjson")
        for line in r.iter_lines():
            if line:
                lines.append(json.loads(line))
                when.append(time.monotonic() - t0)
    return lines, when


def test_the_map_streams_its_cells_and_places_the_reports_designs(client):
    lines, when = stream(client, MAP8)
    head, *chunks, done = lines
    assert head["type"] == "map" and head["cells"] == 121 and done["type"] == "done"
    assert [c["type"] for c in chunks] == ["cells"] * len(chunks) and len(chunks) >= 5
    progress = [c["progress"] for c in chunks]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert when[1] < when[-1]  # the first cells came before the last: a page can draw as they arrive
    cells = [cell for c in chunks for cell in c["cells"]]
    assert len(cells) == 121 and [c["start"] for c in chunks] == sorted(c["start"] for c in chunks)
    assert np.allclose(head["x"]["values"], np.linspace(1.5, 4.0, 11))
    pins = {p["name"]: p for p in head["pins"]}
    assert set(pins) == {"table 7", "table 8"}  # the integral controller's designs
    t7, t8 = pins["table 7"], pins["table 8"]
    assert not t7["feasible"] and {"voltage", "chatter"} <= set(t7["broken"])
    assert t8["feasible"] and t8["K"][0] == pytest.approx(112.4, abs=0.1)
    cell7 = cells[t7["row"] * 11 + t7["col"]]
    cell8 = cells[t8["row"] * 11 + t8["col"]]
    assert set(cell7["b"]) & {"voltage", "chatter"} and cell8["b"] == []
    # a cell's poles are what its place on the map says: the pair from omega_n, the extras scaled
    c = cells[3 * 11 + 5]  # omega_n 2.75, extra_scale 1.0 (y = 0.4, 0.6, 0.8, 1.0, ...)
    assert head["y"]["values"][3] == pytest.approx(1.0) and head["x"]["values"][5] == pytest.approx(2.75)
    assert np.hypot(*c["p"][0]) == pytest.approx(2.75, abs=1e-3)
    extras = sorted(map(tuple, c["p"][2:]))
    assert np.allclose(extras, sorted(map(tuple, t8["poles"][2:])), atol=1e-3)  # Table 8's -7 +/- 3j, -10
    assert c["m"]["settling_time_s"] > 0


def test_a_map_cell_is_the_twin_run_of_its_poles(client):
    """One regulator cell, checked by an independent simulate() of the same poles."""
    body = {"controller": "regulator", "x": {"param": "zeta", "lo": 0.5, "hi": 0.9, "count": 3},
            "y": {"param": "omega_n_rad_s", "lo": 2.0, "hi": 4.0, "count": 2}}
    lines, _ = stream(client, body)
    head = lines[0]
    cells = [cell for line in lines if line["type"] == "cells" for cell in line["cells"]]
    assert [p["name"] for p in head["pins"]] == ["table 5"] and head["pins"][0]["feasible"]
    cell = cells[1 * 3 + 1]  # zeta 0.7, omega_n 4.0
    poles = [complex(*p) for p in cell["p"]]
    assert abs(poles[0]) == pytest.approx(4.0, abs=1e-3) and -poles[0].real / abs(poles[0]) == pytest.approx(0.7, 1e-3)
    scen, mid = scenario("regulator", RigConfig())
    r = simulate(Regulator(place_gains(LinearModel.from_params(), poles, "regulator"), mid), scen)
    assert cell["m"]["peak_voltage_v"] == pytest.approx(r.metrics["peak_voltage_v"], abs=1e-3)
    assert cell["m"]["alpha_settling_time_s"] == pytest.approx(r.metrics["alpha_settling_time_s"] - 0.5, abs=0.011)


@pytest.mark.parametrize(("body", "field", "words"), [
    ({**MAP8, "x": {"param": "zeta", "lo": 0.3, "hi": 1.0, "count": 51},
      "y": {"param": "omega_n_rad_s", "lo": 1, "hi": 8, "count": 50}}, "", "cap of 2500"),
    ({**MAP8, "y": MAP8["x"]}, "", "different parameters"),
    ({**MAP8, "x": {"param": "zeta", "lo": 0.5, "hi": 1.5, "count": 5}}, "x", "zeta's axis"),
    ({**MAP8, "x": {"param": "zeta", "lo": 0.9, "hi": 0.5, "count": 5}}, "x", "below hi"),
    ({**MAP8, "base": {"extra_poles": [-10, -20]}}, "base.extra_poles", "takes 3 extra poles"),
    ({**MAP8, "base": {"extra_poles": ["-7+3j", -7, -10]}}, "base.extra_poles", "conjugate pairs"),
    ({**MAP8, "metric": "speed"}, "metric", "Input should be"),
])
def test_a_bad_map_is_422_naming_the_field(client, body, field, words):
    r = client.post("/api/explore", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    where = [".".join(str(p) for p in d["loc"] if p != "body") for d in detail]
    assert any(w == field and words in d["msg"] for w, d in zip(where, detail, strict=True)), detail


def test_autotune_finds_a_faster_regulator_than_table_5_and_says_what_limits_it(client):
    r = client.post("/api/autotune", json={"controller": "regulator"})
    assert r.status_code == 200, r.text
    t = r.json()
    best = t["best"]
    assert best["feasible"] and best["metrics"]["settling_time_s"] <= 1.936  # Table 5's, on the twin
    assert t["runs"] > 500 and t["limited_by"] in ("voltage", "travel", "chatter") and t["explanation"]
    scen, mid = scenario("regulator", RigConfig())
    check = simulate(Regulator(best["K"], mid), scen)
    assert check.events == [] and check.metrics["peak_voltage_v"] <= 9.0
    r = client.post("/api/autotune", json={"controller": "integral", "constraints": {"overshoot_pct": 0}})
    assert r.status_code == 422 and "overshoot_pct" in str(r.json()["detail"][0]["loc"])


def test_maps_and_auto_tune_keep_to_the_servers_cpu_budget(tmp_path):
    with running_server(tmp_path, cpu_budget_steps=200_000) as base, httpx.Client(base_url=base, timeout=60) as c:
        r = c.post("/api/explore", json=MAP8)  # 121 cells + the report's designs, 8 s each: 1.0e6 samples
        assert r.status_code == 422 and "over the limit of 2e+05 per request" in r.json()["detail"][0]["msg"]
        assert r.json()["detail"][0]["loc"] == ["body", "x"]
        small = {**MAP8, "x": {**MAP8["x"], "count": 4}, "y": {**MAP8["y"], "count": 4}}  # 16 + 3 runs
        lines, _ = stream(c, small)
        assert lines[-1]["type"] == "done" and lines[-1]["runs"] == 18  # 16 cells, Tables 7 and 8
        r = c.post("/api/autotune", json={"controller": "regulator"})
        assert r.status_code == 422 and "auto-tune is 682 twin runs" in r.json()["detail"][0]["msg"]
