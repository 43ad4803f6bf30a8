"""The rig process's safety, attacked as an outsider and a clumsy user would: each finding of the safety issue.

The tap sweep runs the rig's own session loop in this process on a twin whose clock runs as fast as the CPU
allows (the loop is the same code; only the pacing differs) and, in real time, on the Quanser double.
"""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect as ws_connect

from backend.clock import REAL
from backend.plants.sim import SimPlant
from backend.rig.errors import Refused
from backend.rig.loop import RigSession, ServerWatch
from backend.rig.outbox import Outbox
from gantry_core import GantryParams
from gantry_core.twin import DigitalController, Regulator, RigConfig

from ..conftest import cli_env, running_server, warm
from .conftest import driven_board
from .streams import Stream, stored_whole

K5 = [40.13189, -63.95054, 19.30092, 2.16577]
K8 = [112.42403, -28.21741, 31.30202, 8.97255, -134.13227]
TAPS = [0.5, 1.0, math.pi / 2, 2.0, 3.0, 4.0, 5.0]
RIG = RigConfig()
LEFT, RIGHT = RIG.stops_m
MID = 0.5 * sum(RIG.window_m)
COMMAND = Path(sys.executable).with_name("gantry-lab")
FAKE_SDK = Path(__file__).parent / "fake_sdk"


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


class Sent:
    """Stands in for the rig's channel to the server: keeps what the rig sends."""

    def __init__(self) -> None:
        self.messages: list[dict] = []

    def send(self, msg: dict) -> None:
        self.messages.append(msg)


class FastTwin(SimPlant):
    """The twin plant in lockstep with its test, recording the true cart position.

    Its loop runs as fast as the CPU allows up to the time ``run_until`` names, and waits there; a command the
    test sends while it waits is taken at the next sample. So a command is vetted from the state it is applied
    one sample later, whatever this machine's load (free-running at 1000x, a vetting of 20 ms let seconds of
    the twin's time pass before its law was applied: CI saw a centring vetted on a swing that had turned)."""

    def __init__(self, x0: float, rig: RigConfig = RIG, params: GantryParams | None = None) -> None:
        super().__init__(rig, params or GantryParams(), clock=lambda: 1e6 * time.monotonic())  # never sleeps
        self.core.x[0] = x0
        self.x_min = self.x_max = x0
        self.until = 0.0  # the loop makes samples up to this time (s), then waits for the test
        self.session: RigSession | None = None

    def _may_go(self) -> bool:
        s = self.session
        return s is not None and (self.core.t_s < self.until - 1e-9 or not s._commands.empty() or s._stop.is_set())

    def read(self):  # type: ignore[no-untyped-def]
        while not self._may_go():
            time.sleep(0.0002)
        s = super().read()
        self.x_min, self.x_max = min(self.x_min, self.core.x[0]), max(self.x_max, self.core.x[0])
        return s


class LoopClock:
    """The session's own clock (its samples' time) as the liveness's: an operator's silence, a lease, counted
    in the loop's time, so an unpaced twin or a board double in lockstep lapses them exactly, in milliseconds."""

    def __init__(self) -> None:
        self.session: RigSession | None = None

    def now(self) -> float:
        return self.session.t_s if self.session is not None else 0.0

    def wall(self) -> float:
        return self.now()

    async def sleep(self, seconds: float) -> None:
        raise NotImplementedError("the loop's clock is only read")


def rig_session(plant, liveness_s: float = 1e9, clock: LoopClock | None = None,  # type: ignore[no-untyped-def]
                rig: RigConfig = RIG, params: GantryParams | None = None, kind: str = "ip02_spg"):
    sent = Sent()
    out = Outbox(sent)
    s = RigSession("t", plant, rig, params or GantryParams(), out, ServerWatch(1e9, clock=clock or REAL), 25.0,
                   liveness_s, clock=clock or REAL, kind=kind)
    if clock is not None:
        clock.session = s
    if isinstance(plant, FastTwin):
        plant.session = s
    s.commissioned = True  # a board that passed commissioning (test_commissioning.py tests the gate)
    close = s.close

    def close_all() -> None:  # the outbox's sender thread too, or every test leaves one behind
        close()
        out.close()
    s.close = close_all  # type: ignore[method-assign]
    return s, sent


