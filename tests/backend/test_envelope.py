"""The envelope whatever the mode (issue #31, part 4): taps with the motor off, the tap limit that is reported being
the one enforced, and a centring that brings the cart back from anywhere on the track.

Each test runs the rig's own session loop in this process on the unpaced twin (test_safety's FastTwin: the same
loop, its clock as fast as the CPU allows), so seconds of the twin's time pass in a fraction of one."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from backend.rig.envelope import vet_centre
from backend.rig.errors import Refused
from gantry_core import GantryParams

from .test_safety import LEFT, MID, RIG, RIGHT, FastTwin, events, rig_session, run_to_event, run_until

LO, HI = RIG.window_m


def rows(sent) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Every sample the rig sent: t, x_c, alpha, V."""
    chunks = [np.frombuffer(m["rows"], dtype=float).reshape(-1, 4) for m in sent.messages if m.get("type") == "rows"]
    return np.concatenate(chunks) if chunks else np.zeros((0, 4))


def by_hand(s, push) -> None:  # type: ignore[no-untyped-def]
    """A push of the cart by hand, done by the loop between two samples (as the rig does its commands)."""
    s._apply(push, now())


def now() -> float:
    """A command's deadline: generous (the unpaced loop, at the rig's priority, takes most of the interpreter
    while a command is vetted beside it: on a loaded machine that took over 5 s)."""
    return time.monotonic() + 30


@pytest.mark.parametrize("to_m", [-0.04, MID], ids=["centred at -0.04", "centred mid-track"])
def test_taps_with_the_motor_off_never_reach_a_stop(to_m):
    """The issue's sequence: centre to -0.04 m, then with the motor off taps of +5, -5, +5 rad/s 0.7 s apart. Each
    is refused (beyond the limit the rig then reports) or taken; either way the cart stays inside the window."""
    plant = FastTwin(0.0)
    s, sent = rig_session(plant)
    outcomes = []
    try:
        run_until(s, 0.05)
        s.command({"type": "centre", "to_m": to_m}, now())
        run_to_event(s, "centred", within_s=30)
        assert s.mode == "off" and s.state.value == "idle"
        for tap in (5.0, -5.0, 5.0):
            try:
                reply = s.command({"type": "tap", "alpha_dot_rad_s": tap}, now())
                limit = reply["session"]["tap_limit_rad_s"]
                assert abs(tap) <= limit, (tap, limit)  # taken: within the limit the reply reports
                outcomes.append("taken")
            except Refused as exc:
                assert exc.status == 422 and "centre" in exc.message, exc.message
                limit = s.describe()["tap_limit_rad_s"]
                assert abs(tap) > limit, (tap, limit)
                stated = re.search(r"taps up to \+/-([\d.]+) rad/s", exc.message)
                assert stated and float(stated.group(1)) == pytest.approx(limit, abs=0.01), exc.message
                outcomes.append("refused")
            run_until(s, s.t_s + 0.7)
        run_until(s, s.t_s + 8.0)
    finally:
        s.close()
    assert "end_stop" not in events(sent) and "x_limit" not in events(sent), events(sent)
    assert plant.x_min >= LO and plant.x_max <= HI, (plant.x_min, plant.x_max, outcomes)
    if to_m == -0.04:  # 1 cm from the window's edge: no room for a 5 rad/s tap (it once ran into the left stop)
        assert outcomes == ["refused"] * 3
    else:  # mid-track: room for all three
        assert outcomes == ["taken"] * 3


def test_the_tap_limit_reported_is_the_one_enforced_with_the_motor_off():
    """Refused beyond the limit, taken at it, the cart inside the window after."""
    plant = FastTwin(0.0)
    s, sent = rig_session(plant)
    try:
        run_until(s, 0.05)
        s.command({"type": "centre", "to_m": -0.04}, now())
        run_to_event(s, "centred", within_s=30)
        with pytest.raises(Refused, match="taps up to"):
            s.command({"type": "tap", "alpha_dot_rad_s": 5.0}, now())
        limit = s.describe()["tap_limit_rad_s"]
        assert 0.0 < limit < 5.0
        reply = s.command({"type": "tap", "alpha_dot_rad_s": -limit}, now())
        assert reply["session"]["tap_limit_rad_s"] == limit
        run_until(s, s.t_s + 8.0)
    finally:
        s.close()
    assert plant.x_min >= LO and plant.x_max <= HI and events(sent) == ["centred"], (plant.x_min, events(sent))


def test_a_held_cart_takes_any_tap():
    """In a free swing the twin's cart is clamped: a tap swings the pendulum and cannot move the cart."""
    plant = FastTwin(-0.04)
    s, sent = rig_session(plant)
    try:
        run_until(s, 0.05)
        s.command({"type": "free_swing"}, now())
        reply = s.command({"type": "tap", "alpha_dot_rad_s": 5.0}, now())
        assert reply["session"]["tap_limit_rad_s"] == 5.0
        run_until(s, s.t_s + 2.0)
        travel = plant.x_max - plant.x_min  # before the close lets go of the cart
    finally:
        s.close()
    assert travel < 1e-9 and events(sent) == []


