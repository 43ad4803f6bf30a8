"""The report says which imperfect twin its runs were measured on: the seed and what was drawn (#27, part 6)."""

from __future__ import annotations

import re

import pytest

from backend.runs.report import Contents, footer, imperfections, model_summary
from backend.runs.typeset import source
from gantry_core import GantryParams
from gantry_core.twin import RigConfig
from gantry_core.twin.imperfect import Imperfection


def _run(rid: str, seed: int | None) -> dict[str, object]:
    said = Imperfection(seed).draw(GantryParams(), RigConfig())[2] if seed is not None else None
    return {"id": rid, "plan": "tap_response", "result": {"imperfection": said} if said else {}}


def test_each_imperfect_twin_is_named_once_with_its_seed_and_every_drawn_deviation() -> None:
    runs = [_run("a", 7), _run("b", 7), _run("c", None), _run("d", 11)]
    lines = imperfections(runs)
    assert [re.search(r"seed (\d+)", x).group(1) for x in lines] == ["7", "11"]  # type: ignore[union-attr]
    drawn = Imperfection(7).draw(GantryParams(), RigConfig())[2]["drawn"]
    for name, d in drawn.items():  # each parameter's deviation, to 0.1 %, beside its tolerance
        m = re.search(rf"{name} ([+-]\d+\.\d) % \(±([\d.]+) %\)", lines[0])
        assert m is not None, name
        assert float(m.group(1)) == pytest.approx(d["deviation_pct"], abs=0.051)
        assert float(m.group(2)) == pytest.approx(d["tolerance_pct"])
        assert abs(d["deviation_pct"]) <= d["tolerance_pct"]
    assert "encoder noise 0.5 count(s) std" in lines[0]
    assert imperfections([_run("p", None)]) == []  # a perfect twin (or a board) says nothing of the kind


def test_the_footer_of_the_typeset_report_carries_the_seed() -> None:
    c = Contents("Lab 1", ["Ada"], "L02", "17 December 2026", "nb1", model_summary(GantryParams()), [], [], "appendix",
                 0, 0, ["sim"],
                 imperfections([_run("a", 7)]))
    assert "an imperfect twin, seed 7: " in footer(c)
    assert "seed 7" in source(c)  # the Typst source the PDF is made from
