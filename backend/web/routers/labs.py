"""The labs the rigs can run, as data (gantry_core.labs), with each run's inputs and bounds from its schema."""

from __future__ import annotations

import typing
from typing import Any, Literal

from fastapi import APIRouter

from gantry_core.labs import LABS

from ...schemas.labs import LabOut
from ...schemas.runs import RunIn

router = APIRouter(prefix="/api", tags=["labs"])
HIDDEN = {"plan", "notebook_id", "unattended"}  # every run's own fields, not the lab's inputs


def _plans() -> dict[str, type]:
    union = typing.get_args(RunIn)[0]  # Annotated[A | B | ..., Field(discriminator="plan")]
    return {typing.get_args(m.model_fields["plan"].annotation)[0]: m for m in typing.get_args(union)}


def _inputs(model: type) -> dict[str, dict[str, Any]]:
    schema = model.model_json_schema()  # type: ignore[attr-defined]
    return {k: v for k, v in schema["properties"].items() if k not in HIDDEN}


@router.get("/labs")
def labs(rig: Literal["ip02_spg", "ip02_sip"] | None = None) -> list[LabOut]:
    """Each lab (``rig``: those a rig of that kind can run): its parts' text, the runs (plans) that measure them
    with their inputs and bounds, the report's tables they fill and the plots they draw."""
    plans = _plans()
    out = []
    for lab in (lab for lab in LABS.values() if rig is None or lab.rig == rig):
        d = lab.as_dict()
        for part in d["parts"]:
            part["runs"] = [{"plan": p, "description": (plans[p].__doc__ or "").strip(), "inputs": _inputs(plans[p])}
                            for p in part.pop("plans")]
        out.append(LabOut.model_validate(d))
    return out
