"""A notebook's runs as a Jupyter notebook that loads their data and recomputes every table with gantry_core.

The code cells below are the notebook's own (a student reads and changes
them); they use gantry_core only, and the data from ``data/`` beside the
notebook (the zip) or, failing that, from the server that made it.
"""

from __future__ import annotations

import json
from typing import Any

from ..errors import finite

DISCUSSED = {"crane": "the crane moves", "balance": "the balance"}  # the other labs' parts, in a heading

INTRO = """# {title}

gantry-lab notebook `{nid}`: {n} run(s). This notebook loads each run's recording (at the full sample
rate) and recomputes every measurement and every prediction with `gantry_core`, then the lab's tables,
and checks them against the server's numbers. Run it beside the `data/` folder of the report's zip, or
anywhere while the server at `{base}` is up."""

SETUP = '''import json, math, os, re, urllib.request
import numpy as np
from gantry_core import GantryParams, free_swing
from gantry_core.notebook import notebook_tables
from gantry_core.twin import RigConfig
from gantry_core.twin import runs as measure
from gantry_core.twin.moves import move_metrics, simulate_steps

BASE = __BASE__
RUNS = json.loads(__RUNS__)


def samples(run):
    """The run's recording as rows (t_s, x_m, alpha_rad, v), t in the session's clock."""
    rid = run["recording_id"]
    path = os.path.join("data", rid + ".csv")
    if os.path.exists(path):
        with open(path) as f:
            text = f.read()
    else:
        # a signed-in student's recordings are theirs: their token from the environment (never in this file)
        token = os.environ.get("GANTRY_TOKEN")
        req = urllib.request.Request(BASE + "/api/recordings/" + rid + "?format=csv",
                                     headers={"Authorization": "Bearer " + token} if token else {})
        text = urllib.request.urlopen(req).read().decode()
    lines = text.splitlines()
    t_start = float(lines[0].rsplit("t_start_s ", 1)[1])
    data = np.loadtxt(lines[2:], delimiter=",").reshape(-1, 4)
    data[:, 0] += t_start
    return data, float(re.search(r"([0-9.]+) Hz", lines[0]).group(1))'''

RECOMPUTE = '''def pair(measured, predicted):
    return {k: {"measured": measured[k], "predicted": predicted.get(k)} for k in measured}


def recompute(run):
    """The run's result, measured again from its data and predicted again from its start state."""
    plan, p, res, pred = run["plan"], run["params"], dict(run["result"]), run["prediction"]
    params, data_rate = GantryParams(**run["rig_params"]), samples(run)
    data, rate = data_rate
    rig = RigConfig(sample_rate_hz=rate)
    if plan == "free_swing":
        w = measure.cut_window(data, run["t_stimulus_s"], p["duration_s"], rate)
        fs = free_swing(w[:, 0], w[:, 2])
        res |= {"omega_p_rad_s": fs.omega_p_rad_s, "zeta": fs.damping_ratio}
    elif plan in ("sine_test", "bode_sweep"):
        points = []
        for q in ([res] if plan == "sine_test" else res["points"]):
            w = measure.cut_window(data, q["t_stimulus_s"], q["length_s"] + 1 / rate, rate)
            points.append(q | measure.sine_measure(w[:, 0], w[:, 2], q["omega_rad_s"], q["amplitude_v"], q["settle_s"]))
            points[-1]["phase_deg"] = measure.phase_like(points[-1]["phase_deg"], q["model_phase_deg"])
        res = points[0] if plan == "sine_test" else res | {"points": points}
    elif plan == "tap_response":
        w = measure.cut_window(data, run["t_stimulus_s"], p["duration_s"], rate)
        m, _ = measure.tap_metrics(w[:, 0], w[:, 1], w[:, 2], w[:, 3])
        r = measure.predict_tap(p["K"], pred["x_ref_m"], pred["start_state"], p["duration_s"], params, rig)
        res["metrics"] = pair(m, measure.tap_metrics(r.t_s, r.x_meas_m, r.alpha_meas_rad, r.v_applied_v)[0])
    elif plan == "shaped_move":
        w = measure.cut_window(data, run["t_stimulus_s"], res["length_s"], rate)
        reference = [tuple(s) for s in res["reference"]]
        x0 = pred["start_state"]
        steps = res.get("steps") or [(t, x - x0[0]) for t, x in reference]  # a run stored before "steps"
        sway, move_time = move_metrics(w[:, 0], w[:, 1], w[:, 2], reference)
        r = simulate_steps([tuple(s) for s in steps], res["cart_gains"], params, rig, x0)
        p_sway, p_time = move_metrics(r.t_s, r.x_meas_m, r.alpha_meas_rad, reference)
        res["metrics"] = pair({"residual_sway_deg": math.degrees(sway), "move_time_s": move_time,
                               "peak_voltage_v": float(np.max(np.abs(w[:, 3])))},
                              {"residual_sway_deg": math.degrees(p_sway), "move_time_s": p_time,
                               "peak_voltage_v": r.peak_voltage_v})
    elif plan == "balance_tap":  # the inverted pendulum: alpha from upright, the cart's window mid-track
        from gantry_core.sip import sip_rig

        w = measure.cut_window(data, run["t_stimulus_s"], p["duration_s"], rate)
        m, _ = measure.tap_metrics(w[:, 0], w[:, 1], measure.from_upright(w[:, 2]), w[:, 3])
        r = measure.predict_balance_tap(p["K"], pred.get("x_ref_m"), pred["start_state"], p["duration_s"], params,
                                        sip_rig(rig))
        res["metrics"] = pair(m, measure.tap_metrics(r.t_s, r.x_meas_m, measure.from_upright(r.alpha_meas_rad),
                                                     r.v_applied_v)[0])
    elif plan == "step_response":
        w = measure.cut_window(data, run["t_stimulus_s"], p["duration_s"], rate)
        m, _ = measure.step_metrics(w[:, 0], w[:, 1], w[:, 2], w[:, 3], p["target_m"])
        r = measure.predict_step(p["K"], p["target_m"], pred["start_state"], p["duration_s"], params, rig)
        res["metrics"] = pair(m, measure.step_metrics(r.t_s, r.x_meas_m, r.alpha_meas_rad, r.v_applied_v,
                                                      p["target_m"])[0])
    return run | {"result": res}


done = [recompute(r) if r["state"] == "done" and r["plan"] != "centre" else r for r in RUNS]
TABLES = notebook_tables(done)'''

