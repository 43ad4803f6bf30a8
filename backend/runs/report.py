"""A notebook's report: what it holds (:func:`contents`), as self-contained HTML, and a zip with the HTML, the
PDF, the Jupyter notebook, the runs and every run's data as CSV and MAT. The PDF is ``typeset.py``'s.

The report holds the title, its authors (the notebook's owner and the partners they added), section and date;
the model; Tables 1-8 in the course's layout (``gantry_core.report``); each part's runs with α, x_c and V
plotted, measured beside the twin; each part's discussion; failed and interrupted runs in an appendix, or
left out, as the student picks.
"""

from __future__ import annotations

import datetime
import html
import io
import json
import re
import zipfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gantry_core.notebook import params_of
from gantry_core.report import (
    PART_OF_PLAN,
    PART_TITLES,
    SHAPER_NAMES,
    FailedRuns,
    Table,
    fmt,
    model_summary,
    parts_of,
    pole_text,
    report_tables,
    select_runs,
)

from ..errors import finite
from ..store.recordings import Storage
from .export import to_csv, to_mat
from .figures import run_figure, svg
from .jupyter import notebook_json

PLAN_NAMES = {"free_swing": "free swing", "sine_test": "sine test", "bode_sweep": "Bode sweep",
              "tap_response": "tap response", "step_response": "step response", "shaped_move": "crane move",
              "balance_tap": "balance tapped"}


def window_of(run: dict[str, Any]) -> tuple[float, float] | None:
    """(stimulus, length) of a run's measured window in the session's clock."""
    t0, p = run.get("t_stimulus_s"), run["params"]
    if t0 is None or run["state"] != "done":
        return None
    if run["plan"] in ("tap_response", "step_response", "free_swing", "balance_tap"):
        return t0, float(p["duration_s"])
    if run["plan"] in ("sine_test", "shaped_move"):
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


@dataclass
class Figure:
    run_id: str
    caption: str
    svg: str


@dataclass
class Part:
    key: str
    title: str
    tables: list[Table]
    runs: list[dict[str, Any]]
    figures: list[Figure]
    discussion: str


@dataclass
class Contents:
    title: str
    authors: list[str]
    section: str
    date: str
    notebook_id: str
    model: dict[str, Any]
    parts: list[Part]
    appendix: list[dict[str, Any]]
    failed_runs: FailedRuns
    left_out: int
    unfinished: int
    backends: list[str] = field(default_factory=list)
    imperfections: list[str] = field(default_factory=list)  # the imperfect twins measured on (seed and spread)


def run_line(run: dict[str, Any]) -> str:
    """A run as one line: its plan and the parameters that matter, with real symbols."""
    p = run["params"]
    bits = []
    names = {"alpha0_deg": ("α(0)", "deg"), "duration_s": ("length", "s"), "amplitude_v": ("amplitude", "V"),
             "omega_rad_s": ("ω", "rad/s"), "alpha_dot_rad_s": ("α̇(0)", "rad/s"), "target_m": ("target", "m"),
             "start_m": ("start", "m"), "distance_m": ("move", "m")}
    for k, (label, unit) in names.items():
        if p.get(k) is not None:
            bits.append(f"{label} {p[k]:g} {unit}")
    if p.get("omegas_rad_s"):
        bits.append("ω " + ", ".join(f"{w:g}" for w in p["omegas_rad_s"]) + " rad/s")
    if p.get("shaper"):
        bits.append(f"shaper {SHAPER_NAMES.get(p['shaper'], p['shaper'])}")
    if p.get("K"):
        bits.append("K [" + ", ".join(fmt(float(k), "K") for k in p["K"]) + "]")
    return f"{PLAN_NAMES.get(run['plan'], run['plan'])} (run {run['id']}): " + ", ".join(bits)


