"""Commissioning on the board double (Quanser's published API over the twin): a real server, its rig process,
the hardware path. A healthy rig passes in under 60 s of rig time and takes laws after; each wiring fault is
caught with its own sentence, and the rig takes no law until a commissioning run passes."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from gantry_core.commission import pulse_checks, replay
from gantry_core.params import GantryParams
from gantry_core.twin import RigConfig

from ..conftest import INSTRUCTOR, running_server
from .conftest import BoardDouble

REGULATE = {"type": "regulate", "K": [40.13, -63.95, 19.30, 2.16]}


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


LOOP = "the loop keeps the board's clock"  # the loop-timing check: judged in real time, shown in lockstep


class Rig:
    """A session on the board and its operator's stream. In the default tier the board double runs in lockstep
    (tests/backend/conftest.py): no stall of this VM can expire its watchdog, so nothing here tries again."""

    def __init__(self, c: httpx.Client, base: str) -> None:
        self.c, self.base = c, base
        self.open()

    def open(self) -> None:
        from .streams import Stream

        self.s = self.c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR).json()
        self.h = auth(self.s["operator_token"])
        self.op = Stream(self.base, self.s["id"], self.s["operator_token"])

    def close(self) -> None:
        self.op.close()
        self.c.delete(f"/api/sessions/{self.s['id']}", headers=self.h)

    def command(self, cmd: dict[str, Any]) -> httpx.Response:
        return self.c.post(f"/api/sessions/{self.s['id']}/commands", json=cmd, headers=self.h)

    def commission(self) -> dict[str, Any]:
        """A commissioning run, once, to its end (done: its checks say how it went)."""
        r = self.c.post(f"/api/sessions/{self.s['id']}/runs", json={"plan": "commission"}, headers=self.h)
        assert r.status_code == 202, r.text
        deadline = time.monotonic() + 90
        while (run := self.c.get(f"/api/runs/{r.json()['id']}", headers=self.h).json())["state"] in ("queued", "running"):
            assert time.monotonic() < deadline, run
            time.sleep(0.1)
        assert run["state"] == "done", (run["state"], run["reason"])
        return run


def failed(run: dict[str, Any]) -> dict[str, str]:
    return {ch["name"]: ch["message"] for ch in run["result"]["checks"] if ch["passed"] is False}


@pytest.fixture(scope="module")
def server_q(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A server whose board has never been commissioned (a data directory of its own): only the healthy test
    passes commissioning on it, and every fault test's failing run closes the gate again."""
    with running_server(tmp_path_factory.mktemp("fresh"), backend="quanser") as base:
        yield base


@pytest.fixture
def board(fake_quanser: BoardDouble, server_q: str):  # type: ignore[no-untyped-def]
    """A session on the board (its own rig process, the double opened fresh, with this test's faults)."""
    with httpx.Client(base_url=server_q, timeout=30) as c:
        rig = Rig(c, server_q)
        try:
            yield c, rig, fake_quanser
        finally:
            rig.close()


def test_a_healthy_board_takes_no_law_until_commissioning_passes(board):
    """In lockstep: every check but the loop's timing is judged (that one is shown: the double's clock waits for
    the loop); the realtime tier's test below judges it on the wall clock."""
    c, rig, _ = board
    s, h = rig.s, rig.h
    before = c.get("/api/rig/commissioning").json()
    assert before["board"] == "q2_usb:0" and before["required"] is True and before["passed"] is not True
    for cmd in (REGULATE, {"type": "centre"}, {"type": "sine", "amplitude_v": 0.5, "omega_rad_s": 3}):
        r = c.post(f"/api/sessions/{s['id']}/commands", json=cmd, headers=h)
        assert r.status_code == 409 and "has not passed commissioning" in r.json()["detail"], (cmd, r.text)
    r = c.post(f"/api/sessions/{s['id']}/runs", json={"plan": "sine_test", "omega_rad_s": 3}, headers=h)
    if r.status_code == 202:  # the run asks the rig to centre the cart first: refused, so the run fails
        rid = r.json()["id"]
        deadline = time.monotonic() + 10
        while (run := c.get(f"/api/runs/{rid}", headers=h).json())["state"] in ("running", "queued"):
            assert time.monotonic() < deadline, run
            time.sleep(0.05)
        assert run["state"] == "failed" and "commissioning" in run["reason"]
    run = rig.commission()
    assert failed(run) == {}
    assert run["result"]["passed"] is True and run["result"]["board"] == "q2_usb:0"
    checks = {ch["name"]: ch for ch in run["result"]["checks"]}
    assert len(checks) == 7 and all(ch["passed"] is not False for ch in checks.values()), checks
    assert checks[LOOP]["passed"] is None and "not judged in lockstep" in checks[LOOP]["message"]
    assert [n for n, ch in checks.items() if ch["passed"] is None] == [LOOP]  # the watchdog's is judged
    state = c.get(f"/api/sessions/{s['id']}").json()
    assert state["commissioned"] is True and state["lockstep"] is True
    r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "centre"}, headers=h)  # closed loop: taken now
    assert r.status_code == 200, r.text
    c.post(f"/api/sessions/{s['id']}/commands", json={"type": "stop"}, headers=h)
    rec = c.get("/api/rig/commissioning").json()
    assert rec["passed"] is True and rec["run_id"] == run["id"] and len(rec["checks"]) == 7
    # the record stays with the rig: a new session on it takes laws at once
    rig.close()
    rig.open()
    assert c.get(f"/api/sessions/{rig.s['id']}").json()["commissioned"] is True


