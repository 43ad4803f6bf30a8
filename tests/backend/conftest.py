"""The fake Quanser SDK on the import path, reset for each test."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

FAKE_SDK = Path(__file__).parent / "fake_sdk"


@pytest.fixture
def fake_quanser(monkeypatch: pytest.MonkeyPatch) -> Iterator[type]:
    monkeypatch.syspath_prepend(str(FAKE_SDK))
    for name in [m for m in sys.modules if m == "quanser" or m.startswith("quanser.")]:
        monkeypatch.delitem(sys.modules, name)
    from quanser import hardware  # type: ignore[import-not-found]

    hardware.HIL.boards.clear()
    hardware.HIL.fail_on = {}
    hardware.HIL.stall_after_reads = None
    yield hardware.HIL
    hardware.HIL.fail_on = {}
    hardware.HIL.stall_after_reads = None