SHOW = '''from IPython.display import Markdown, display


def cell(v):
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


for t in TABLES:
    rows = "\\n".join("| " + " | ".join(cell(v) for v in row) + " |" for row in t["rows"]) or "| (no runs) |"
    display(Markdown(f"**{t['title']}**\\n\\n| " + " | ".join(t["columns"]) + " |\\n|"
                     + "---|" * len(t["columns"]) + "\\n" + rows))'''

CHECK = '''SERVER_TABLES = json.loads(__TABLES__)


def number(v):
    return None if isinstance(v, float) and not np.isfinite(v) else v


def worst(a, b):
    """The largest relative difference between two tables' numbers (text must match exactly)."""
    out = 0.0
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        for x, y in zip(map(number, ra), map(number, rb), strict=True):
            if isinstance(x, int | float) and isinstance(y, int | float):
                out = max(out, abs(x - y) / max(abs(y), 1e-9))
            else:
                assert x == y, (x, y)
    return out


DIFF = {t["id"]: worst(t, s) for t, s in zip(TABLES, SERVER_TABLES, strict=True)}
assert max(DIFF.values()) < 1e-6, DIFF
print(json.dumps({"worst_relative_difference": DIFF, "tables": TABLES}))'''


def notebook_json(nb: dict[str, Any], runs: list[dict[str, Any]], base_url: str,
                  tables: list[dict[str, Any]] | None = None) -> str:
    import nbformat
    from nbformat import v4

    from gantry_core.notebook import notebook_tables

    slim = [finite(r | {"prediction": _slim(r.get("prediction")), "result": _slim(r.get("result"))}) for r in runs]
    tables = tables if tables is not None else notebook_tables(runs)
    cells = [
        v4.new_markdown_cell(INTRO.format(title=nb["title"], nid=nb["id"], n=len(runs), base=base_url)),
        *[v4.new_markdown_cell(f"**Discussion of {DISCUSSED.get(part, f'part ({part})')}**"
                               f"\n\n{text}")
          for part, text in sorted((nb.get("discussion") or {}).items(), key=lambda kv: _order(kv[0]))
          if text.strip()],
        v4.new_code_cell(SETUP.replace("__BASE__", repr(base_url)).replace("__RUNS__", repr(json.dumps(slim)))),
        v4.new_markdown_cell("Every run measured again from its recording, and predicted again by the twin from "
                             "the state the rig measured at its stimulus:"),
        v4.new_code_cell(RECOMPUTE),
        v4.new_code_cell(SHOW),
        v4.new_markdown_cell("The same numbers as the server's (to a part in a million):"),
        v4.new_code_cell(CHECK.replace("__TABLES__", repr(json.dumps(finite(tables))))),
    ]
    book = v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                                 "language": "python"}})
    return nbformat.writes(book)


def _order(part: str) -> int:
    """A part's place in the report (the labs' order: the course's four, then the crane's)."""
    from gantry_core.report import PART_TITLES

    keys = list(PART_TITLES)
    return keys.index(part) if part in keys else len(keys)


def _slim(part: dict[str, Any] | None) -> dict[str, Any] | None:
    """A prediction or result less its plotted series: the notebook measures and predicts again."""
    return None if part is None else {k: v for k, v in part.items() if k != "series"}