@pytest.mark.parametrize("x0", [-0.09, LEFT, LO - 0.001, 0.65, RIGHT],
                         ids=["x_c -0.09", "against the left stop", "just outside", "x_c +0.65",
                              "against the right stop"])
def test_centre_brings_the_cart_back_from_anywhere_on_the_track(x0):
    """From outside the window (once 409 'cannot be moved from here'): back inside slowly (under 1 V and
    12 cm/s from an end stop; a centring from the start position takes 2.4 V and 30 cm/s), the window's guard on
    again, then on to mid-track; no stop touched, no trip."""
    plant = FastTwin(x0)
    s, sent = rig_session(plant)
    try:
        run_until(s, 0.05)
        reply = s.command({"type": "centre"}, now())
        assert any("back inside" in w for w in reply["warnings"]), reply["warnings"]
        back = run_to_event(s, "back_in_window", within_s=30)
        done = run_to_event(s, "centred", within_s=30)
        x_end = plant.core.x[0]
    finally:
        s.close()
    assert events(sent) == ["back_in_window", "centred"], events(sent)
    assert abs(x_end - MID) < 0.004, x_end
    r = rows(sent)
    coming_back = r[r[:, 0] <= back["t_s"]]
    x = coming_back[:, 1]
    speed = np.abs(x[100:] - x[:-100]) / 0.1  # over 0.1 s (a sample's difference is one encoder count's noise)
    assert np.abs(coming_back[:, 3]).max() < 1.0 and speed.max() < 0.12, (np.abs(coming_back[:, 3]).max(),
                                                                            speed.max())
    assert LO < np.interp(back["t_s"], r[:, 0], r[:, 1]) < HI
    assert plant.x_min >= LEFT and plant.x_max <= RIGHT and done["t_s"] > back["t_s"]


def test_centre_near_the_edge_waits_for_a_swinging_pendulum_then_goes():
    """1 cm from the window's edge with the pendulum swinging at 3 rad/s, every law to mid-track (and the slow one
    back in) would throw the cart into the stop: 409, wait. With the motor off the swing dies down within seconds,
    and then the centring goes; the session is never stuck (once it was: 409 'cannot be moved from here' for
    good, with the cart outside the window)."""
    with pytest.raises(Refused, match="wait for the pendulum to come to rest") as refused:
        vet_centre((-0.04, 0.0, 0.0, 3.0), GantryParams(), RIG)
    assert refused.value.status == 409
    plant = FastTwin(-0.04)
    plant.core.x[3] = 3.0
    s, sent = rig_session(plant)
    try:
        with pytest.raises(Refused, match="wait for the pendulum to come to rest"):  # at t = 0: vetted from the
            s.command({"type": "centre"}, now())                                      # state above (in lockstep)
        run_until(s, s.t_s + 10.0)
        assert s.state.value == "idle" and s.mode == "off"
        s.command({"type": "centre"}, now())
        run_to_event(s, "centred", within_s=30)
        x_end = plant.core.x[0]
    finally:
        s.close()
    assert "end_stop" not in events(sent) and events(sent)[-1] == "centred", events(sent)
    assert abs(x_end - MID) < 0.004 and plant.x_min > LEFT


def test_a_law_after_the_cart_coasted_out_and_back_is_not_tripped_by_the_old_latch():
    """The window's latch is set at 0 V too (the cart coasting out of it): a law vetted from inside the window
    later must not trip on it at once."""
    plant = FastTwin(MID)
    s, sent = rig_session(plant)
    try:
        run_until(s, 0.05)
        # pushed out by hand, the motor off: in the loop's own thread, between two samples (a write from this
        # thread could land inside a step, which then wrote back the state it had read, and the push was lost)
        by_hand(s, lambda: plant.core.x.__setitem__(0, LO - 0.01))
        run_until(s, s.t_s + 0.2)
        assert s.controller.tripped  # the idle latch
        by_hand(s, lambda: plant.core.x.__setitem__(0, MID))  # and back by hand
        run_until(s, s.t_s + 0.2)
        s.command({"type": "sine", "amplitude_v": 0.5, "omega_rad_s": 3.0}, now())
        run_until(s, s.t_s + 1.0)
        assert s.state.value == "running" and s.mode == "sine"
    finally:
        s.close()
    assert "x_limit" not in events(sent), events(sent)


def test_a_tap_during_a_sine_is_held_to_the_limit_it_reports():
    """An open-loop drive: the room is worked out at the tap under the sine, reported, and enforced."""
    plant = FastTwin(MID)
    s, sent = rig_session(plant)
    try:
        run_until(s, 0.05)
        s.command({"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 3.0}, now())
        reply = s.command({"type": "tap", "alpha_dot_rad_s": 0.5}, now())
        limit = reply["session"]["tap_limit_rad_s"]
        assert 0.5 <= limit <= 5.0
        bigger = [t for t in (1.0, 2.0, 3.0, 4.0, 5.0) if t > limit]
        for tap in bigger[:1]:
            with pytest.raises(Refused, match="taps up to"):
                s.command({"type": "tap", "alpha_dot_rad_s": tap}, now())
        run_until(s, s.t_s + 6.0)
    finally:
        s.close()
    assert "end_stop" not in events(sent) and plant.x_min > LEFT and plant.x_max < RIGHT, events(sent)
