"""The Quanser SDK double on the import path (this process and the rig processes it spawns), reset for each test."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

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
        if not self.log.exists():
            return []
        out: list[tuple[float, float | None]] = []
        for line in self.log.read_text().splitlines():
            t, v = line.split()
            out.append((float(t), None if v == "closed" else float(v)))
        return out


@pytest.fixture
def fake_quanser(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Iterator[BoardDouble]:
    monkeypatch.syspath_prepend(str(FAKE_SDK))
    monkeypatch.setenv("PYTHONPATH", str(FAKE_SDK))  # for the rig processes, spawned with a fresh interpreter
    for name in [m for m in sys.modules if m == "quanser" or m.startswith("quanser.")]:
        monkeypatch.delitem(sys.modules, name)
    from quanser import hardware  # type: ignore[import-not-found]

    log, control = tmp_path / "hil-writes.log", tmp_path / "hil-faults.json"
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_LOG", str(log))
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_CONTROL", str(control))
    control.write_text("{}")
    hardware.HIL.close_all()
    hardware.HIL._instances.clear()
    yield BoardDouble(hardware, log, control)
    hardware.HIL.close_all()
