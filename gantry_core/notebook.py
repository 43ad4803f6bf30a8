"""A lab notebook's tables, the report's Tables 1, 2, 4, 5-6 and 7-8 (and the crane's C), filled from its
finished runs.

Pure: runs (as the server stores them: plan, params, state, result) in,
tables out. A table is {"id", "title", "columns", "rows"} with plain numbers
(None for none), so the page, the HTML report and a Jupyter notebook that
recomputes the runs all render the same thing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .analysis import coupled_mode, frequency_response, pendulum_frequency
from .model import LinearModel
from .params import GantryParams


def params_of(runs: list[dict[str, Any]]) -> GantryParams:
    """The rig's make-up of the notebook's latest run (the lab's default rig if it has none)."""
    for r in reversed(runs):
        if r.get("rig_params"):
            return GantryParams(**r["rig_params"])
    return GantryParams()


def _both(run: dict[str, Any], name: str) -> tuple[float | None, float | None]:
    m = run["result"]["metrics"].get(name) or {}
    return m.get("measured"), m.get("predicted")


def _poles(run: dict[str, Any]) -> str:
    def one(p: list[float]) -> str:
        return f"{p[0]:.2f}" if abs(p[1]) < 1e-9 else f"{p[0]:.2f}{p[1]:+.2f}i"
    return ", ".join(one(p) for p in run["result"]["poles"])


def sine_points(runs: list[dict[str, Any]]) -> list[tuple[str, dict[str, Any]]]:
    """(run id, point) of every sine test and every point of every sweep, in the order they ran (Table 4 orders
    them by omega)."""
    out: list[tuple[str, dict[str, Any]]] = []
    for r in runs:
        if r["plan"] == "sine_test" and r["state"] == "done":
            out.append((r["id"], r["result"]))
        elif r["plan"] == "bode_sweep" and r.get("result"):
            out += [(r["id"], p) for p in r["result"].get("points", [])]
    return out


def notebook_tables(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    done = [r for r in runs if r["state"] == "done"]
    params = params_of(runs)
    model = LinearModel.from_params(params)
    wn, zeta = coupled_mode(model)
    grid = np.linspace(0.5 * wn, 1.5 * wn, 2001)
    w_peak = float(grid[int(np.argmax(frequency_response(model, grid).magnitude))])

    t1 = [["omega_p (linear, eq. 11)", pendulum_frequency(params), "rad/s", None]]
    t1 += [["omega_p (experimental)", r["result"]["omega_p_rad_s"], "rad/s", r["id"]]
           for r in done if r["plan"] == "free_swing"]
    t1 += [["zeta of the free swing (experimental)", r["result"]["zeta"], "", r["id"]]
           for r in done if r["plan"] == "free_swing"]

    t2 = [["omega_n (from the eigenvalues, eq. 14)", wn, "rad/s", None], ["zeta (from the eigenvalues)", zeta, "", None],
          ["omega_n (Bode peak of the model)", w_peak, "rad/s", None]]
    t2 += [["omega_n (peak of a measured sweep)", r["result"]["peak_omega_rad_s"], "rad/s", r["id"]]
           for r in done if r["plan"] == "bode_sweep"]

    t4 = [[p["omega_rad_s"], p["amplitude_v"], p["model_gain_rad_per_v"], p["gain_rad_per_v"], p["model_gain_db"],
           p["gain_db"], p["error_vs_model_pct"], p["model_phase_deg"], p["phase_deg"], p["twin_gain_rad_per_v"],
           p.get("note"), rid] for rid, p in sorted(sine_points(runs), key=lambda q: q[1]["omega_rad_s"])]

    t56 = []
    for r in (r for r in done if r["plan"] == "tap_response"):
        ts_m, ts_p = _both(r, "alpha_settling_time_s")
        pk_m, pk_p = _both(r, "peak_alpha_deg")
        se_m, se_p = _both(r, "alpha_settling_time_peak_error_s")
        t56.append([r["result"]["tap_alpha_dot_rad_s"], _poles(r), ", ".join(f"{k:.2f}" for k in r["result"]["K"]),
                    ts_p, ts_m, se_p, se_m, pk_p, pk_m, _both(r, "peak_voltage_v")[0], r["id"]])

    t78 = []
    for r in (r for r in done if r["plan"] == "step_response"):
        ts_m, ts_p = _both(r, "alpha_settling_time_s")
        xs_m, xs_p = _both(r, "x_settling_time_s")
        t78.append([r["result"]["target_m"], _poles(r), ", ".join(f"{k:.1f}" for k in r["result"]["K"]), ts_p, ts_m,
                    xs_p, xs_m, _both(r, "x_overshoot_pct")[0], _both(r, "x_final_m")[0],
                    _both(r, "peak_voltage_v")[0], r["id"]])

    tc = []
    for r in (r for r in done if r["plan"] == "shaped_move"):
        sw_m, sw_p = _both(r, "residual_sway_deg")
        mt_m, mt_p = _both(r, "move_time_s")
        tc.append([r["params"]["shaper"], r["result"]["distance_m"], sw_p, sw_m, mt_p, mt_m,
                   _both(r, "peak_voltage_v")[0], r["id"]])
    ts = []
    for r in (r for r in done if r["plan"] == "balance_tap"):
        pk_m, pk_p = _both(r, "peak_alpha_deg")
        st_m, st_p = _both(r, "alpha_settling_time_s")
        tr_m, tr_p = _both(r, "max_travel_m")
        ts.append([r["result"]["tap_alpha_dot_rad_s"], ", ".join(f"{k:.1f}" for k in r["result"]["K"]), pk_p, pk_m,
                   st_p, st_m, tr_p, tr_m, _both(r, "peak_voltage_v")[0], r["id"]])
    balance = [{"id": "tableS", "title": "Table S - the inverted pendulum balanced and tapped: its recovery, twin "
                                         "(predicted) and experiment", "columns": [
        "tap (rad/s)", "K", "peak alpha from upright predicted (deg)", "peak alpha from upright measured (deg)",
        "tau_s alpha predicted (s)", "tau_s alpha measured (s)", "cart travel predicted (m)",
        "cart travel measured (m)", "peak voltage measured (V)", "run"], "rows": ts}]
    crane = [{"id": "tableC", "title": "Table C - crane anti-sway: the sway left after the move, twin (predicted) "
                                       "and experiment", "columns": [
        "shaper", "move (m)", "residual sway predicted (deg)", "residual sway measured (deg)",
        "move time predicted (s)", "move time measured (s)", "peak voltage measured (V)", "run"], "rows": tc}]

    return [
        {"id": "table1", "title": "Table 1 - part (i): natural frequency of the pendulum, linear approximation and "
                                  "experiment", "columns": ["variable", "value", "units", "run"], "rows": t1},
        {"id": "table2", "title": "Tables 2-3 - part (ii): natural frequency and damping of the cart-pendulum system",
         "columns": ["variable", "value", "units", "run"], "rows": t2},
        {"id": "table4", "title": "Table 4 - part (ii): |G_alpha(i omega)| from the Bode plot and from sine tests",
         "columns": ["omega (rad/s)", "amplitude (V)", "|G| Bode (rad/V)", "|G| measured (rad/V)", "Bode (dB)",
                     "measured (dB)", "error (%)", "phase Bode (deg)", "phase measured (deg)",
                     "|G| twin, nonlinear (rad/V)", "note", "run"], "rows": t4},
        {"id": "table5_6", "title": "Tables 5-6 - part (iii): state feedback after a tap, twin (predicted) and "
                                    "experiment", "columns": [
            "alphadot(0) (rad/s)", "poles", "K", "tau_s alpha, the report's (5 % of peak), predicted (s)",
            "tau_s alpha, the report's (5 % of peak), measured (s)",
            "tau_s alpha, stepinfo rule (5 % of peak error about 0.5 deg), predicted (s)",
            "tau_s alpha, stepinfo rule (5 % of peak error about 0.5 deg), measured (s)", "peak alpha predicted (deg)",
            "peak alpha measured (deg)", "peak voltage measured (V)", "run"], "rows": t56},
        {"id": "table7_8", "title": "Tables 7-8 - part (iv): integral control, the cart's move", "columns": [
            "target (m)", "poles", "K", "tau_s alpha, the report's (5 % of peak), predicted (s)",
            "tau_s alpha, the report's (5 % of peak), measured (s)",
            "tau_s x_c (2 % of the move) predicted (s)", "tau_s x_c (2 % of the move) measured (s)",
            "overshoot measured (%)", "final x_c measured (m)",
            "peak voltage measured (V)", "run"], "rows": t78},
        *(crane if tc else []),  # the crane's, when the notebook has crane moves (else as the course's report)
        *(balance if ts else []),  # the inverted pendulum's, when it has balance runs
    ]
