"""A run's figures for the report: α, x_c and V against time, measured beside the twin's prediction, or the
Bode plot with the measured points.

Drawn with matplotlib's object API (no pyplot state, safe in a worker thread) to SVG with its text kept as
text: the HTML report shows it (nothing is fetched when it opens) and Typst typesets it, searchable, in the PDF.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from gantry_core.twin.runs import cut_window


def svg(fig: Any) -> str:
    """The figure as an <svg> element, its text as text."""
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "gantry"}):
        fig.savefig(buf, format="svg")  # fixed margins: a tight or constrained layout draws it twice more
    text = buf.getvalue()
    return text[text.index("<svg"):]


def _figure(rows: int, height_in: float = 1.45) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, height_in * rows + 0.5))
    fig.subplots_adjust(left=0.1, right=0.985, top=1 - 0.12 / (height_in * rows + 0.5),
                        bottom=0.45 / (height_in * rows + 0.5), hspace=0.12)
    return fig, fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def bode_figure(run: dict[str, Any]) -> Any:
    pred, pts = run["prediction"], run["result"]["points"]
    fig, (ax_m, ax_p) = _figure(2, 2.0)
    ax_m.semilogx(pred["omega_rad_s"], pred["gain_db"], label="model (linear)")
    ax_m.semilogx([p["omega_rad_s"] for p in pts], [p["gain_db"] for p in pts], "o", label="measured")
    ax_m.set_ylabel(r"$|G_\alpha|$ (dB rad/V)")
    ax_m.legend()
    ax_p.semilogx(pred["omega_rad_s"], pred["phase_deg"])
    ax_p.semilogx([p["omega_rad_s"] for p in pts], [p["phase_deg"] for p in pts], "o")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("ω (rad/s)")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    return fig


def measured_series(run: dict[str, Any], got: tuple[dict[str, Any], np.ndarray] | None,
                    window: tuple[float, float] | None) -> dict[str, Any] | None:
    """The measured window (time from the stimulus): the run's own plotted series, else cut from its recording."""
    series = (run.get("result") or {}).get("series")
    if series and "voltage_v" in series:
        return series
    if window is None or got is None:
        return None
    rec, data = got
    w = cut_window(data, window[0], window[1], float(rec["sample_rate_hz"]))[::5]
    return {"t_s": w[:, 0], "x_m": w[:, 1], "alpha_rad": w[:, 2], "voltage_v": w[:, 3]}


def response_figure(measured: dict[str, Any], predicted: dict[str, Any] | None) -> Any:
    """Three strips, α (deg), x_c (m) and V, measured and (dashed) predicted by the twin."""
    fig, (ax_a, ax_x, ax_v) = _figure(3)
    t = np.asarray(measured["t_s"], dtype=float)
    ax_a.plot(t, np.degrees(np.asarray(measured["alpha_rad"], dtype=float)), lw=1, label="measured")
    ax_x.plot(t, measured["x_m"], lw=1)
    ax_v.plot(t, measured["voltage_v"], lw=1)
    if predicted and predicted.get("t_s"):
        tp = np.asarray(predicted["t_s"], dtype=float)
        ax_a.plot(tp, np.degrees(np.asarray(predicted["alpha_rad"], dtype=float)), "--", lw=1,
                  label="twin, from the measured start")
        ax_x.plot(tp, predicted["x_m"], "--", lw=1)
        if "voltage_v" in predicted:
            ax_v.plot(tp, predicted["voltage_v"], "--", lw=1)
    ax_a.set_ylabel("α (deg)")
    ax_x.set_ylabel(r"$x_c$ (m)")
    ax_v.set_ylabel("V (V)")
    ax_v.set_xlabel("t from the stimulus (s)")
    ax_a.legend(loc="upper right", fontsize="small")
    for ax in (ax_a, ax_x, ax_v):
        ax.grid(True, alpha=0.3)
    return fig


def run_figure(run: dict[str, Any], got: tuple[dict[str, Any], np.ndarray] | None,
               window: tuple[float, float] | None) -> Any | None:
    """The run's figure, or None when it measured nothing to draw."""
    if run["plan"] == "bode_sweep":
        return bode_figure(run) if run["state"] == "done" and run.get("prediction") else None
    measured = measured_series(run, got, window)
    if measured is None:
        return None
    return response_figure(measured, (run.get("prediction") or {}).get("series"))
