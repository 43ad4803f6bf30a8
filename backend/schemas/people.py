"""Wire models for people and turns."""

from __future__ import annotations

from pydantic import Field

from .common import Strict


class JoinIn(Strict):
    code: str = Field(min_length=4, max_length=16, description="the class code the instructor gave out")
    name: str = Field(min_length=1, max_length=80, pattern=r"\S", description="your name, as the instructor sees it")
