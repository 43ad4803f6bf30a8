"""The inverted pendulum on the rig (issue #30, part 3): a session of kind ip02_sip on the twin in lockstep with
its test (test_safety's FastTwin), its pendulum held up by the twin's hand, balanced by the courseware's LQR.

Each run is the same on every machine: the loop waits at the time the test names, and a command is vetted from
the state it is applied to, one sample later."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

from backend.rig.errors import Refused
from gantry_core.sip import balance_gains, sip_params, sip_rig

from .test_envelope import rows
from .test_safety import FastTwin, events, rig_session, run_to_event, run_until

P, RIG = sip_params(), sip_rig()
K = [float(k) for k in balance_gains(P)]


def now() -> float:
    return time.monotonic() + 30


def sip_session(alpha0_deg: float):  # type: ignore[no-untyped-def]
    plant = FastTwin(0.0, RIG, P)
    plant.hold_up(math.pi + math.radians(alpha0_deg))  # as the rig process opens a twin of kind ip02_sip
    s, sent = rig_session(plant, rig=RIG, params=P, kind="ip02_sip")
    return plant, s, sent


def up_deg(r: np.ndarray) -> np.ndarray:
    return np.degrees(np.mod(r[:, 2], 2 * np.pi) - np.pi)


def test_started_5_degrees_from_upright_it_holds_within_2_degrees_and_recovers_a_tap():
    plant, s, sent = sip_session(5.0)
    try:
        run_until(s, 0.5)
        held = s.describe()
        assert held["kind"] == "ip02_sip" and held["held_up"] and held["alpha_up_deg"] == pytest.approx(5.0, abs=0.1)
        assert held["window_m"] == pytest.approx([-0.357, 0.357]) and held["balance_window_deg"] == 10.0
        assert plant.core.x[1] == pytest.approx(math.pi + math.radians(5.0))  # still: the hand holds it
        with pytest.raises(Refused, match="holds the pendulum up"):
            s.command({"type": "regulate", "K": [40.13, -63.95, 19.30, 2.16]}, now())
        reply = s.command({"type": "balance", "K": K}, now())
        t0 = reply["t_applied_s"]
        assert any("saturation" in w for w in reply["warnings"])  # the catch from 5 deg: ~40 ms at the limit
        run_until(s, t0 + 11.0)
        engaged = s.describe()
        assert engaged["mode"] == "balance" and engaged["balance_engaged"] and not engaged["held_up"]
        reply = s.command({"type": "tap", "alpha_dot_rad_s": math.pi / 2}, now())
        t_tap = reply["t_applied_s"]
        run_until(s, t_tap + 6.0)
        assert s.state.value == "running" and s.mode == "balance"
    finally:
        s.close()
    r = rows(sent)
    up = up_deg(r)
    hold = (r[:, 0] >= t0 + 1.0) & (r[:, 0] < t0 + 11.0)
    assert np.abs(up[hold]).max() < 2.0, np.abs(up[hold]).max()  # measured 0.7 deg
    after = r[:, 0] >= t_tap
    assert 8.0 < np.abs(up[after]).max() < 14.0 and np.abs(up[r[:, 0] >= t_tap + 5.0]).max() < 1.5
    lo, hi = RIG.window_m
    assert lo < plant.x_min and plant.x_max < hi  # recovered within the window
    assert not {"fall", "x_limit", "end_stop", "stall"} & set(events(sent)), events(sent)


def test_started_25_degrees_from_upright_it_is_refused_before_any_volt():
    _, s, sent = sip_session(25.0)
    try:
        run_until(s, 0.2)
        with pytest.raises(Refused, match=r"\+25\.0 deg from upright.*within \+/-10 deg") as refused:
            s.command({"type": "balance", "K": K}, now())
        assert refused.value.status == 422
        run_until(s, s.t_s + 0.5)
        assert s.mode == "off" and s.describe()["held_up"]
    finally:
        s.close()
    assert not np.any(rows(sent)[:, 3])  # not a volt


def test_a_fall_trips_the_motor_off_with_its_event():
    plant, s, sent = sip_session(0.0)
    try:
        run_until(s, 0.1)
        s.command({"type": "balance", "K": K}, now())
        run_until(s, s.t_s + 1.0)
        plant.tap(4.0)  # no volt recovers this (the rig would refuse it as a tap: the twin's own hand here)
        event = run_to_event(s, "fall", "x_limit", within_s=3.0)
        assert s.state.value == "tripped" and "motor cut to 0 V" in event["detail"]
        run_until(s, s.t_s + 0.2)
    finally:
        s.close()
    assert "end_stop" not in events(sent)[: events(sent).index(event["kind"]) + 1]


def test_the_gantrys_session_refuses_the_sips_commands_and_the_hand_raises_only_with_the_motor_off():
    plant = FastTwin(0.3)
    s, _ = rig_session(plant)
    try:
        run_until(s, 0.1)
        with pytest.raises(Refused, match="kind 'ip02_sip'"):
            s.command({"type": "balance", "K": K}, now())
    finally:
        s.close()
    _, s, _ = sip_session(0.0)
    try:
        run_until(s, 0.1)
        s.command({"type": "balance", "K": K}, now())
        run_until(s, s.t_s + 0.5)
        with pytest.raises(Refused, match="stop first") as refused:
            s.command({"type": "raise", "alpha_deg": 3.0}, now())
        assert refused.value.status == 409
        s.command({"type": "stop"}, now())
        s.command({"type": "raise", "alpha_deg": -3.0}, now())
        run_until(s, s.t_s + 0.5)
        assert s.describe()["held_up"] and s.describe()["alpha_up_deg"] == pytest.approx(-3.0, abs=0.1)
    finally:
        s.close()


def test_on_the_board_the_balance_is_armed_until_the_student_brings_the_pendulum_up(fake_quanser, rig_priority):
    """The board double in lockstep with the SIP mounted (the cart mid-track, no weight): the balance, sent with
    the pendulum hanging, is armed (0 V, vetted from both edges of the window); brought within 10 deg of upright
    by hand it engages and holds; pushed beyond 20 deg it trips 'fall', motor off."""
    from backend.plants.quanser import QuanserPlant

    fake_quanser.faults(start_from_left_m=0.407, true_params={"M_w": 0.0, "B_eq": 4.3})
    s, sent = rig_session(QuanserPlant(), rig=RIG, params=P, kind="ip02_sip")
    board = fake_quanser.board()
    try:
        run_until(s, 0.2, 10)
        assert s.describe()["alpha_up_deg"] == pytest.approx(-180.0, abs=0.5)  # it hangs
        with pytest.raises(Refused, match="bring the pendulum up by hand"):
            s.command({"type": "raise", "alpha_deg": 3.0}, now())
        reply = s.command({"type": "balance", "K": K}, now())
        assert any(w.startswith("armed: 0 V until you bring the pendulum within +/-10 deg") for w in reply["warnings"])
        run_until(s, s.t_s + 0.5, 10)
        assert s.mode == "balance" and not s.describe()["balance_engaged"]
        assert not any(v for _, v in fake_quanser.writes()[-50:] if v), "a volt while armed"
        # the student's hand: the pendulum up to 25 deg from upright (outside the window: still 0 V), then on
        # through the window at 1.7 rad/s (the law engages as it passes 10 deg), let go at 4 deg
        board.plant.hold_up(math.pi + math.radians(25.0))
        run_until(s, s.t_s + 0.5, 10)
        assert not s.describe()["balance_engaged"] and not any(v for _, v in fake_quanser.writes()[-50:] if v)
        board.plant.hold_up(None)
        for deg in np.arange(25.0, 3.95, -0.1):  # the hand guides the pendulum (the cart free) and lets go as
            if s.controller.engaged:             # the balance takes it (holding on, it would fight the law)
                break
            board.plant.x[1], board.plant.x[3] = math.pi + math.radians(deg), 0.0
            run_until(s, s.t_s + 0.001, 10)
        told = run_to_event(s, "balance_engaged", within_s=1.0)  # the rig's own word, at the sample it engaged
        engaged_at = float(re.search(r"\(([+-][\d.]+) deg\)", told["detail"]).group(1))  # type: ignore[union-attr]
        assert 9.0 < engaged_at <= 10.0, told
        assert s.describe()["balance_engaged"], (s._last, board.plant.x, events(sent))
        t0 = s.t_s
        run_until(s, t0 + 5.0, 30)
        r = rows(sent)
        up = up_deg(r)[r[:, 0] >= t0 + 1.0]
        assert np.abs(up).max() < 2.0, np.abs(up).max()
        board.plant.x[3] += 3.0  # a shove no volt recovers
        event = run_to_event(s, "fall", "x_limit", within_s=3.0)
        assert s.state.value == "tripped" and "motor cut to 0 V" in event["detail"]
    finally:
        s.close()
    assert board.stop_ticks == 0 and "watchdog" not in events(sent), events(sent)


def test_the_hands_move_is_not_read_as_a_speed_a_balance_right_after_it_holds_where_it_engaged():
    """Found by an attack: the hand slid the cart 0.35 m and raised the pendulum in one sample; a balance sent at
    once read that jump through the velocity filters as metres per second, asked for +392 V and ran the cart
    into the right stop. The filters now start again at rest after the hand (and as it lets go)."""
    _, s, sent = sip_session(0.0)
    try:
        run_until(s, 0.1)
        s.command({"type": "raise", "alpha_deg": 0.0, "at_m": 0.3}, now())
        reply = s.command({"type": "balance", "K": K}, now())
        t0 = reply["t_applied_s"]
        run_until(s, t0 + 3.0)
        assert s.state.value == "running" and s.describe()["balance_x_ref_m"] == pytest.approx(0.3, abs=1e-4)
    finally:
        s.close()
    r = rows(sent)
    after = r[r[:, 0] >= t0]
    assert np.abs(after[:, 3]).max() < 1.0  # engaged upright at rest where it is held: next to no volts
    assert abs(after[-1, 1] - 0.3) < 0.002 and not {"bad_command", "x_limit", "end_stop"} & set(events(sent))
    assert "balance_engaged" in events(sent)


def test_the_window_of_upright_is_judged_as_the_encoder_reads_it():
    """Found by an attack: 10.000 deg was accepted (the true angle) but reads 10.02 deg, so the law never
    engaged and the pendulum fell at 0 V in mode 'balance', with no event."""
    _, s, _ = sip_session(10.0)
    try:
        run_until(s, 0.1)
        with pytest.raises(Refused, match=r"\+10\.0 deg from upright"):
            s.command({"type": "balance", "K": K}, now())
        s.command({"type": "raise", "alpha_deg": 9.9}, now())
        s.command({"type": "balance", "K": K}, now())
        run_to_event(s, "balance_engaged", within_s=0.1)
        run_until(s, s.t_s + 2.0)
        assert s.state.value == "running" and s.describe()["balance_engaged"]
    finally:
        s.close()


def test_an_armed_balance_on_a_board_is_vetted_where_it_would_engage():
    """Found by an attack: the board's armed balance was vetted from exactly 10 deg, where the law never engages
    in the prediction, so any gains passed. Now from the last count inside the window, and a prediction that
    never engages is refused."""
    from backend.rig.balance import vet_balance

    hanging = (0.0, 0.0, 0.0, 0.0)
    law, warnings = vet_balance(K, hanging, P, RIG, twin=False)
    assert pytest.approx(K) == law.K and warnings[0].startswith("armed")
    for bad in ([-k for k in K], [1.0, 1.0, 1.0, 1.0]):
        with pytest.raises(Refused, match="fall"):
            vet_balance(bad, hanging, P, RIG, twin=False)


def test_the_gantrys_laws_wait_for_the_pendulum_to_hang():
    """On the SIP's rig a sine (or any of the gantry's laws) once replaced a running balance and dropped the
    pendulum; with the pendulum up, its coasting guard modelled it hanging. Both are refused now."""
    _, s, _ = sip_session(0.0)
    try:
        run_until(s, 0.1)
        s.command({"type": "balance", "K": K}, now())
        run_until(s, s.t_s + 0.5)
        with pytest.raises(Refused, match="while the balance holds the pendulum up") as held:
            s.command({"type": "sine", "amplitude_v": 0.5, "omega_rad_s": 3.0}, now())
        assert held.value.status == 409
        s.command({"type": "stop"}, now())
        run_until(s, s.t_s + 0.05)
        with pytest.raises(Refused, match="for the pendulum hanging below the cart"):
            s.command({"type": "pulse", "voltage_v": 1.0, "duration_s": 0.1}, now())
    finally:
        s.close()
