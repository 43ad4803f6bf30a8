"""The lab report's contents: which runs it keeps, the model, and Tables 1-8 in the course's layout.

Pure: a notebook's runs (as the server stores them) and the student's choices in, plain data out, which the
server typesets (PDF, HTML) and a Jupyter notebook can rebuild. Each table holds numbers with the *kind* of
quantity they are (:data:`DIGITS`), so that every renderer prints the same digits: K to 4 significant
figures, times to the millisecond, frequencies as the course quotes them (4.7543 rad/s).

Labels use real symbols (α, ω, ζ, τ) and ``_`` for a subscript (``ω_p``, ``τ_s``, ``x_c``), which each
renderer turns into its own subscript.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .analysis import coupled_mode, eigenvalues, frequency_response, pendulum_frequency, transfer_function
from .labs import GANTRY, LABS, part_of_plan, part_titles
from .model import LinearModel
from .params import GantryParams

PARTS = tuple(part.key for part in GANTRY.parts)  # the course's four, always in the report
PART_OF_PLAN = part_of_plan()  # from the labs' definitions (gantry_core.labs)
PART_TITLES = part_titles()
SHAPER_NAMES = {"zv": "ZV", "zvd": "ZVD", "ei": "EI", "none": "unshaped step"}


def parts_of(kept: list[dict[str, Any]], discussed: tuple[str, ...] | list[str] = ()) -> tuple[str, ...]:
    """The report's parts: the course's four, and another lab's when it keeps one of its runs or the student
    wrote its discussion (else the report is as the course's).

    Examples
    --------
    >>> parts_of([]), parts_of([{"plan": "shaped_move"}])[-1], parts_of([], ["iii", "crane"])
    (('i', 'ii', 'iii', 'iv'), 'crane', ('i', 'ii', 'iii', 'iv', 'crane'))
    """
    others = ({PART_OF_PLAN[r["plan"]] for r in kept if r["plan"] in PART_OF_PLAN} | set(discussed)) - set(PARTS)
    return PARTS + tuple(part.key for lab in LABS.values() for part in lab.parts if part.key in others)
FailedRuns = Literal["appendix", "drop"]

# kind -> (unit as printed, format): "f3" three decimals, "g4" four significant figures
DIGITS: dict[str, tuple[str, str]] = {
    "freq": ("rad/s", "f4"), "ratio": ("", "f4"), "time": ("s", "f3"), "gain": ("rad/V", "f3"),
    "db": ("dB rad/V", "f2"), "deg": ("deg", "f2"), "phase": ("deg", "f1"), "volt": ("V", "f2"),
    "metre": ("m", "f3"), "pct": ("%", "f1"), "K": ("", "g4"), "rate": ("rad/s", "f3"), "text": ("", ""),
}


def fmt(value: Any, kind: str) -> str:
    """A number as the report prints it: the digits its kind fits; text as it is; "–" for none.

    Examples
    --------
    >>> fmt(40.1297, "K"), fmt(-1204.03, "K"), fmt(2.48193, "time"), fmt(4.754301, "freq"), fmt(None, "time")
    ('40.13', '-1204', '2.482', '4.7543', '–')
    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if not isinstance(value, int | float):
        return str(value)
    how = DIGITS.get(kind, ("", "g4"))[1]
    if how.startswith("f"):
        return f"{value:.{int(how[1:])}f}"
    if how.startswith("g"):
        text = f"{value:#.{int(how[1:])}g}"
        return text.rstrip(".") if "e" not in text else f"{value:.4g}"
    return str(value)


def pole_text(p: complex | list[float], digits: int = 2) -> str:
    """A pole as the report writes it, to ``digits`` decimals, trailing zeros dropped.

    Examples
    --------
    >>> pole_text([-1.8182, 1.9067]), pole_text(-20.0), pole_text([-0.16895, -4.80405])
    ('-1.82 + 1.91i', '-20', '-0.17 - 4.8i')
    """
    z = complex(p[0], p[1]) if isinstance(p, list | tuple) else complex(p)

    def num(v: float) -> str:
        text = f"{v:.{digits}f}".rstrip("0").rstrip(".")
        return "0" if text in ("-0", "") else text
    if abs(z.imag) < 1e-9:
        return num(z.real)
    return f"{num(z.real)} {'+' if z.imag >= 0 else '-'} {num(abs(z.imag))}i"


def _in_order(poles: list[list[float]]) -> list[list[float]]:
    """The dominant poles first, as the report lists them: -1.82 ± 1.91i, -10, -20."""
    return sorted(poles, key=lambda p: (-p[0], -p[1]))


@dataclass
class Row:
    """One line of a table: a label, its values (one per value column), the kind of quantity."""
    label: str
    values: list[Any]
    kind: str

    @property
    def unit(self) -> str:
        return DIGITS.get(self.kind, ("", ""))[0]

    def cells(self) -> list[str]:
        return [self.label, *(fmt(v, self.kind) for v in self.values), self.unit]


@dataclass
class Table:
    number: str
    title: str
    columns: list[str]  # variable, the value columns, units
    rows: list[Row]
    part: str
    note: str = ""
    run_id: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"number": self.number, "title": self.title, "columns": self.columns, "part": self.part,
                "note": self.note, "run_id": self.run_id, "rows": [r.cells() for r in self.rows]}


