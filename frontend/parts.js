// Parts (i) and (ii): the model and the free-swing run; the Bode plot, sine-test runs and sweeps.
import { cx, esc, fmt, post, showError } from "./api.js";
import { HUE, plot } from "./charts.js";
import { nums } from "./form.js";
import { renderTable } from "./notebook.js";

const $ = (id) => document.getElementById(id);
const matrix = (M) => M.map((row) => row.map((v) => fmt(v, 4).padStart(10)).join(" ")).join("\n");
// a polynomial in s, highest power first, as the report writes it: zero terms left out, unit leading coefficient dropped
const poly = (c) => c.map((v, i) => {
  const p = c.length - 1 - i, power = p > 1 ? `s^${p}` : p === 1 ? "s" : "";
  if (v === 0) return null;
  const coef = Math.abs(v) === 1 && power ? (v < 0 ? "-" : "") : fmt(v, 4);
  return coef && power ? `${coef} ${power}` : `${coef}${power}`;
}).filter((t) => t !== null).join(" + ").replace(/\+ -/g, "− ") || "0";

export class ModelPart {
  constructor(live, state, notebook) {
    this.live = live; this.state = state; this.nb = notebook;
    $("model-form").addEventListener("submit", (e) => { e.preventDefault(); this.load(); });
    $("swing-run").addEventListener("click", () => this.swing());
    notebook.on(() => renderTable($("table1"), notebook.table("table1")));
  }

  selector() { return { pendulum: $("pendulum").value, cart_weight: $("cart-weight").checked }; }

  async load() {
    showError($("model-error"));
    try {
      const m = await post("/api/model", this.selector());
      this.state.model = m;
      $("model-ab").textContent = `A =\n${matrix(m.A)}\n\nB =\n${matrix(m.B)}`;
      const tf = m.transfer_function;
      const n = poly(tf.num), d = poly(tf.den), w = Math.max(n.length, d.length) + 2;
      const centre = (t) => " ".repeat(Math.floor((w - t.length) / 2)) + t;
      $("model-tf").textContent = `G_α(s) = α(s)/V(s), rad/V (eq. 9, minimal form):\n\n` +
        `  ${centre(n)}\n  ${"─".repeat(w)}\n  ${centre(d)}\n\n` +
        `eigenvalues of A:\n  ${m.eigenvalues.map(cx).join("\n  ")}\n\n` +
        `ω_p (pendulum alone, eq. 11) = ${fmt(m.omega_p_rad_s, 4)} rad/s\n` +
        `ω_n (coupled) = ${fmt(m.omega_n_rad_s, 4)} rad/s,  ζ = ${fmt(m.zeta, 4)}`;
      this.state.onModel.forEach((fn) => fn(m));
    } catch (err) { showError($("model-error"), err); }
  }

  // a free-swing run: the server releases the pendulum (or, on a rig, tells you to), records and measures
  async swing() {
    showError($("swing-error"));
    const f = nums({ alpha0_deg: "alpha0", duration_s: "swing-length" });
    if (!f) return;
    $("swing-status").textContent = "free swing running…";
    try {
      const run = await this.nb.run({ plan: "free_swing", ...f });
      $("swing-status").textContent = `ω_p = ${fmt(run.result.omega_p_rad_s, 4)} rad/s from ${run.result.peaks} peaks ` +
        `(${fmt(run.result.error_vs_eq11_pct, 2)} % from eq. 11)`;
    } catch (err) { showError($("swing-error"), err); $("swing-status").textContent = ""; }
  }
}

export class BodePart {
  constructor(live, state, notebook) {
    this.live = live; this.state = state; this.nb = notebook;
    state.onModel.push(() => this.load());
    for (const b of document.querySelectorAll(".preset")) {
      b.addEventListener("click", () => {
        $("sine-omega").value = b.dataset.omega === "wn" ? fmt(this.wn, 4) : b.dataset.omega;
        $("sine-omega").dispatchEvent(new Event("input")); // clears an old error on the field
      });
    }
    $("run-sine").addEventListener("click", () => {
      const f = nums({ amplitude_v: "sine-amp", omega_rad_s: "sine-omega", cycles: "sine-cycles" });
      if (f) this.run({ plan: "sine_test", ...f });
    });
    $("run-sweep").addEventListener("click", () => {
      // an empty amplitude: the server picks the largest the twin keeps inside the window at every point
      const auto = $("sweep-amp").value.trim() === "";
      const f = nums({ ...(auto ? {} : { amplitude_v: "sweep-amp" }), omega_min_rad_s: "sweep-min", omega_max_rad_s: "sweep-max",
        count: "sweep-count", cycles: "sine-cycles" });
      if (f) this.run({ plan: "bode_sweep", ...f });
    });
    notebook.on(() => { this.table4(notebook.table("table4")); this.draw(); });
    notebook.onRun((run) => { // which point of a sweep is running, and at which frequency
      if (run && run.plan === "bode_sweep" && run.step) $("sine-status").textContent = `sweep running… ${run.step}`;
    });
  }

