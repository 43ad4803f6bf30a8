"""The Plant boundary: one conformance test over both plants, QuanserPlant on the published-API double,
and the board driven through the server's rig process."""

from __future__ import annotations

import math
import sys
import time

import httpx
import numpy as np
import pytest

from backend.plants import Plant, PlantError, Sample
from backend.plants.sim import SimPlant
from gantry_core.twin import RigConfig

from ..conftest import INSTRUCTOR, running_server
from .conftest import driven_board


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


def test_quanser_counts_to_si_watchdog_armed_and_nan_is_zero_volts(fake_quanser):
    from backend.plants.quanser import K_EC, K_EP, QuanserPlant

    plant = QuanserPlant(sample_rate_hz=500.0)
    board = fake_quanser.board()
    assert board._key == ("q2_usb", "0") and board._wd_timeout is None  # armed by the loop's first read
    board.plant.x[:2] = [1000 * K_EC, 512 * K_EP]  # the rig moved: counts 1000 and 512
    s = plant.read()
    assert board._tasks[0].frequency == 500.0 and board._wd_timeout == pytest.approx(0.1)
    assert board._wd_state[0] == 0.0
    assert s.x_m == pytest.approx(1000 * 22.75e-6) and s.alpha_rad == pytest.approx(math.pi / 4)
    plant.write(25.0)
    assert board.analog[0] == 10.0  # clamped before it reaches the DAC
    plant.write(float("nan"))
    assert board.analog[0] == 0.0  # never -10 V
    plant.close()
    writes = fake_quanser.writes()
    assert writes[-1][1] is None and writes[-2][1] == 0.0  # 0 V, then closed
    assert board._key is None and board._tasks[0].deleted


@pytest.mark.realtime
def test_double_refuses_what_the_published_api_refuses(fake_quanser):
    hw = fake_quanser.hardware
    card = hw.HIL("q2_usb", "0")
    with pytest.raises(hw.HILError) as err:
        hw.HIL("q2_usb", "0")  # a board left open (by a crashed process, say) cannot be opened again
    assert err.value.error_code == hw.QERR_BOARD_ALREADY_OPEN and "already open" in err.value.get_error_message()
    with pytest.raises(TypeError, match="uint32"):
        card.write_analog(np.array([0], dtype=np.int64), 1, np.zeros(1))
    with pytest.raises(AttributeError):
        card.write_digital  # noqa: B018 - not in the published subset this double implements
    task = card.task_create_encoder_reader(1000, np.array([0, 1], dtype=np.uint32), 2)
    card.task_start(task, hw.Clock.HARDWARE_CLOCK_0, 1000.0, hw.HIL.INFINITE)
    time.sleep(0.05)
    buf = np.zeros(2 * 40, dtype=np.int32)
    assert card.task_read_encoder(task, 40, buf) == 40  # a late reader gets its backlog, interleaved
    card.watchdog_start(0.02)
    time.sleep(0.05)
    assert card.watchdog_reload() is False and card.watchdog_is_expired()
    with pytest.raises(hw.HILError):
        card.write_analog(np.array([0], dtype=np.uint32), 1, np.ones(1))
    card.watchdog_clear()
    assert not card.watchdog_is_expired()
    hw.HIL.close_all()
    hw.HIL("q2_usb", "0").close()  # closed boards open again


def test_quanser_error_sets_zero_volts_and_raises(fake_quanser):
    from backend.plants.quanser import QuanserPlant

    plant = QuanserPlant()
    board = fake_quanser.board()
    plant.write(4.0)
    board.faults = {"fail_on": {"task_read_encoder": -1073}}
    with pytest.raises(PlantError, match="-1073 while reading the encoders: The watchdog timer has expired"):
        plant.read()
    assert board.analog[0] == 0.0 and board._key is None


@pytest.mark.realtime
def test_quanser_stall_trips_the_watchdog(fake_quanser):
    from backend.plants.quanser import QuanserPlant

    plant = QuanserPlant()
    board = fake_quanser.board()
    plant.read()
    plant.write(4.0)
    time.sleep(0.15)  # the loop stalls for longer than the 0.1 s watchdog
    with pytest.raises(PlantError, match="watchdog expired"):
        plant.read()
    assert board.analog[0] == 0.0


def test_the_double_in_lockstep_counts_its_watchdog_and_a_stalled_host_in_its_own_time(fake_quanser):
    """The default tier's double: its clock moves only as the loop reads, so a host that sleeps between two reads
    does not expire the watchdog (the board's clock waited), and a stall the double plays (its clock going on
    without the host) expires it on the very next read, however fast or slow this machine is."""
    from backend.plants.quanser import QuanserPlant

    plant = QuanserPlant()
    board = fake_quanser.board()
    assert board.lockstep and plant.lockstep
    for _ in range(100):
        plant.read()
        plant.write(4.0)
    assert board._board_t == pytest.approx(0.099)  # 100 samples at 1 kHz, from 0
    time.sleep(0.15)  # longer than the 0.1 s watchdog, on the wall clock only
    plant.read()
    plant.write(4.0)
    assert board.analog[0] == 4.0 and not board.watchdog_is_expired()
    t = board._board_t  # commissioning's check: three timeouts of the board's own samples, not reloaded
    assert plant.watchdog_test() == {"expired": True, "reload_refused": True, "timeout_s": 0.1}
    assert board._board_t == pytest.approx(t + 0.3) and board.analog[0] == 0.0  # and it runs again
    board.faults = {"stall": True}  # the host away for 3 x the watchdog's timeout (checked every 50th sample)
    with pytest.raises(PlantError, match="watchdog expired"):
        for _ in range(50):
            plant.read()
    assert board.analog[0] == 0.0 and board._key is None


