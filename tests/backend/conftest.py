"""The Quanser SDK double on the import path (this process and the rig processes it spawns), reset for each test."""

from __future__ import annotations

import contextlib
import gc
import json
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from ..conftest import INSTRUCTOR
from .lab_procs import start_redis
from .streams import Stream

FAKE_SDK = Path(__file__).parent / "fake_sdk"


@dataclass
class BoardDouble:
    """The double's module, and its two files: the log of analog writes and the faults to switch on."""

    hardware: Any
    log: Path
    control: Path

    @property
    def HIL(self) -> Any:
        return self.hardware.HIL

    def board(self) -> Any:
        return self.HIL._instances[-1]

    def faults(self, **faults: Any) -> None:
        self.control.write_text(json.dumps(faults))

    def writes(self) -> list[tuple[float, float | None]]:
        """(time.monotonic(), volts) of every analog write, None for 'closed', from whichever process wrote."""
        return double_writes(self.log)


def double_writes(log: Path) -> list[tuple[float, float | None]]:
    """The board double's write log (GANTRY_HIL_DOUBLE_LOG): (time.monotonic(), volts), None for 'closed'."""
    if not log.exists():
        return []
    out: list[tuple[float, float | None]] = []
    for line in log.read_text().splitlines():
        t, v = line.split()
        out.append((float(t), None if v == "closed" else float(v)))
    return out


def commissioned(data_dir: Path, board: str = "q2_usb:0") -> None:
    """The data directory of a server whose board passed commissioning (the record a passing run leaves): the
    tests of the loop, the watchdog and the safety layer start from there; test_commissioning.py from nothing."""
    import time as _time

    from backend.store.runs import RunStore

    data_dir.mkdir(parents=True, exist_ok=True)
    RunStore(data_dir / "gantry.sqlite3").save({
        "id": "commissioned", "session_id": "earlier", "notebook_id": None, "plan": "commission", "params": {},
        "state": "done", "progress": 1.0, "t_start_s": 0.0, "t_stimulus_s": 1.0, "t_end_s": 12.0, "prediction": None,
        "result": {"passed": True, "board": board, "checks": []}, "recording_id": None, "reason": None,
        "created_at": _time.time(), "backend": "quanser", "rig_params": None})


@pytest.fixture
def fake_quanser(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[BoardDouble]:
    """The double, in lockstep (its clock moves only as the loop reads it: no VM stall expires its watchdog, and
    the loop runs as fast as the CPU goes) unless the test is of the realtime tier, which is about the wall clock."""
    if request.node.get_closest_marker("realtime") is None:
        monkeypatch.setenv("GANTRY_HIL_DOUBLE_LOCKSTEP", "1")
        # at most 8x real time: the servers run in the tests' own process, and a faster rig's stream only loads it
        monkeypatch.setenv("GANTRY_HIL_DOUBLE_SPEED", "8")
    else:
        monkeypatch.delenv("GANTRY_HIL_DOUBLE_LOCKSTEP", raising=False)
    monkeypatch.syspath_prepend(str(FAKE_SDK))
    monkeypatch.setenv("PYTHONPATH", str(FAKE_SDK))  # for the rig processes, spawned with a fresh interpreter
    for name in [m for m in sys.modules if m == "quanser" or m.startswith("quanser.")]:
        monkeypatch.delitem(sys.modules, name)
    from quanser import hardware  # type: ignore[import-not-found]

    log, control = tmp_path / "hil-writes.log", tmp_path / "hil-faults.json"
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_LOG", str(log))
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_CONTROL", str(control))
    control.write_text("{}")
    commissioned(tmp_path)  # a server on tmp_path (test_plants) or tmp_path / "data" (the CLI's) finds the board
    commissioned(tmp_path / "data")  # commissioned; a test of commissioning itself uses a data directory of its own
    hardware.HIL.close_all()
    hardware.HIL._instances.clear()
    yield BoardDouble(hardware, log, control)
    hardware.HIL.close_all()


def driven_board(c: Any, base: str, fake_quanser: BoardDouble, amplitude_v: float = 2.0) -> tuple[dict[str, Any], Any]:
    """A board session through the server whose motor is driven by a sine, and its operator's stream. Once: in
    the default tier the double runs in lockstep (no stall of this VM expires its watchdog); a realtime test
    runs on a quiet machine, where a watchdog event is a finding, not noise."""
    r = c.post("/api/sessions", json={"backend": "quanser"}, headers=INSTRUCTOR)
    assert r.status_code == 201, r.text
    s = r.json()
    st = Stream(base, s["id"], s["operator_token"])
    h = {"Authorization": f"Bearer {s['operator_token']}"}
    r = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": amplitude_v,
                                                           "omega_rad_s": 3}, headers=h)
    assert r.status_code == 200, (r.text, c.get(f"/api/sessions/{s['id']}").json().get("events"))
    deadline = time.monotonic() + 15
    while not any(abs(v or 0) > 0.5 * amplitude_v for _, v in fake_quanser.writes()[-20:]):
        assert time.monotonic() < deadline, ("the motor was never driven", fake_quanser.writes()[-5:],
                                             st.of("state")[-1:], st.of("event"))
        time.sleep(0.01)
    return s, st


@pytest.fixture(scope="module")
def broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    proc, url = start_redis(tmp_path_factory.mktemp("redis"))
    yield url
    proc.terminate()
    proc.wait(10)


@pytest.fixture
def rig_priority() -> Iterator[None]:
    """This process set up as a rig process sets itself up (backend.rig.worker.main) while a test runs a board
    session in it: its threads (the board double's too, started from here) at the rig's priority, the GIL handed
    over every 1 ms, and everything so far out of the collector's sight (a full collection of pytest's millions
    of objects holds the GIL for tens of ms: on a busy machine, past the board's 100 ms watchdog). Done before
    the board opens: its watchdog runs from then on."""
    raised = False
    with contextlib.suppress(OSError):
        os.nice(-10)
        raised = True
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)
    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()
    sys.setswitchinterval(switch)
    if raised:
        os.nice(10)
