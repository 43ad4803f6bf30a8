"""The rough edges of the lab's parts (#27) on a real server: the sweep that works by default."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from gantry_core import GantryParams, LinearModel, coupled_mode
from gantry_core.twin import RigConfig, Scenario, SineVoltage, simulate
from gantry_core.twin.runs import auto_settle_s, log_points, sine_length_s

from ..conftest import running_server
from .test_runs import Op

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