def test_missing_sdk_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    from backend.plants.quanser import QuanserPlant

    with pytest.raises(PlantError, match=r"Quanser SDK \(quanser.hardware\) is not installed"):
        QuanserPlant()


@pytest.mark.realtime
def test_sim_plant_keeps_wall_clock_time():
    plant = make_sim()
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.0:
        plant.read()
        plant.write(0.0)
    assert abs(plant.lag_s) < 0.02


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


# the operator's liveness at 3 s, not 0.5, in this file's servers: the operator beats from a thread of the process that
# also runs the server and pytest (beside two CPU hogs it was starved past 0.5 s, and the board stopped, as it must);
# the 0.5 s promise is the realtime tier's, on real processes (test_safety)
LIVENESS_S = 3.0


def test_quanser_session_through_the_server(fake_quanser, tmp_path):
    with running_server(tmp_path, backend="quanser", liveness_timeout_s=LIVENESS_S) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR).json()
        assert s["backend"] == "quanser"
        second = c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR)
        assert second.status_code == 409 and "one operator per rig" in second.json()["detail"]
        h = auth(s["operator_token"])
        tap = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "tap", "alpha_dot_rad_s": 1}, headers=h)
        assert tap.status_code == 422 and "by hand" in tap.json()["detail"][0]["msg"]
        c.delete(f"/api/sessions/{s['id']}", headers=h)
        s, op = driven_board(c, base, fake_quanser, amplitude_v=1.0)  # the board free again: a session, driven
        h = auth(s["operator_token"])
        op.wait(lambda st: any(abs(v) > 0.5 for v in st.v[-20:]), 15, "the motor driven, on the stream")
        fake_quanser.faults(stall=True)  # the host stalls: the board's own watchdog cuts the motor
        op.wait(lambda st: any(e["kind"] == "watchdog" for e in st.of("event")), 15, "the watchdog event")
        op.close()
        c.delete(f"/api/sessions/{s['id']}", headers=h)
        writes = fake_quanser.writes()
        assert writes[-1][1] is None and writes[-2][1] == 0.0  # the board ends at 0 V, closed


def test_server_shutdown_while_driving_the_board_leaves_it_at_zero_volts(fake_quanser, tmp_path):
    with running_server(tmp_path, backend="quanser", liveness_timeout_s=LIVENESS_S) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        _, op = driven_board(c, base, fake_quanser)
        op.wait(lambda st: any(abs(v) > 0.5 for v in st.v[-20:]), 15, "the motor driven, on the stream")
        op.close()
    writes = fake_quanser.writes()
    assert any(abs(v or 0) > 0.5 for _, v in writes)
    assert writes[-1][1] is None and writes[-2][1] == 0.0


# Quanser's published HIL API (shared/reference/quanser-hil-api.md, from Quanser's Python examples and hil.py)
PUBLISHED_CARD = {"open", "close", "read_encoder", "write_analog", "set_encoder_counts", "task_create_encoder_reader",
                  "task_start", "task_read_encoder", "task_stop", "task_delete", "watchdog_set_analog_expiration_state",
                  "watchdog_start", "watchdog_reload", "watchdog_stop", "watchdog_is_expired", "watchdog_clear"}
PUBLISHED_MODULE = {"HIL", "HILError", "Clock"}


def test_the_adapter_calls_only_the_published_api_and_the_double_offers_exactly_it():
    import ast
    import inspect

    from backend.plants import hil_double, quanser

    tree = ast.parse(inspect.getsource(quanser))
    on_card, on_sdk = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            base = ast.unparse(node.value)
            if base in ("self.card", "card"):
                on_card.add(node.attr)
            elif base in ("hw", "self._hw"):
                on_sdk.add(node.attr)
    assert on_card and on_card <= PUBLISHED_CARD, on_card - PUBLISHED_CARD
    assert on_sdk <= PUBLISHED_MODULE, on_sdk - PUBLISHED_MODULE
    methods = {n for n, v in vars(hil_double.HIL).items() if callable(v) and not n.startswith("_")}
    assert methods == PUBLISHED_CARD | {"close_all"}
    assert hil_double.HIL.INFINITE == -1 and hil_double.Clock.HARDWARE_CLOCK_0 == 0
    assert [hil_double.Clock.SYSTEM_CLOCK_1, hil_double.Clock.SYSTEM_CLOCK_4] == [-1, -4]
    params = inspect.signature(hil_double.HIL).parameters
    assert list(params) == ["card_type", "card_identifier"] and all(p.default is None for p in params.values())