  // Table 4, ordered by ω (the server's order); a long note is a numbered footnote under the table, so every row
  // stays one line high
  table4(t) {
    if (!t) return;
    const col = t.columns.indexOf("note"), notes = [];
    const rows = t.rows.map((r) => r.map((v, i) => {
      if (i !== col || !v) return v;
      let n = notes.indexOf(v);
      if (n < 0) { notes.push(v); n = notes.length - 1; }
      return `see note ${n + 1}`;
    }));
    renderTable($("table4"), { ...t, rows });
    const ol = $("table4-notes");
    ol.hidden = !notes.length;
    ol.innerHTML = notes.map((n) => `<li>${esc(n)}</li>`).join("");
  }

  get points() {
    const t = this.nb.table("table4");
    return t ? t.rows.map((r) => ({ omega: r[0], db: r[5], phase: r[8], note: r[10] })) : [];
  }

  async load() {
    const body = { omega_min_rad_s: 0.5, omega_max_rad_s: 50, points: 500, model: {
      pendulum: $("pendulum").value, cart_weight: $("cart-weight").checked } };
    const b = await post("/api/bode", body);
    this.bode = b; this.wn = b.omega_n_rad_s;
    $("preset-wn").textContent = `ω_n = ${fmt(this.wn, 3)} rad/s`;
    this.draw();
  }

  draw() {
    const b = this.bode; if (!b) return;
    const pts = this.points;
    // the measured phase is on the model's branch (the server puts it there), as in Table 4
    const traces = [
      { x: b.omega_rad_s, y: b.magnitude_db, name: "model", mode: "lines", line: { color: HUE.model }, legendgroup: "model" },
      { x: b.omega_rad_s, y: b.phase_deg, name: "phase model (deg)", mode: "lines", yaxis: "y2", xaxis: "x2",
        line: { color: HUE.model }, legendgroup: "model", showlegend: false },
      { x: pts.map((p) => p.omega), y: pts.map((p) => p.db), name: "measured (sine tests)", legendgroup: "measured",
        mode: "markers", marker: { size: 11, color: HUE.measured, symbol: "x" } },
      { x: pts.map((p) => p.omega), y: pts.map((p) => p.phase), name: "measured phase (deg)", yaxis: "y2", xaxis: "x2",
        mode: "markers", marker: { size: 9, color: HUE.measured, symbol: "x" }, showlegend: false, legendgroup: "measured" },
    ];
    const wnLine = (yref) => ({ type: "line", x0: this.wn, x1: this.wn, yref, y0: 0, y1: 1, line: { dash: "dot", color: "#555" } });
    plot("chart-bode", traces, {
      margin: { l: 60, r: 20, t: 24, b: 40 }, grid: { rows: 2, columns: 1, pattern: "independent" },
      // one frequency axis: a zoom on either plot zooms both, and the ω_n line stays put
      xaxis: { type: "log", title: { text: "" }, matches: "x2" }, xaxis2: { type: "log", title: { text: "ω (rad/s)" } },
      yaxis: { title: { text: "|G| (dB)" } }, yaxis2: { title: { text: "phase (deg)" } },
      shapes: [wnLine("y domain"), wnLine("y2 domain")], legend: { orientation: "h", y: 1.12 },
      annotations: [{ x: Math.log10(this.wn), y: 1, yref: "y domain", text: `ω_n ${fmt(this.wn, 3)} rad/s`, showarrow: false, xanchor: "left" }],
    });
  }

  // a sine test or a sweep: the server re-centres, drives, waits for the steady state and fits whole cycles
  async run(plan) {
    showError($("sine-error"));
    $("sine-status").textContent = plan.plan === "bode_sweep" ? "sweep running…" : "sine test running…";
    try {
      const run = await this.nb.run(plan);
      const last = plan.plan === "bode_sweep" ? run.result.points[run.result.points.length - 1] : run.result;
      const chosen = run.result.amplitude_chosen;
      $("sine-status").textContent = plan.plan === "bode_sweep"
        ? `${run.result.points.length} points measured at ${fmt(run.result.amplitude_v, 3)} V` +
          (chosen ? ` (the largest that stays in the window at every point, limited at ${fmt(chosen.limited_by_omega_rad_s, 3)} rad/s)` : "") +
          `; largest difference from the model ${fmt(run.result.max_error_vs_model_pct, 1)} %`
        : `|G| = ${fmt(last.gain_rad_per_v, 4)} rad/V at ${fmt(last.omega_rad_s, 3)} rad/s`;
      $("sine-note").textContent = last.note || "";
    } catch (err) { showError($("sine-error"), err); $("sine-status").textContent = ""; }
  }
}
