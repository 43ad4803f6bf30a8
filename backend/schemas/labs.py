"""Wire models of the labs' definitions."""

from __future__ import annotations

from typing import Any

from .common import Strict


class RunDefOut(Strict):
    plan: str
    description: str
    inputs: dict[str, dict[str, Any]]  # each input's JSON schema: type, default, bounds, unit in its description


class PartOut(Strict):
    key: str
    title: str
    text: str
    runs: list[RunDefOut]
    steps: list[str]  # what to do next on the page (the page's guide and the student's guide)
    tables: list[str]
    plots: list[str]


class LabOut(Strict):
    key: str
    title: str
    rig: str
    text: str
    parts: list[PartOut]