def _date(nb: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    """The day of the lab: its first run's (UTC), else the notebook's."""
    at = min((r["created_at"] for r in runs), default=nb["created_at"])
    return datetime.datetime.fromtimestamp(at, datetime.UTC).strftime("%-d %B %Y")


def contents(nb: dict[str, Any], runs: list[dict[str, Any]], storage: Storage, authors: list[str],
             failed_runs: FailedRuns | None = None) -> Contents:
    """What the report holds, with each kept run's figure drawn (SVG with its text as text: the HTML shows it,
    and Typst typesets it as searchable text)."""
    chosen: FailedRuns = failed_runs or nb.get("failed_runs") or "appendix"
    sel = select_runs(runs, nb.get("left_out") or [], chosen)
    params = params_of(sel.kept or runs)
    tables = report_tables(sel.kept, params)
    discussion = nb.get("discussion") or {}
    parts = []
    for key in parts_of(sel.kept, [k for k, text in discussion.items() if str(text).strip()]):
        kept = [r for r in sel.kept if PART_OF_PLAN[r["plan"]] == key]
        figures = []
        for r in kept:
            fig = run_figure(r, recording_data(storage, r) if r["plan"] == "sine_test" else None, window_of(r))
            if fig is not None:
                what = "measured and the Bode plot" if r["plan"] == "bode_sweep" else (
                    "measured" if r["plan"] == "sine_test" else "measured and predicted by the twin (dashed)")
                figures.append(Figure(r["id"], f"{run_line(r)}: {what}", svg(fig)))
        parts.append(Part(key, PART_TITLES[key], [t for t in tables if t.part == key], kept, figures,
                          str(discussion.get(key) or "")))
    return Contents(nb["title"], authors, nb.get("section") or "", _date(nb, runs), nb["id"], model_summary(params),
                    parts, sel.appendix, chosen, sel.left_out, sel.unfinished,
                    sorted({str(r.get("backend") or "sim") for r in sel.kept}), imperfections(sel.kept))


def imperfections(runs: list[dict[str, Any]]) -> list[str]:
    """Each imperfect twin the kept runs were measured on, once: its seed, what was drawn against each
    parameter's tolerance, and the encoders' noise (so a reader can tell a twin's spread from a design's)."""
    out, seen = [], set()
    for r in runs:
        imp = (r.get("result") or {}).get("imperfection") if isinstance(r.get("result"), dict) else None
        if not imp or imp.get("seed") in seen:
            continue
        seen.add(imp.get("seed"))
        drawn = ", ".join(f"{name} {d['deviation_pct']:+.1f} % (±{d['tolerance_pct']:g} %)"
                          for name, d in sorted((imp.get("drawn") or {}).items()))
        noise = (imp.get("noise") or {}).get("counts_std")
        out.append(f"an imperfect twin, seed {imp.get('seed')}: {drawn}"
                   + (f"; encoder noise {noise:g} count(s) std" if noise is not None else ""))
    return out


def polynomial(coeffs: list[float], var: str = "s") -> list[tuple[str, str]]:
    """(coefficient, power) terms of a polynomial, highest power first, zero terms left out, 4 significant figures."""
    n = len(coeffs) - 1
    out = []
    for i, c in enumerate(coeffs):
        if abs(c) < 1e-12:
            continue
        power = n - i
        text = "" if abs(abs(c) - 1) < 1e-12 and power else fmt(abs(c), "K")
        out.append(("-" if c < 0 else "+", text + (var if power >= 1 else "") + (f"^{power}" if power > 1 else "")))
    return out


def poly_text(coeffs: list[float]) -> str:
    terms = polynomial(coeffs)
    return "".join(("-" if s == "-" else "") + t if i == 0 else f" {s} {t}" for i, (s, t) in enumerate(terms))


# ---- HTML --------------------------------------------------------------------------------------

def label_html(text: str) -> str:
    """A label with ``_x`` subscripts (ω_p, τ_s, x_c) as <sub>."""
    return re.sub(r"_([0-9A-Za-zα-ω]+)", r"<sub>\1</sub>", html.escape(text))


def table_html(t: Table) -> str:
    head = "".join(f"<th scope='col'>{html.escape(c)}</th>" for c in t.columns)
    body = "".join("<tr>" + "".join(f"<td>{label_html(c)}</td>" for c in row.cells()) + "</tr>" for row in t.rows)
    if not t.rows:
        body = f"<tr><td colspan='{len(t.columns)}'>no runs of this part kept</td></tr>"
    tid = "table-" + t.number.replace(".", "-").replace("–", "-")
    note = f"<p class='note'>{label_html(t.note)}</p>" if t.note else ""
    return (f"<table id='{tid}'><caption>Table {html.escape(t.number)}: {label_html(t.title)}</caption><thead><tr>"
            f"{head}</tr></thead><tbody>{body}</tbody></table>{note}")


def _matrix_html(rows: list[list[float]]) -> str:
    return "<table class='matrix'>" + "".join("<tr>" + "".join(f"<td>{v:.4f}</td>" for v in r) + "</tr>"
                                              for r in rows) + "</table>"


def model_html(m: dict[str, Any]) -> str:
    eig = ", ".join(pole_text(z) for z in m["eigenvalues"])
    return ("<section id='model'><h2>The model</h2><p>State x = [x<sub>c</sub>, α, ẋ<sub>c</sub>, α̇], "
            "ẋ = A x + B v (eq. 6):</p><div class='cols'><div>A =" + _matrix_html(m["A"]) + "</div><div>B =" +
            _matrix_html([[b] for b in m["B"]]) + "</div></div>"
            f"<p id='transfer'>G<sub>α</sub>(s) = α(s)/V(s) = ({html.escape(poly_text(m['G_num']))}) / "
            f"({html.escape(poly_text(m['G_den']))}) (eq. 9)</p><p id='eigenvalues'>Eigenvalues of A: "
            f"{html.escape(eig)} (eq. 13)</p></section>")


STYLE = """body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;color:#111}
table{border-collapse:collapse;margin:1rem 0;font-size:.9rem}caption{text-align:left;font-weight:600;padding:.3rem 0}
td,th{border:1px solid #999;padding:.2rem .5rem;text-align:left}figure{margin:1rem 0}svg{max-width:100%;height:auto}
.matrix td{border:none;text-align:right;font-family:monospace}.cols{display:flex;gap:2rem}.note{font-size:.85rem;color:#444}
.reason{color:#8a4b00}.discussion{white-space:pre-wrap}header p{margin:.2rem 0}"""


def _paragraphs(text: str) -> str:
    return "".join(f"<p>{html.escape(p.strip())}</p>" for p in re.split(r"\n\s*\n", text) if p.strip())


def html_report(c: Contents) -> str:
    out = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(c.title)}</title>"
           f"<style>{STYLE}</style></head><body><header><h1>{html.escape(c.title)}</h1>"
           f"<p id='authors'>{html.escape(', '.join(c.authors)) or 'no authors named'}</p>"
           f"<p id='section'>{html.escape(c.section)}{' · ' if c.section else ''}{html.escape(c.date)}</p></header>",
           model_html(c.model)]
    for part in c.parts:
        out.append(f"<section id='part-{part.key}'><h2>{html.escape(part.title)}</h2>")
        out += [table_html(t) for t in part.tables]
        for f in part.figures:
            out.append(f"<figure id='figure-{f.run_id}'>{f.svg}<figcaption>{label_html(f.caption)}</figcaption></figure>")
        out.append(f"<h3>Discussion</h3><div class='discussion' id='discussion-{part.key}'>"
                   f"{_paragraphs(part.discussion) or '<p>(none written)</p>'}</div></section>")
    if c.appendix:
        out.append("<section id='appendix'><h2>Appendix: failed and interrupted runs</h2><ul>")
        out += [f"<li id='appendix-{r['id']}'>{label_html(run_line(r))}: <b>{html.escape(r['state'])}</b>"
                f"{': ' + html.escape(r['reason']) if r.get('reason') else ''}</li>" for r in c.appendix]
        out.append("</ul></section>")
    out.append(f"<footer><p class='note'>{html.escape(footer(c))}</p></footer></body></html>")
    return "".join(out)


