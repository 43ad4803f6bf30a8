"""The report's contents, pure: which runs it keeps, the digits each quantity is printed with, Tables 1-8."""

from __future__ import annotations

import pytest

from gantry_core import GantryParams, LinearModel, coupled_mode
from gantry_core.report import fmt, measured_peak, model_summary, pole_text, report_tables, select_runs


def run(rid: str, plan: str, state: str = "done", **result: object) -> dict:
    return {"id": rid, "plan": plan, "state": state, "params": {}, "result": result or None, "prediction": None}


@pytest.mark.parametrize(("failed", "body", "appendix", "left_out"), [
    ("appendix", ["a", "d"], ["b", "c"], 1), ("drop", ["a", "d"], [], 3)], ids=["appendix", "drop"])
def test_the_body_holds_the_kept_done_runs_and_failed_ones_go_to_the_appendix_or_nowhere(failed, body, appendix,
                                                                                         left_out):
    runs = [run("a", "free_swing"), run("b", "tap_response", "interrupted"), run("c", "sine_test", "failed"),
            run("d", "step_response"), run("e", "tap_response"), run("f", "centre"), run("g", "sine_test", "running")]
    sel = select_runs(runs, left_out=["e"], failed_runs=failed)
    assert [r["id"] for r in sel.kept] == body and [r["id"] for r in sel.appendix] == appendix
    assert sel.left_out == left_out and sel.unfinished == 1  # the centring run is no part's: never reported


@pytest.mark.parametrize(("value", "kind", "text"), [
    (40.13189, "K", "40.13"), (-1204.03, "K", "-1204"), (8.97255, "K", "8.973"), (0.0012345, "K", "0.001234"),
    (2.481934, "time", "2.482"), (4.754301, "freq", "4.7543"), (0.035214, "ratio", "0.0352"),
    (-23.9512, "db", "-23.95"), (float("nan"), "time", "–"), (None, "gain", "–"), ("-1.82 + 1.91i", "text",
                                                                                 "-1.82 + 1.91i")],
    ids=["K", "K-big", "K-small", "K-tiny", "time-ms", "omega", "zeta", "dB", "nan", "none", "text"])
def test_each_quantity_is_printed_with_the_digits_it_fits(value, kind, text):
    assert fmt(value, kind) == text


def test_the_model_and_an_empty_notebooks_tables():
    m = model_summary(GantryParams())
    assert m["A"][3][1] == pytest.approx(-26.1093, abs=2e-3) and m["B"][3] == pytest.approx(-3.5261, abs=1e-3)
    assert [round(c, 2) for c in m["G_den"]] == [1.0, 11.74, 26.96, 263.38]  # eq. (9)
    assert [pole_text(z) for z in m["eigenvalues"]] == ["0", "-0.17 + 4.8i", "-0.17 - 4.8i", "-11.4"]  # eq. (13)
    tables = report_tables([], GantryParams())
    assert [t.number for t in tables] == ["1", "2", "3", "4", "5–6", "7–8"]
    wn, zeta = coupled_mode(LinearModel.from_params())
    t2 = tables[1].as_dict()["rows"]
    assert t2 == [["ω_n", f"{wn:.4f}", "–", "rad/s"], ["ζ", f"{zeta:.4f}", "–", ""]]


def test_a_measured_peak_needs_lower_and_higher_frequencies_beside_it():
    def pts(*wg: tuple[float, float]) -> list[dict]:
        return [{"omega_rad_s": w, "gain_rad_per_v": g} for w, g in wg]
    assert measured_peak(pts((3, 0.07))) is None  # one test at 3 rad/s is not ω_n
    assert measured_peak(pts((3, 0.07), (7, 0.08))) is None  # the largest at an end: no peak seen
    assert measured_peak(pts((3, 0.07), (4.8, 0.4), (7, 0.08))) == 4.8
