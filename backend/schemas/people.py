"""Wire models for people and turns."""

from __future__ import annotations

from typing import Literal

from pydantic import AwareDatetime, Field

from .common import Strict


class JoinIn(Strict):
    code: str = Field(min_length=4, max_length=20, description="the class code the instructor gave out "
                                                              "(ABCD-EFGH-JKLM; dashes, spaces and case do not matter)")
    name: str = Field(min_length=1, max_length=80, pattern=r"\S", description="your name, as the instructor sees it")


class BookingIn(Strict):
    rig_id: str = Field(min_length=1, max_length=40, description="a rig of GET /api/rigs (the board)")
    start: AwareDatetime = Field(description="ISO 8601 with its time zone, e.g. 2026-12-18T09:00:00Z")
    end: AwareDatetime


class AnyRigIn(Strict):
    kind: Literal["twin", "quanser"] = Field(description="any rig of this kind: the free one, or the shortest queue")