@dataclass
class Selection:
    """The runs of a report: those in its body, those in its appendix, and how many were left out."""
    kept: list[dict[str, Any]] = field(default_factory=list)
    appendix: list[dict[str, Any]] = field(default_factory=list)
    left_out: int = 0
    unfinished: int = 0


def select_runs(runs: list[dict[str, Any]], left_out: list[str] | tuple[str, ...] = (),
                failed_runs: FailedRuns = "appendix") -> Selection:
    """The body holds the finished runs of the four parts the student keeps; failed and interrupted runs go
    to the appendix or are dropped; runs still going, and centring or commissioning runs, are not reported."""
    out, skip = Selection(), set(left_out)
    for r in runs:
        if r["plan"] not in PART_OF_PLAN:
            continue
        if r["state"] in ("queued", "running"):
            out.unfinished += 1
        elif r["id"] in skip:
            out.left_out += 1
        elif r["state"] == "done":
            out.kept.append(r)
        elif failed_runs == "appendix":
            out.appendix.append(r)
        else:
            out.left_out += 1
    return out


def model_summary(params: GantryParams) -> dict[str, Any]:
    """A, B, G_α(s) (eq. 9: numerator and monic denominator, highest power first) and the eigenvalues of A."""
    model = LinearModel.from_params(params)
    G = transfer_function(model)
    eig = sorted(eigenvalues(model), key=lambda z: (-z.real, -z.imag))
    return {"A": model.A.tolist(), "B": model.B[:, 0].tolist(),
            "G_num": [float(c) for c in np.asarray(G.num[0][0])], "G_den": [float(c) for c in np.asarray(G.den[0][0])],
            "eigenvalues": [[float(z.real), float(z.imag)] for z in eig]}


def _metric(run: dict[str, Any], name: str) -> tuple[Any, Any]:
    m = (run.get("result") or {}).get("metrics", {}).get(name) or {}
    return m.get("predicted"), m.get("measured")


