"""The Plant boundary: one conformance test over both plants, and QuanserPlant on a fake board."""

from __future__ import annotations

import math
import sys
import time

import httpx
import pytest

from backend.plants import Plant, PlantError, Sample
from backend.plants.sim import SimPlant
from gantry_core.twin import RigConfig

from ..conftest import running_server
from .streams import Stream


def make_sim() -> SimPlant:
    return SimPlant(RigConfig())


def make_quanser() -> Plant:
    from backend.plants.quanser import QuanserPlant

    return QuanserPlant()


@pytest.mark.parametrize("factory", [make_sim, make_quanser], ids=["sim", "quanser"])
def test_plant_conformance(factory, fake_quanser):
    plant = factory()
    assert isinstance(plant, Plant)
    first = plant.read()
    assert isinstance(first, Sample) and first.t_s == 0.0 and first.x_m == 0.0
    for _ in range(200):
        s = plant.read()
        plant.write(3.0)
    assert s.t_s == pytest.approx(200 / plant.sample_rate_hz)  # one sample per read, written or not
    assert plant.read().x_m > 0.01  # 3 V for 0.2 s moves the cart to the right
    plant.close()
    plant.close()  # twice is safe


def test_quanser_counts_to_si_and_watchdog_armed(fake_quanser):
    from backend.plants.quanser import K_EC, K_EP, QuanserPlant

    plant = QuanserPlant(sample_rate_hz=500.0)
    board = fake_quanser.boards[-1]
    assert board.card_type == "q2_usb" and board.frequency == 500.0 and board.task_running
    assert board.watchdog_timeout_s == pytest.approx(0.1) and board.watchdog_expiration == [0.0]
    board.plant.x[:2] = [1000 * K_EC, 512 * K_EP]  # the rig moved: counts 1000 and 512
    s = plant.read()
    assert s.x_m == pytest.approx(1000 * 22.75e-6) and s.alpha_rad == pytest.approx(math.pi / 4)
    plant.write(25.0)
    assert board.analog[0] == 10.0  # clamped before it reaches the DAC
    plant.close()
    assert board.analog[0] == 0.0 and board.closed and "watchdog_stop" in board.calls
    assert board.calls.index("write_analog", 3) < board.calls.index("task_stop")  # zero volts first


def test_quanser_error_sets_zero_volts_and_raises(fake_quanser):
    from backend.plants.quanser import QuanserPlant

    plant = QuanserPlant()
    board = fake_quanser.boards[-1]
    plant.write(4.0)
    fake_quanser.fail_on = {"task_read_encoder": -1073}
    with pytest.raises(PlantError, match="-1073 while reading the encoders"):
        plant.read()
    assert board.analog[0] == 0.0 and board.closed


def test_quanser_stall_trips_the_watchdog(fake_quanser):
    from backend.plants.quanser import QuanserPlant

    plant = QuanserPlant()
    board = fake_quanser.boards[-1]
    fake_quanser.stall_after_reads = 5
    plant.write(4.0)
    with pytest.raises(PlantError, match="watchdog expired"):
        for _ in range(10):
            plant.read()
    assert board.analog[0] == 0.0


def test_missing_sdk_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    from backend.plants.quanser import QuanserPlant

    with pytest.raises(PlantError, match=r"Quanser SDK \(quanser.hardware\) is not installed"):
        QuanserPlant()


def test_sim_plant_keeps_wall_clock_time():
    import time

    plant = make_sim()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.0:
        plant.read()
        plant.write(0.0)
    assert abs(plant.lag_s) < 0.02


def test_quanser_session_through_the_server(fake_quanser, tmp_path):
    with running_server(tmp_path, backend="quanser") as base, httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "quanser"}).json()
        assert s["backend"] == "quanser"
        second = c.post("/api/sessions", json={"backend": "quanser"})
        assert second.status_code == 409 and "one operator per rig" in second.json()["detail"]
        h = {"Authorization": f"Bearer {s['operator_token']}"}
        tap = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "tap", "alpha_dot_rad_s": 1}, headers=h)
        assert tap.status_code == 422 and "by hand" in tap.json()["detail"][0]["msg"]
        op = Stream(base, s["id"], s["operator_token"])
        op.wait(lambda st: len(st.t) > 50, 5, "samples from the board")
        board = fake_quanser.boards[-1]
        assert c.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 1, "omega_rad_s": 3},
                      headers=h).status_code == 200
        op.wait(lambda st: any(abs(v) > 0.5 for v in st.v[-20:]), 3, "the motor driven")
        fake_quanser.stall_after_reads = board.reads + 10
        op.wait(lambda st: any(e["kind"] == "watchdog" for e in st.of("event")), 3, "the watchdog event")
        assert board.analog[0] == 0.0
        op.close()
        c.delete(f"/api/sessions/{s['id']}", headers=h)
        assert board.closed and board.analog[0] == 0.0


def test_server_shutdown_while_driving_the_board_leaves_it_at_zero_volts(fake_quanser, tmp_path):
    with running_server(tmp_path, backend="quanser") as base, httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "quanser"}).json()
        h = {"Authorization": f"Bearer {s['operator_token']}"}
        assert c.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 2, "omega_rad_s": 3},
                      headers=h).status_code == 200
        board = fake_quanser.boards[-1]
        deadline = time.monotonic() + 3
        while abs(board.analog[0]) < 0.5:  # the motor is driven (the REST operator is alive for 0.5 s)
            assert time.monotonic() < deadline, "the motor was never driven"
            time.sleep(0.005)
    # the with-block stopped uvicorn: its lifespan closes every session, motor off first (and had the
    # REST operator's 0.5 s of liveness run out first, that trip would have cut the motor too)
    assert board.closed and board.analog[0] == 0.0