@pytest.mark.realtime
def test_a_healthy_board_commissions_in_under_60_s_with_its_loop_on_the_boards_wall_clock(board):
    """The realtime tier: the double's clock is the wall's, and the loop's timing is judged (on a quiet machine:
    a VM that stalls the loop for 100 ms expires the board's watchdog, as it must)."""
    c, rig, _ = board
    run = rig.commission()
    checks = {ch["name"]: ch for ch in run["result"]["checks"]}
    assert failed(run) == {} and run["result"]["passed"] is True
    assert checks[LOOP]["passed"] is True, checks[LOOP]
    assert run["result"]["rig_time_s"] < 60
    assert c.get(f"/api/sessions/{rig.s['id']}").json()["lockstep"] is False


FAULTS = [
    ({"motor_sign": -1}, "positive volts move the cart towards +x", "the motor runs backwards"),
    ({"cart_encoder_sign": -1}, "positive volts move the cart towards +x", "the cart's encoder counts the other way"),
    ({"pendulum_encoder_sign": -1}, "positive volts move the cart towards +x", "the pendulum's encoder counts the other"),
    ({"cart_counts_scale": 2.0}, "the cart's counts per metre and the motor's force", "its counts per metre are off"),
    ({"amplifier_gain": 0.5}, "the cart's counts per metre and the motor's force", "the amplifier's gain is not 1"),
    ({"pendulum_offset_deg": 2.0}, "pendulum at rest", "it was not hanging still when its counts were zeroed"),
    ({"stuck_encoder": "cart"}, "both encoders respond to the pulse", "the cart encoder is stuck or unplugged"),
    ({"motor_disconnected": True}, "both encoders respond to the pulse", "neither encoder saw the pulse"),
    ({"missed_samples": 0.03}, "the loop keeps the board's clock", "fell more than 5 ms behind the board's clock"),
]
# the loop's timing is judged on the wall clock only (in lockstep it is shown): that fault is of the realtime tier
FAULT_CASES = [pytest.param(*f, id=next(iter(f[0])), marks=[pytest.mark.realtime] if f[1] == LOOP else [])
               for f in FAULTS]


@pytest.mark.parametrize(("fault", "check", "words"), FAULT_CASES)
def test_each_fault_is_caught_with_its_own_sentence_and_the_rig_takes_no_law(board, fault, check, words):
    _, rig, double = board
    double.faults(**fault)
    run = rig.commission()
    assert run["result"]["passed"] is False
    assert list(failed(run)) == [check], "\n".join(f"{k}: {v}" for k, v in failed(run).items())
    assert words in failed(run)[check]
    r = rig.command(REGULATE)
    assert r.status_code == 409 and "commissioning" in r.json()["detail"]


def test_a_reversed_motor_passes_once_the_configuration_says_so(fake_quanser, tmp_path, monkeypatch):
    """The fix the message names works: GANTRY_QUANSER_MOTOR_SIGN=-1 with the leads still reversed."""
    fake_quanser.faults(motor_sign=-1)
    with running_server(tmp_path / "fixed", backend="quanser", quanser_motor_sign=-1) as base, \
            httpx.Client(base_url=base, timeout=30) as c:
        rig = Rig(c, base)
        try:
            run = rig.commission()
            assert failed(run) == {} and run["result"]["passed"] is True
        finally:
            rig.close()


def test_the_checks_read_each_faults_signature_from_the_twin_replay():
    """gantry_core alone: the replay of a 1 V pulse, mirrored or scaled as each fault would, is judged so."""
    rig, n = RigConfig(), 5000
    v = np.zeros(n)
    v[:150] = 1.0
    t = np.arange(n) / rig.sample_rate_hz
    pred = replay(v, [0, 0, 0, 0], GantryParams(), rig)
    assert np.ptp(pred[:, 0]) == pytest.approx(0.02, rel=0.3)  # about 2 cm: room on either side of the start
    verdict = {"healthy": (pred[:, 0], pred[:, 1]), "motor": (-pred[:, 0], -pred[:, 1]),
               "cart": (-pred[:, 0], pred[:, 1]), "scale": (2 * pred[:, 0], pred[:, 1])}
    got = {k: [ch.passed for ch in pulse_checks(t, x, a, pred, 0.15)] for k, (x, a) in verdict.items()}
    assert got == {"healthy": [True] * 4, "motor": [True, False, True, True], "cart": [True, False, True, True],
                   "scale": [True, True, False, True]}
    half = replay(0.5 * v, [0, 0, 0, 0], GantryParams(), rig)  # an amplifier at gain 0.5: both halve
    assert [ch.passed for ch in pulse_checks(t, half[:, 0], half[:, 1], pred, 0.15)] == [True, True, False, True]


def test_the_loop_timing_is_judged_on_a_board_and_only_shown_on_the_twin():
    from gantry_core.commission import late_check

    assert late_check(119, 12_000, 12).passed is True  # 0.99 %: a VM's stall or two
    assert late_check(121, 12_000, 12).passed is False  # 1.01 %
    shown = late_check(400, 12_000, 3, twin=True)  # one 100 ms stall of a twin run at 4x real time
    assert shown.passed is None and "400 of 12000" in shown.message