def _points(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    pts: list[dict[str, Any]] = []
    for r in runs:
        if r["plan"] == "sine_test":
            pts.append(r["result"])
        elif r["plan"] == "bode_sweep":
            pts += r["result"].get("points", [])
    return sorted(pts, key=lambda p: (p["omega_rad_s"], p["amplitude_v"]))


def measured_peak(points: list[dict[str, Any]]) -> float | None:
    """The frequency of the largest measured abs(G), if lower and higher frequencies measured less (a peak)."""
    if not points:
        return None
    best = max(points, key=lambda p: p["gain_rad_per_v"])
    omegas = [p["omega_rad_s"] for p in points]
    return float(best["omega_rad_s"]) if min(omegas) < best["omega_rad_s"] < max(omegas) else None


def _numbered(base: int, i: int, n: int) -> str:
    return f"{base}" if n == 1 else f"{base}.{i + 1}"


def report_tables(kept: list[dict[str, Any]], params: GantryParams) -> list[Table]:
    """Tables 1-8 of the course's report, each with the model's (or the twin's) values beside the measured."""
    model = LinearModel.from_params(params)
    wn, zeta = coupled_mode(model)
    grid = np.linspace(0.5 * wn, 1.5 * wn, 2001)
    w_peak = float(grid[int(np.argmax(frequency_response(model, grid).magnitude))])
    swings = [r for r in kept if r["plan"] == "free_swing"]
    points = _points(kept)
    sweeps = [r for r in kept if r["plan"] == "bode_sweep"]
    tables: list[Table] = []

    t1 = [Row("ω_p (linear, eq. 11)", [pendulum_frequency(params), None, None], "freq")]
    for r in swings:
        pred = r.get("prediction") or {}
        t1 += [Row(f"ω_p (run {r['id']})", [pendulum_frequency(params), pred.get("omega_p_rad_s"),
                                            r["result"]["omega_p_rad_s"]], "freq"),
               Row(f"ζ of the swing (run {r['id']})", [None, pred.get("zeta"), r["result"]["zeta"]], "ratio")]
    tables.append(Table("1", "natural frequency of the pendulum, linear approximation and experiment",
                        ["variable", "model", "twin", "experiment", "units"], t1, "i",
                        "" if swings else "No free swing kept: the experiment's column is empty."))

    peak_meas = measured_peak(points)
    tables.append(Table("2", "natural frequency and damping of the cart-pendulum system, from the eigenvalues",
                        ["variable", "model (eq. 14)", "experiment", "units"],
                        [Row("ω_n", [wn, peak_meas], "freq"), Row("ζ", [zeta, None], "ratio")], "ii",
                        "The model's column is computed from the complex pair of A's eigenvalues (eq. 14). The "
                        "experiment's ω_n is the frequency of the largest measured |G_α| of the sine tests kept "
                        "(Table 4), once tests on both sides of it show it is a peak; the lab does not measure ζ "
                        "here: a few sine tests do not resolve the peak's width."))
    t3 = [Row("ω_n (Bode)", [w_peak, None], "freq")]
    t3 += [Row(f"ω_n (peak of sweep {r['id']})", [w_peak, measured_peak(r["result"]["points"])], "freq")
           for r in sweeps]
    tables.append(Table("3", "natural frequency of the cart-pendulum system from the Bode plot",
                        ["variable", "model's Bode plot", "measured sweep", "units"], t3, "ii",
                        "The model's column is the peak of the model's |G_α(iω)|; a sweep's is the frequency of "
                        "its largest measured point, if it has lower and higher points either side."))

    t4: list[Row] = []
    for p in points:
        t4.append(Row(f"|G_α(iω)|, ω = {p['omega_rad_s']:g} rad/s, {p['amplitude_v']:g} V",
                      [p["model_gain_rad_per_v"], p.get("twin_gain_rad_per_v"), p["gain_rad_per_v"]], "gain"))
    for p in points:
        twin_db = 20 * math.log10(p["twin_gain_rad_per_v"]) if p.get("twin_gain_rad_per_v") else None
        t4.append(Row(f"|G_α(iω)|, ω = {p['omega_rad_s']:g} rad/s, {p['amplitude_v']:g} V",
                      [p["model_gain_db"], twin_db, p["gain_db"]], "db"))
    for p in points:
        t4.append(Row(f"∠G_α(iω), ω = {p['omega_rad_s']:g} rad/s", [p["model_phase_deg"], p.get("twin_phase_deg"),
                                                                   p["phase_deg"]], "phase"))
    notes = [f"ω = {p['omega_rad_s']:g} rad/s: {p['note']}" for p in points if p.get("note")]
    tables.append(Table("4", "|G_α(iω)| from the Bode plot, the twin and the sine tests",
                        ["variable", "Bode plot", "twin (nonlinear)", "experiment", "units"], t4, "ii",
                        " ".join(notes) if points else "No sine test kept."))

    taps = [r for r in kept if r["plan"] == "tap_response"]
    for i, r in enumerate(taps):
        res, pred = r["result"], r.get("prediction") or {}
        poles = [Row("poles" if j == 0 else "", [pole_text(p)], "text") for j, p in enumerate(_in_order(res["poles"]))]
        gains = [Row("K" if j == 0 else "", [k], "K") for j, k in enumerate(res["K"])]
        commanded = r["params"].get("alpha_dot_rad_s")
        ts = _metric(r, "alpha_settling_time_s")
        tables.append(Table(_numbered(5, i, len(taps)), f"the twin's inputs and output for α̇(0) = "
                            f"{fmt(commanded, 'rate')} rad/s (run {r['id']})", ["variable", "value", "units"],
                            [Row("α̇(0) [input]", [commanded], "rate"), *poles, *gains,
                             Row("τ_s (α), the twin", [ts[0]], "time")], "iii", run_id=r["id"]))
        rows6 = [Row("α̇(0) [at the tap]", [(pred.get("start_state") or [None] * 4)[3], res["tap_alpha_dot_rad_s"]],
                     "rate"),
                 Row("τ_s (α), the report's: 5 % of its peak", list(ts), "time"),
                 Row("τ_s (α), stepinfo rule: 5 % of the peak error about 0.5°",
                     list(_metric(r, "alpha_settling_time_peak_error_s")), "time"),
                 Row("peak |α|", list(_metric(r, "peak_alpha_deg")), "deg"),
                 Row("peak |V|", list(_metric(r, "peak_voltage_v")), "volt"),
                 Row("max |x_c|", list(_metric(r, "max_abs_x_m")), "metre")]
        tables.append(Table(_numbered(6, i, len(taps)), f"experiment and twin with state feedback (run {r['id']})",
                            ["variable", "twin", "experiment", "units"], rows6, "iii",
                            "The twin starts from the state the rig measured at the tap. τ_s (α), the report's: the "
                            "time after which |α| stays within 5 % of its peak; the stepinfo rule: MATLAB's stepinfo "
                            "on α in degrees, y_final 0.5°, a 5 % band of the peak error (the call in the report's "
                            "appendix).", r["id"]))

    steps = [r for r in kept if r["plan"] == "step_response"]
    for i, r in enumerate(steps):
        res = r["result"]
        poles = [Row("poles" if j == 0 else "", [pole_text(p)], "text") for j, p in enumerate(_in_order(res["poles"]))]
        gains = [Row("K" if j == 0 else "", [k], "K") for j, k in enumerate(res["K"])]
        ts = _metric(r, "alpha_settling_time_s")
        tables.append(Table(_numbered(7, i, len(steps)), f"the twin's inputs and output, integral control to "
                            f"{fmt(res['target_m'], 'metre')} m (run {r['id']})", ["variable", "value", "units"],
                            [Row("target x_c", [res["target_m"]], "metre"), *poles, *gains,
                             Row("τ_s (α), the twin", [ts[0]], "time")], "iv", run_id=r["id"]))
        rows8 = [Row("τ_s (α), 5 % of its peak", list(ts), "time"),
                 Row("τ_s (x_c), 2 %", list(_metric(r, "x_settling_time_s")), "time"),
                 Row("overshoot of x_c", list(_metric(r, "x_overshoot_pct")), "pct"),
                 Row("final x_c", list(_metric(r, "x_final_m")), "metre"),
                 Row("peak |α|", list(_metric(r, "peak_alpha_deg")), "deg"),
                 Row("peak |V|", list(_metric(r, "peak_voltage_v")), "volt")]
        tables.append(Table(_numbered(8, i, len(steps)), f"experiment and twin with integral control (run {r['id']})",
                            ["variable", "twin", "experiment", "units"], rows8, "iv",
                            "The twin starts from the state the rig measured at the step.", r["id"]))
    moves = [r for r in kept if r["plan"] == "shaped_move"]
    if moves:
        rows: list[Row] = []
        for r in moves:
            res, p = r["result"], r["params"]
            shaper = res.get("shaper")
            what = f"{SHAPER_NAMES.get(p.get('shaper'), p.get('shaper'))}, {fmt(res['distance_m'], 'metre')} m"
            if shaper:
                what += f", steps at {', '.join(fmt(t, 'time') for t in shaper['times_s'])} s"
            rows += [Row(f"residual sway, {what} (run {r['id']})", list(_metric(r, "residual_sway_deg")), "deg"),
                     Row("move time", list(_metric(r, "move_time_s")), "time"),
                     Row("peak |V|", list(_metric(r, "peak_voltage_v")), "volt")]
        tables.append(Table("C", "the crane's moves: the sway left, the move's time and its voltage",
                            ["variable", "twin", "experiment", "units"], rows, "crane",
                            "The cart loop v = -(k_p (x_c - x_ref) + k_d ẋ_c) moves the cart, the pendulum free; a "
                            "shaper steps x_ref at its impulses (Singer and Seering). The residual sway is the peak "
                            "|α| from 2 s after the last step, for 4 s; the move's time, until the cart stays within "
                            "5 mm of its target. The twin starts from the state the rig measured at the move."))
    balances = [r for r in kept if r["plan"] == "balance_tap"]
    if balances:
        rows = []
        for r in balances:
            res = r["result"]
            rows += [Row(f"peak |α| from upright, a {fmt(r['params']['alpha_dot_rad_s'], 'rate')} rad/s tap (run "
                         f"{r['id']})", list(_metric(r, "peak_alpha_deg")), "deg"),
                     Row("τ_s (α), 5 % of its peak", list(_metric(r, "alpha_settling_time_s")), "time"),
                     Row("cart travel", list(_metric(r, "max_travel_m")), "metre"),
                     Row("peak |V|", list(_metric(r, "peak_voltage_v")), "volt")]
        tables.append(Table("S", "the inverted pendulum balanced and tapped: its recovery", ["variable", "twin",
                            "experiment", "units"], rows, "balance",
                            "The balance v = -K [x_c - x_ref, α, ẋ_c, α̇], α from upright (Quanser's SIP "
                            "convention), engaged within 10° of upright and holding the cart where it engaged; a fall "
                            "beyond 20° stops the motor. The twin starts from the state the rig measured at the tap."))
    if not taps:
        tables.append(Table("5–6", "state feedback after a tap", ["variable", "value", "units"], [], "iii",
                            "No tap response kept."))
    if not steps:
        tables.append(Table("7–8", "integral control", ["variable", "value", "units"], [], "iv",
                            "No step response kept."))
    return tables