def run_until(s: RigSession, t_s: float, timeout_s: float = 60.0) -> None:
    """The loop's clock at t_s or later (a FastTwin's loop then waits there)."""
    if isinstance(s.plant, FastTwin):
        s.plant.until = max(s.plant.until, t_s)
    deadline = time.monotonic() + timeout_s
    while s.t_s < t_s - 1e-9:
        assert time.monotonic() < deadline, f"the loop did not reach t = {t_s} s"
        time.sleep(0.001)


def run_to_event(s: RigSession, *kinds: str, within_s: float) -> dict:
    """A FastTwin's loop run, 50 ms of its time at a time, to the first event of one of these kinds the session
    recorded (in the loop, so the stop is the same on every run), within_s of its time at most."""
    t_end = s.t_s + within_s
    while True:
        found = next((e for e in list(s.events) if e["kind"] in kinds), None)
        if found is not None:
            return found
        assert s.t_s < t_end, (f"no {' or '.join(kinds)} event in {within_s:g} s of the loop", list(s.events))
        run_until(s, s.t_s + 0.05)


def events(sent: Sent) -> list[str]:
    return [m["kind"] for m in sent.messages if m.get("type") == "event"]


def wait_event(sent: Sent, *kinds: str, timeout_s: float) -> dict:
    """The first event of one of these kinds the rig sent, waiting up to timeout_s for it."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = next((m for m in list(sent.messages) if m.get("type") == "event" and m["kind"] in kinds), None)
        if found is not None:
            return found
        assert time.monotonic() < deadline, (f"no {' or '.join(kinds)} event in {timeout_s:g} s", events(sent))
        time.sleep(0.01)


@pytest.mark.parametrize("start", [0.0, MID], ids=["start position", "mid-track"])
@pytest.mark.parametrize("law", ["table 5", "table 8"])
def test_tap_sweep_on_the_twin_never_reaches_a_stop(law, start):
    outcomes = []
    for tap in [-t for t in TAPS] + TAPS:
        plant = FastTwin(start)
        s, sent = rig_session(plant)
        try:
            run_until(s, 0.05)
            cmd = {"type": "regulate", "K": K5} if law == "table 5" else {"type": "track", "K": K8, "target_m": start}
            try:
                s.command(cmd, time.monotonic() + 5)
                run_until(s, s.t_s + 0.5)
                s.command({"type": "tap", "alpha_dot_rad_s": tap}, time.monotonic() + 5)
                outcome = "ran"
            except Refused as exc:
                assert exc.status == 422 and "centre" in exc.message  # refused, with the way out
                outcome = "refused"
            run_until(s, s.t_s + 8.0)
        finally:
            s.close()
        assert plant.x_min > LEFT + 0.01 and plant.x_max < RIGHT - 0.01, (tap, plant.x_min, plant.x_max, events(sent))
        assert "end_stop" not in events(sent) and "stall" not in events(sent)
        outcomes.append((round(tap, 2), outcome, "x_limit" in events(sent)))
    if start == MID and law == "table 5":  # the lab's tap is always possible from mid-track
        assert all(o == "ran" for t, o, _ in outcomes if abs(t) <= math.pi / 2 + 0.01), outcomes
    if start == 0.0 and law == "table 5":  # from the start position the regulator itself is refused
        assert all(o == "refused" for _, o, _ in outcomes), outcomes


def on_the_board(fake_quanser, scenario, liveness_s: float = 1e9, clock=None):  # type: ignore[no-untyped-def]
    """scenario(session, sent, board) on a fresh board session. The double runs in lockstep (conftest): no stall
    of this VM expires its watchdog, so a watchdog event here is a bug, and the scenario runs once."""
    from backend.plants.quanser import QuanserPlant

    s, sent = rig_session(QuanserPlant(), liveness_s, clock)
    try:
        out = scenario(s, sent, fake_quanser.board())
    finally:
        s.close()
    assert "watchdog" not in events(sent), events(sent)
    return out, sent


@pytest.mark.parametrize(("law", "tap"), [("table 5", -5.0), ("table 5", -math.pi / 2), ("table 5", 5.0),
                                          ("table 8", -5.0)], ids=["K5 -5", "K5 -pi/2", "K5 +5", "K8 -5"])
def test_hand_taps_on_the_board_double_never_reach_a_stop(fake_quanser, rig_priority, law, tap):
    """On a board nothing vets a hand tap: the travel window and its coasting guard must stop the cart in time."""

    def scenario(s, sent, board):  # type: ignore[no-untyped-def]
        run_until(s, 0.2, 10)
        if law == "table 5":
            with pytest.raises(Refused, match="room"):  # from the start position: no room for the lab's tap
                s.command({"type": "regulate", "K": K5}, time.monotonic() + 5)
            s.command({"type": "centre"}, time.monotonic() + 5)
            wait_event(sent, "centred", timeout_s=15)
        cmd = {"type": "regulate", "K": K5} if law == "table 5" else {"type": "track", "K": K8, "target_m": 0.0}
        s.command(cmd, time.monotonic() + 5)
        run_until(s, s.t_s + 0.5, 10)
        board.x_range[:] = [board.plant.x[0], board.plant.x[0]]
        board.plant.tap(tap)  # a student's finger
        run_until(s, s.t_s + 3.0, 20)  # the double keeps the cart's true range, tick by tick
        return board, *board.x_range

    (board, x_min, x_max), sent = on_the_board(fake_quanser, scenario)
    assert board.stop_ticks == 0, events(sent)
    assert x_min > LEFT + 0.005 and x_max < RIGHT - 0.005, (x_min, x_max, events(sent))
    assert fake_quanser.writes()[-2][1] == 0.0


def test_a_stop_sensed_from_the_encoders_trips_the_board(fake_quanser, rig_priority):
    """An encoder wired the other way: the law drives the real cart into the left stop while the counts say the
    cart is inside the window. Nothing on a board reports the stop; the stalled encoders under voltage do."""
    fake_quanser.faults(cart_encoder_sign=-1)

    def scenario(s, sent, board):  # type: ignore[no-untyped-def]
        run_until(s, 0.2, 10)
        s.command({"type": "track", "K": K8, "target_m": 0.3}, time.monotonic() + 5)  # the cart runs left instead
        wait_event(sent, "stall", "x_limit", timeout_s=10)
        run_until(s, s.t_s + 0.5, 5)
        return board

    board, sent = on_the_board(fake_quanser, scenario)
    kinds = events(sent)
    assert "stall" in kinds or "x_limit" in kinds, kinds
    pushes = [v for _, v in fake_quanser.writes() if v is not None]
    on_stop = board.stop_ticks  # samples the cart spent pinned against a stop with the motor pushing
    assert on_stop < 200, (on_stop, kinds)  # the board path sat there for 126+ samples at 4.9 V, unnoticed
    assert pushes[-1] == 0.0


def test_after_the_boards_watchdog_the_session_says_to_open_a_new_one(fake_quanser):
    """A stalled host: the board's watchdog cuts the motor and the board is closed. A reset cannot bring that
    loop back, and says so at once (not 'the loop did not take the command in time'); a stop is still a yes."""
    from backend.plants.quanser import QuanserPlant

    s, sent = rig_session(QuanserPlant())
    try:
        run_until(s, 0.1, 10)
        s.command({"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 3.0}, time.monotonic() + 5)
        fake_quanser.faults(stall=True)  # the host stops reading and reloading for 3 x the watchdog's 100 ms
        wait_event(sent, "watchdog", timeout_s=5)
        t0 = time.monotonic()
        with pytest.raises(Refused, match=r"the control loop has ended \(the board's watchdog expired.*close this "
                                          r"session and open a new one") as refused:
            s.command({"type": "reset"}, time.monotonic() + 1.5)
        assert refused.value.status == 409 and time.monotonic() - t0 < 1.0  # refused, not left to its 1.5 s deadline
        assert s.command({"type": "stop"}, time.monotonic() + 1.5)["accepted"] == "stop"
    finally:
        s.close()
    assert fake_quanser.writes()[-2][1] == 0.0


def test_a_non_finite_law_never_puts_a_volt_on_the_motor():
    c = DigitalController(RIG, Regulator((1.0, 0.0, 0.0, 0.0)))
    c._ctrl[6] = float("nan")  # a broken law (gains are validated on the way in; this is the last line)
    v_cmd, v = c.step(0.01, 0.0, 0.0)
    assert math.isnan(v_cmd) and v == 0.0 and c.tripped and c.trip_kind == "bad_command"
    c2 = DigitalController(RIG, Regulator((1e5, 0.0, 0.0, 0.0)))
    assert c2.step(0.02, 0.0, 0.0)[1] == 0.0 and c2.trip_kind == "bad_command"  # 2 kV asked: absurd


def test_a_command_the_loop_did_not_take_in_time_is_never_run_later():
    plant = FastTwin(MID)
    gate = threading.Event()
    gate.set()
    read = plant.read
    stalled = threading.Event()

    def stalled_read():  # type: ignore[no-untyped-def]
        if not gate.is_set():
            stalled.set()
        gate.wait()
        return read()

    plant.read = stalled_read  # type: ignore[method-assign]
    s, _ = rig_session(plant)
    try:
        run_until(s, 0.05)
        gate.clear()  # the loop stalls (a stalled disk once did this) at its next read
        plant.until = s.t_s + 0.0005  # one sample more; the loop's next read stalls
        assert stalled.wait(10)
        with pytest.raises(Refused, match="not run"):
            s.command({"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 3.0}, time.monotonic() + 0.3)
        gate.set()
        run_until(s, s.t_s + 1.0)
        assert s.mode == "off" and s.state.value == "idle"
    finally:
        gate.set()
        s.close()


@pytest.mark.parametrize("backend", ["sim", "quanser"])
def test_a_lease_excuses_an_absent_operator_on_the_twin_only(request, backend):
    """An unattended run's lease (the server standing in for the operator, on a loaded machine) holds on the
    twin for as long as it says, then lapses (and the twin holds for its operator, backend.rig.hold); on the board
    the rig ignores it: a real motor needs its operator, and it trips."""

    def scenario(s, sent, board=None):  # type: ignore[no-untyped-def]
        run_until(s, 0.2, 10)
        done = threading.Event()

        def operator() -> None:  # the operator's heartbeats while the sine is asked for (it is checked first)
            while not done.is_set():
                s.operator_beat()
                time.sleep(0.01)

        beats = threading.Thread(target=operator)
        beats.start()
        try:
            s.command({"type": "sine", "amplitude_v": 0.5, "omega_rad_s": 3.0}, time.monotonic() + 5)
        finally:
            done.set()
            beats.join()
        s.operator_beat(lease_s=1.5)  # the operator's last sign, with a lease
        t_lease = s.live.last_s  # in the loop's clock
        return t_lease, wait_event(sent, "operator_lost", "held", timeout_s=5)

    if backend == "quanser":
        request.getfixturevalue("rig_priority")
        fake = request.getfixturevalue("fake_quanser")
        # the double in lockstep at 2x real time (the loop's clock, 0.5 s of it, stands 250 ms of a beat's delay)
        request.getfixturevalue("monkeypatch").setenv("GANTRY_HIL_DOUBLE_SPEED", "2")
        (t_lease, lost), _ = on_the_board(fake, scenario, liveness_s=0.5, clock=LoopClock())
    else:
        s, sent = rig_session(SimPlant(RIG, GantryParams(), speed=2.0), liveness_s=0.5, clock=LoopClock())
        try:
            t_lease, lost = scenario(s, sent)
        finally:
            s.close()
    after = lost["t_s"] - t_lease
    # in the loop's clock: the first sample past the lease (or the liveness), to the sample
    assert lost["kind"] == ("held" if backend == "sim" else "operator_lost")
    if backend == "sim":
        assert 1.5 - 1e-6 < after <= 1.5 + 0.002, after  # the lease, not the 0.5 s liveness, then at once
    else:
        assert 0.5 - 1e-6 < after <= 0.5 + 0.002, after  # no lease on a board: the operator's 0.5 s
    assert "no sign of the operator" in lost["detail"]


# ---- through a real server -------------------------------------------------------------------


@pytest.fixture
def session(client: httpx.Client, server: str):
    s = client.post("/api/sessions", json={"backend": "sim"}).json()
    s["stream"] = Stream(server, s["id"], s["operator_token"])
    s["stream"].wait(lambda st: len(st.t) > 20, 10, "samples")
    s["cmd"] = lambda body: client.post(f"/api/sessions/{s['id']}/commands", json=body,
                                        headers=auth(s["operator_token"]))
    yield s
    s["stream"].close()
    client.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))


@pytest.mark.parametrize("overrides", [{"B_eq": 5000}, {"K_t": 1e-5}, {"M_p": 0.001}], ids=str)
def test_a_clients_model_cannot_move_the_envelope(client, server, overrides):
    s = client.post("/api/sessions", json={"model": {"overrides": overrides}}).json()
    h = auth(s["operator_token"])
    st = Stream(server, s["id"], s["operator_token"])
    try:
        r = client.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 10, "omega_rad_s": 1},
                        headers=h)
        assert r.status_code == 422 and "travel" in r.json()["detail"][0]["msg"]  # as on the rig's own model
        far = client.post(f"/api/sessions/{s['id']}/commands", json={"type": "track", "K": K8, "target_m": -0.3},
                          headers=h)
        assert far.status_code == 422 and far.json()["detail"][0]["loc"] == ["body", "target_m"]
        assert s["session"]["window_m"] == pytest.approx(list(RIG.window_m))
    finally:
        st.close()
        client.delete(f"/api/sessions/{s['id']}", headers=h)


@pytest.mark.parametrize("K", [[1e300] * 4, [5e5, 0, 0, 0], [0, 0, 0, 500.0]], ids=["1e300", "K_x", "K_alphadot"])
def test_absurd_gains_are_refused_naming_the_bound(session, K):
    r = session["cmd"]({"type": "regulate", "K": K})
    assert r.status_code == 422
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "K"] and "one encoder count" in d["msg"]
    assert session["stream"].v[-1] == 0.0


def test_nan_gains_cannot_even_be_sent(session, client):
    r = client.post(f"/api/sessions/{session['id']}/commands", content=b'{"type": "regulate", "K": [NaN, 0, 0, 0]}',
                    headers={**auth(session["operator_token"]), "content-type": "application/json"})
    assert r.status_code == 422
    assert session["stream"].v[-1] == 0.0


@pytest.mark.realtime
def test_a_frozen_operator_holds_the_twin_within_0_6_s(client, server):
    """The twin holds (its clock stops) for a frozen operator; a board stops its motor as fast
    (test_lab_edges.py, on the HIL double)."""
    s = client.post("/api/sessions", json={}).json()
    url = server.replace("http", "ws", 1) + f"/api/sessions/{s['id']}/stream"
    op = subprocess.Popen([sys.executable, str(Path(__file__).with_name("operator_client.py")), url,
                           s["operator_token"]], stdout=subprocess.PIPE, text=True)
    obs = Stream(server, s["id"])
    try:
        assert op.stdout is not None and op.stdout.readline().strip() == "ready"
        r = client.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 2, "omega_rad_s": 3},
                        headers=auth(s["operator_token"]))
        assert r.status_code == 200, r.text
        time.sleep(1.5)  # driven, with the operator alive (its heartbeats every 0.2 s)
        assert not any(e["kind"] == "operator_lost" for e in obs.of("event"))
        obs.wait(lambda st: abs(st.v[-1]) > 0.5, 3, "the motor driven")
        t_freeze = obs.t[-1]
        op.send_signal(signal.SIGSTOP)  # a page that hangs, a laptop that sleeps: its socket stays open
        obs.wait(lambda st: any(e["kind"] == "held" for e in st.of("event")), 3, "held")
        lost = next(e for e in obs.of("event") if e["kind"] == "held")
        assert lost["t_s"] - t_freeze <= 0.6 + 0.05, (lost, t_freeze)  # + the observer's last-frame age (40 ms)
        time.sleep(0.3)
        assert obs.t[-1] <= lost["t_s"] + 1e-9, "the twin's clock stopped: no sample after the hold"
    finally:
        op.send_signal(signal.SIGCONT)
        op.kill()
        op.wait()
        if op.stdout:
            op.stdout.close()
        obs.close()
        client.delete(f"/api/sessions/{s['id']}", headers=auth(s["operator_token"]))


def _serve(tmp_path: Path, *args: str, env: dict[str, str] | None = None) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen([str(COMMAND), "serve", "--port", "0", "--data-dir", str(tmp_path / "data"), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=cli_env(**(env or {})))
    assert proc.stdout is not None
    m = re.search(r"http://127\.0\.0\.1:(\d+)/", proc.stdout.readline())
    assert m
    base = f"http://127.0.0.1:{m.group(1)}"
    threading.Thread(target=proc.stdout.read, daemon=True).start()  # keep the pipe drained
    warm(base)  # a board's loop must not start beside the rigs' imports
    return proc, base


@pytest.mark.realtime
@pytest.mark.parametrize("how", ["killed", "frozen"])
def test_a_dead_or_frozen_web_server_leaves_the_board_at_0v_within_100_ms(fake_quanser, tmp_path, how):
    env = {**os.environ, "PYTHONPATH": str(FAKE_SDK)}
    proc, base = _serve(tmp_path, "--backend", "quanser", env=env)
    try:
        with httpx.Client(base_url=base, timeout=30) as c:
            _, st = driven_board(c, base, fake_quanser)
        t_gone = time.monotonic()
        proc.send_signal(signal.SIGKILL if how == "killed" else signal.SIGSTOP)
        deadline = time.monotonic() + 3
        while True:
            writes = fake_quanser.writes()
            # the board at 0 V from then on: the rig's own 0 V, or the board's watchdog cutting the outputs
            # (logged at its deadline: a stalled host cannot delay the board's timer)
            last_live = max(i for i, (_, v) in enumerate(writes) if v not in (0.0, None))
            zero = writes[last_live + 1][0] if last_live + 1 < len(writes) else None
            if zero is not None:
                break
            assert time.monotonic() < deadline, "the rig never wrote 0 V"
            time.sleep(0.01)
        assert zero - t_gone <= 0.100, f"0 V {1000 * (zero - t_gone):.0f} ms after the server was {how}"
        time.sleep(0.3)
        assert all(v in (0.0, None) for t, v in fake_quanser.writes() if t > zero)  # and it stays off
        if how == "killed":
            deadline = time.monotonic() + 5  # the rig process closes its board and exits by itself
            while fake_quanser.writes()[-1][1] is not None:
                assert time.monotonic() < deadline, "the rig process did not close the board"
                time.sleep(0.05)
        st.close()
    finally:
        proc.send_signal(signal.SIGCONT)
        proc.kill()
        proc.communicate(timeout=10)  # and close its pipe, or the garbage collector warns later
        proc.wait()


@pytest.mark.realtime
def test_a_locked_database_never_stalls_the_loop_and_shows_as_a_gap(tmp_path):
    # a 1 s buffer (25 chunks of 40 ms) and a 6 s lock: the same story as a 4 s buffer and a 15 s lock, in half the time
    with running_server(tmp_path, storage_buffer_chunks=25) as base, httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={}).json()
        h = auth(s["operator_token"])
        st = Stream(base, s["id"], s["operator_token"])
        try:
            c.post(f"/api/sessions/{s['id']}/commands", json={"type": "release", "alpha0_deg": 10}, headers=h)
            r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "record", "label": "locked", "duration_s": 10},
                       headers=h)
            assert r.status_code == 200
            time.sleep(1.5)
            other = sqlite3.connect(tmp_path / "gantry.sqlite3", timeout=1)
            other.execute("BEGIN EXCLUSIVE")  # another program holds the database for 6 s
            lags = []
            t_lock = time.monotonic()
            while time.monotonic() - t_lock < 6:
                lags.append(c.get(f"/api/sessions/{s['id']}").json()["lag_s"])
                stop = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "stop"}, headers=h)
                assert stop.status_code == 200  # commands are answered, and truthfully
                time.sleep(0.5)
            other.rollback()
            other.close()
            assert max(lags) < 0.05, max(lags)  # the loop kept real time throughout
            st.wait(lambda x: any(m["state"] == "stopped" for m in x.of("recording")), 15, "the recording's end")
            time.sleep(1.5)
            rec = c.get("/api/recordings", params={"session_id": s["id"]}).json()[0]
            assert rec["gaps"], rec  # the 1 s buffer overflowed: the lost part is marked, not hidden
            lost = sum(b - a for a, b in rec["gaps"])
            assert 3.0 < lost < 6.0, rec["gaps"]  # the lock's 6 s less what the buffer held
            data = c.get(f"/api/recordings/{rec['id']}").json()
            assert abs(len(data["t_s"]) - (10.0 - lost) * 1000) < 200
            assert c.get(f"/api/sessions/{s['id']}").json()["state"] in ("idle", "running")  # alive
        finally:
            st.close()


def test_idle_sessions_store_nothing(tmp_path):
    # the twin at 4x: its 3 s of samples in under a second of the wall's (what is stored is the same at any speed)
    with running_server(tmp_path, twin_speed=4.0) as base, httpx.Client(base_url=base, timeout=30) as c:
        s = c.post("/api/sessions", json={}).json()
        st = Stream(base, s["id"], s["operator_token"])
        st.wait(lambda x: x.t and x.t[-1] > 3.0, 10, "3 s of samples")
        st.close()
        time.sleep(1.0)
        n = sqlite3.connect(tmp_path / "gantry.sqlite3").execute("SELECT COUNT(*) FROM samples").fetchone()[0]
        assert n == 0
        h = auth(s["operator_token"])
        c.post(f"/api/sessions/{s['id']}/commands", json={"type": "record", "label": "a", "duration_s": 0.5}, headers=h)
        time.sleep(1.0)
        r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "record", "label": "last 2 s", "duration_s": 0.5,
                                                              "pre_s": 2.0}, headers=h)
        assert r.status_code == 200
        rec = c.get("/api/recordings", params={"session_id": s["id"]}).json()[-1]
        assert rec["label"] == "last 2 s"
        data = stored_whole(c, rec["id"])
        assert abs(len(data["t_s"]) - 2500) <= 45  # the 2 s before the command came from the rolling window
        assert np.all(np.diff(data["t_s"]) > 0)  # reaching back over recording "a" stores no sample twice


# ---- web hardening ---------------------------------------------------------------------------


def test_foreign_origins_and_hosts_are_refused(client, server, session):
    evil = {"Origin": "http://evil.example"}
    assert client.post("/api/sessions", json={}, headers=evil).status_code == 403
    assert client.post("/api/sessions/x/commands", json={"type": "stop"}, headers=evil).status_code == 403
    assert client.get("/api/health", headers=evil).status_code == 200  # reading is not state-changing
    assert client.get("/api/health", headers={"Host": "evil.example"}).status_code == 403  # DNS rebinding
    same = {"Origin": server}
    assert client.post("/api/poles/from-spec", json={"overshoot_pct": 5, "settling_time_s": 2.2},
                       headers=same).status_code == 200
    url = server.replace("http", "ws", 1) + f"/api/sessions/{session['id']}/stream"
    with pytest.raises(InvalidStatus, match="403"):  # a page on another site cannot open a stream
        ws_connect(url, origin="http://evil.example", open_timeout=5)
    with ws_connect(url, origin=server, open_timeout=5) as ws:  # the dashboard's own page can
        assert '"hello"' in ws.recv(timeout=5)


def test_tokens_are_never_in_urls_and_any_text_is_a_clean_403(client, session):
    url = f"/api/sessions/{session['id']}/commands"
    for bad in ("Bearer wrong", "Bearer \u00e9t\u00e9", "Bearer " + "x" * 5000, "Basic abc"):
        r = client.post(url, json={"type": "stop"}, headers={"Authorization": bad.encode("utf-8")})  # type: ignore[dict-item]
        assert r.status_code in (401, 403), (bad[:20], r.status_code)
    import logging

    from backend.web.guard import ScrubTokens

    rec = logging.LogRecord("uvicorn.access", logging.INFO, "", 0, '%s - "%s %s HTTP/%s" %d', (
        "127.0.0.1", "GET", "/api/sessions/x/stream?token=s3cret&a=1", "1.1", 101), None)
    ScrubTokens().filter(rec)
    assert "s3cret" not in rec.getMessage() and "token=***" in rec.getMessage()


def test_a_huge_body_is_refused_before_it_is_read(server):
    host, port = server.split("//")[1].split(":")
    with socket.create_connection((host, int(port)), timeout=5) as sock:
        sock.sendall(b"POST /api/simulate/batch HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 226492416\r\n\r\n{\"designs\": [")
        reply = sock.recv(4096).decode()
    assert reply.startswith("HTTP/1.1 413"), reply[:80]
    with httpx.Client(base_url=server) as c:  # a chunked body with no length: counted as it arrives
        r = c.post("/api/simulate/batch", content=(b"x" * 65536 for _ in range(200)),
                   headers={"content-type": "application/json"})
        assert r.status_code == 413


def test_slow_headers_are_cut_off(tmp_path):
    with running_server(tmp_path, header_timeout_s=1.0) as base:
        host, port = base.split("//")[1].split(":")
        with socket.create_connection((host, int(port)), timeout=5) as sock:
            sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # ... and never the blank line
            t0 = time.monotonic()
            assert sock.recv(100) == b""  # closed by the server
            assert 0.8 < time.monotonic() - t0 < 3.0


def test_session_slots_are_limited_per_client(tmp_path):
    with running_server(tmp_path, max_sessions_per_client=2) as base, httpx.Client(base_url=base, timeout=30) as c:
        a, b = (c.post("/api/sessions", json={}).json() for _ in range(2))
        third = c.post("/api/sessions", json={})
        assert third.status_code == 409 and "per client" in third.json()["detail"]
        c.delete(f"/api/sessions/{a['id']}", headers=auth(a["operator_token"]))
        assert c.post("/api/sessions", json={}).status_code == 201  # a closed one frees its slot
        del b


@pytest.mark.realtime
def test_rest_load_neither_slows_the_loop_nor_delays_a_stop(session, server, client):
    """60 clients hammer the design API: answers are quick or refused at once (503), the loop keeps real time,
    an operator's STOP is answered promptly."""
    body = {"controller": {"type": "integral", "K": K8, "target_m": 0.5}, "duration_s": 8}
    stop_at = time.monotonic() + 6
    answers: list[tuple[int, float]] = []

    def hammer() -> None:
        with httpx.Client(base_url=server, timeout=30) as c:
            while time.monotonic() < stop_at:
                t0 = time.monotonic()
                r = c.post("/api/simulate", json=body)
                answers.append((r.status_code, time.monotonic() - t0))

    threads = [threading.Thread(target=hammer) for _ in range(60)]
    lag0 = client.get(f"/api/sessions/{session['id']}").json()["lag_s"]
    for t in threads:
        t.start()
    time.sleep(2.0)
    stops = []
    for _ in range(5):
        t0 = time.monotonic()
        assert session["cmd"]({"type": "stop"}).status_code == 200
        stops.append(time.monotonic() - t0)
        time.sleep(0.3)
    for t in threads:
        t.join()
    lag1 = client.get(f"/api/sessions/{session['id']}").json()["lag_s"]
    codes = {c for c, _ in answers}
    assert codes <= {200, 503}, codes
    assert 200 in codes and 503 in codes
    refused = [d for c, d in answers if c == 503]
    assert np.percentile(refused, 90) < 1.0  # refused at once, not after queueing
    assert abs(lag1 - lag0) < 0.05  # the loop is in another process: it kept real time
    assert max(stops) < 1.0, stops
