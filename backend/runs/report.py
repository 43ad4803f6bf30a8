"""A notebook's report: self-contained HTML (tables, and each run's plot as inline SVG), and a zip with
the HTML, the Jupyter notebook, the runs and every run's data as CSV and MAT.

The plots are drawn with matplotlib's object API (no pyplot state, safe in a
worker thread) to SVG with its text kept as text: nothing is fetched from
anywhere when the report is opened.
"""

from __future__ import annotations

import html
import io
import json
import math
import zipfile
from typing import Any

import numpy as np

from gantry_core.twin.runs import cut_window

from ..errors import finite
from ..export import to_csv, to_mat
from ..storage import Storage
from .jupyter import notebook_json


def window_of(run: dict[str, Any]) -> tuple[float, float] | None:
    """(stimulus, length) of a run's measured window in the session's clock."""
    t0, p = run.get("t_stimulus_s"), run["params"]
    if t0 is None or run["state"] != "done":
        return None
    if run["plan"] in ("tap_response", "step_response", "free_swing"):
        return t0, float(p["duration_s"])
    if run["plan"] == "sine_test":
        return t0, float(run["result"]["length_s"])
    return None


def recording_data(storage: Storage, run: dict[str, Any]) -> tuple[dict[str, Any], np.ndarray] | None:
    """The run's recording and its samples in the session's clock (not from the recording's start)."""
    rec = storage.recording(run["recording_id"]) if run.get("recording_id") else None
    if rec is None:
        return None
    data = storage.recording_samples(rec)
    data[:, 0] += rec["t_start_s"]
    return rec, data


def _svg(fig: Any) -> str:
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", bbox_inches="tight")
    text = buf.getvalue()
    return text[text.index("<svg"):]


def _figure(rows: int = 1) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 2.6 * rows))
    return fig, fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def run_plot(run: dict[str, Any], got: tuple[dict[str, Any], np.ndarray] | None) -> str | None:
    """Predicted against measured (time responses), or the Bode plot with the measured points."""
    if run["plan"] == "bode_sweep" and run["state"] == "done":
        pred, pts = run["prediction"], run["result"]["points"]
        fig, (ax_m, ax_p) = _figure(2)
        ax_m.semilogx(pred["omega_rad_s"], pred["gain_db"], label="model (linear)")
        ax_m.semilogx([p["omega_rad_s"] for p in pts], [p["gain_db"] for p in pts], "o", label="measured")
        ax_m.set_ylabel("|G| (dB rad/V)")
        ax_m.legend()
        ax_p.semilogx(pred["omega_rad_s"], pred["phase_deg"])
        ax_p.semilogx([p["omega_rad_s"] for p in pts], [p["phase_deg"] for p in pts], "o")
        ax_p.set_ylabel("phase (deg)")
        ax_p.set_xlabel("omega (rad/s)")
        return _svg(fig)
    win = window_of(run)
    if win is None or got is None:
        return None
    rec, data = got
    w = cut_window(data, win[0], win[1], float(rec["sample_rate_hz"]))
    series = (run.get("prediction") or {}).get("series")
    fig, (ax_a, ax_x) = _figure(2)
    ax_a.plot(w[:, 0], np.degrees(w[:, 2]), label="measured")
    ax_x.plot(w[:, 0], w[:, 1], label="measured")
    if series:
        ax_a.plot(series["t_s"], np.degrees(series["alpha_rad"]), "--", label="twin, from the measured start")
        ax_x.plot(series["t_s"], series["x_m"], "--", label="twin")
    ax_a.set_ylabel("alpha (deg)")
    ax_x.set_ylabel("x_c (m)")
    ax_x.set_xlabel("t from the stimulus (s)")
    ax_a.legend()
    return _svg(fig)


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def table_html(t: dict[str, Any]) -> str:
    head = "".join(f"<th scope='col'>{html.escape(c)}</th>" for c in t["columns"])
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in row) + "</tr>" for row in t["rows"])
    if not t["rows"]:
        body = f"<tr><td colspan='{len(t['columns'])}'>no runs of this part yet</td></tr>"
    return (f"<table id='{t['id']}'><caption>{html.escape(t['title'])}</caption><thead><tr>{head}</tr></thead>"
            f"<tbody>{body}</tbody></table>")


STYLE = """body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;color:#111}
table{border-collapse:collapse;margin:1rem 0;font-size:.9rem}caption{text-align:left;font-weight:600;padding:.3rem 0}
td,th{border:1px solid #999;padding:.2rem .5rem;text-align:left}figure{margin:1rem 0}svg{max-width:100%;height:auto}
.reason{color:#8a4b00}"""


def html_report(nb: dict[str, Any], runs: list[dict[str, Any]], tables: list[dict[str, Any]],
                storage: Storage) -> str:
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(nb['title'])}</title>"
             f"<style>{STYLE}</style></head><body><h1>{html.escape(nb['title'])}</h1>"
             f"<p>gantry-lab notebook {html.escape(nb['id'])}: {len(runs)} run(s).</p><h2>Tables</h2>"]
    parts += [table_html(t) for t in tables]
    parts.append("<h2>Runs</h2>")
    for run in runs:
        got = recording_data(storage, run)
        svg = run_plot(run, got)
        params = ", ".join(f"{k} {v}" for k, v in run["params"].items() if v is not None)
        parts.append(f"<section id='run-{run['id']}'><h3>{html.escape(run['plan'])} (run {run['id']}): "
                     f"{html.escape(run['state'])}</h3><p>{html.escape(params)}</p>")
        if run.get("reason"):
            parts.append(f"<p class='reason'>{html.escape(run['reason'])}</p>")
        if run.get("result", {}) and run["plan"] == "sine_test" and run["result"].get("note"):
            parts.append(f"<p class='reason'>{html.escape(run['result']['note'])}</p>")
        if svg:
            parts.append(f"<figure>{svg}<figcaption>{html.escape(run['plan'])}: measured"
                         f"{' and predicted' if run['plan'] != 'sine_test' else ''}</figcaption></figure>")
        parts.append("</section>")
    parts.append("</body></html>")
    return "".join(parts)


def zip_report(nb: dict[str, Any], runs: list[dict[str, Any]], tables: list[dict[str, Any]], storage: Storage,
               base_url: str) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("report.html", html_report(nb, runs, tables, storage))
        z.writestr("report.ipynb", notebook_json(nb, runs, base_url, tables))
        z.writestr("runs.json", json.dumps(finite({"notebook": nb, "runs": runs, "tables": tables}), indent=1))
        for run in runs:
            got = recording_data(storage, run)
            if got is None:
                continue
            rec, data = got
            data[:, 0] -= rec["t_start_s"]
            z.writestr(f"data/{rec['id']}.csv", to_csv(rec, data))
            z.writestr(f"data/{rec['id']}.mat", to_mat(rec, data))
        z.writestr("README.txt", f"gantry-lab notebook {nb['id']} '{nb['title']}'\n\n"
                                 "report.html   the tables and each run's plot (opens offline)\n"
                                 "report.ipynb  loads data/ and recomputes every table with gantry_core\n"
                                 "runs.json     every run: plan, parameters, times, prediction, result\n"
                                 "data/         each run's recording at the full sample rate, CSV and MAT\n")
    return buf.getvalue()