def footer(c: Contents) -> str:
    kept = sum(len(p.runs) for p in c.parts)
    where = {"appendix": "in the appendix", "drop": "left out"}[c.failed_runs]
    bits = [f"gantry-lab notebook {c.notebook_id}", f"{kept} run(s) kept",
            f"failed and interrupted runs {where}" + (f" ({len(c.appendix)})" if c.appendix else "")]
    if c.left_out:
        bits.append(f"{c.left_out} run(s) left out by the student")
    if c.unfinished:
        bits.append(f"{c.unfinished} run(s) still going when the report was made")
    if c.backends:
        bits.append("measured on " + ", ".join("the twin" if b == "sim" else b for b in c.backends))
    bits.extend(c.imperfections)
    return "; ".join(bits) + "."


def zip_report(nb: dict[str, Any], runs: list[dict[str, Any]], tables: list[dict[str, Any]], storage: Storage,
               base_url: str, report_html: str, report_pdf: bytes) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("report.html", report_html)
        z.writestr("report.pdf", report_pdf)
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
                                 "report.pdf    the report to hand in (typeset)\n"
                                 "report.html   the same report, with its plots (opens offline)\n"
                                 "report.ipynb  loads data/ and recomputes every table with gantry_core\n"
                                 "runs.json     every run: plan, parameters, times, prediction, result\n"
                                 "data/         each run's recording at the full sample rate, CSV and MAT\n")
    return buf.getvalue()
