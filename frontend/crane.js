// Crane anti-sway: the gantry as an overhead crane. An input shaper for the cart's move, previewed on the twin
// (POST /api/shaper) and run on the rig (the shaped_move run), each move's sway left beside the twin's.
import { esc, fmt, post, showError } from "./api.js";
import { HUE, plot } from "./charts.js";
import { nums } from "./form.js";

const $ = (id) => document.getElementById(id);
const NAME = { zv: "ZV", zvd: "ZVD", ei: "EI", none: "unshaped step" };

export class Crane {
  constructor(live, notebook) {
    this.live = live; this.nb = notebook;
    $("crane").innerHTML = `<h2>Crane anti-sway: move the payload without a swing</h2>
      <p>The gantry is an overhead crane: the cart carries a payload that swings. Here a cart loop,
        v = −(k<sub>p</sub> (x<sub>c</sub> − x<sub>ref</sub>) + k<sub>d</sub> ẋ<sub>c</sub>), moves the cart and
        leaves the pendulum free. An input shaper splits the reference's step into steps timed so that their
        swings cancel (Singer and Seering): <strong>ZV</strong> two steps half a period apart;
        <strong>ZVD</strong> three over a period, robust to a wrong frequency; <strong>EI</strong>
        (extra-insensitive) leaves 5 % at the design frequency and the widest band below it. The shaper is
        designed from the model's swing under the cart loop.</p>
      <div class="row">
        <label>Shaper <select id="cr-kind"><option value="zv">ZV</option><option value="zvd">ZVD</option>
          <option value="ei">EI</option><option value="none">none (a step)</option></select></label>
        <label>Move (m) <input id="cr-distance" type="number" value="0.5" step="0.05" min="0.05" max="0.55"></label>
        <label id="cr-swing" hidden><input id="cr-from-swing" type="checkbox"> <span id="cr-swing-text"></span></label>
        <button id="cr-preview" type="button">Preview on the twin</button>
        <button id="cr-run" type="button" data-operator>Run the move</button>
        <button id="cr-tune" type="button">Auto-tune: shaper × cart loop</button>
        <span id="cr-status" class="muted" aria-live="polite"></span><span class="error" id="cr-error" role="alert"></span>
      </div>
      <div id="cr-chart" class="chart mid" role="figure" aria-describedby="cr-preview-table"
        aria-label="the twin's pendulum angle during the move, shaped (solid) and unshaped (dashed); the figures are in the table below">
        <p class="placeholder">Preview a shaper to see the twin's move with it and without it.</p></div>
      <div id="cr-robust" class="chart mid" role="figure" aria-label="the robustness sweep: each shaper's sway left on the twin, as a percentage of a step's, against the pendulum's length error">
        <p class="placeholder">The preview also sweeps the pendulum's length: how much sway each shaper leaves when the model is wrong.</p></div>
      <table id="cr-preview-table" tabindex="0"><caption>The twin's move, with the shaper and as a plain step</caption>
        <thead><tr><th scope="col">reference</th><th scope="col">steps at (s)</th><th scope="col">residual sway (°)</th>
          <th scope="col">move time (s)</th><th scope="col">peak voltage (V)</th></tr></thead>
        <tbody><tr><td colspan="5" class="muted">no preview yet</td></tr></tbody></table>
      <table id="cr-runs" tabindex="0"><caption>Crane moves in this notebook: measured, and the twin's prediction from the same start</caption>
        <thead><tr><th scope="col">run</th><th scope="col">shaper</th><th scope="col">residual sway measured (°)</th>
          <th scope="col">predicted (°)</th><th scope="col">move time (s)</th><th scope="col">peak voltage (V)</th></tr></thead>
        <tbody><tr><td colspan="6" class="muted">no crane moves yet</td></tr></tbody></table>`;
    $("cr-preview").addEventListener("click", () => this.preview());
    $("cr-run").addEventListener("click", () => this.run());
    $("cr-tune").addEventListener("click", () => this.tune());
    notebook.on((nb) => this.runs(nb));
  }

  form() {
    const f = nums({ distance_m: "cr-distance" });
    if (!f) return null;
    const swing = this.swing && $("cr-from-swing").checked ? this.swing : {}; // part (i)'s ω_p and ζ, if chosen
    return { ...f, kind: $("cr-kind").value, ...swing, ...(this.gains ? { cart_gains: this.gains } : {}) };
  }

  async preview() {
    showError($("cr-error"));
    const f = this.form(); if (!f) return;
    const kind = f.kind === "none" ? "zv" : f.kind; // a step alone has nothing to preview against: ZV beside it
    $("cr-status").textContent = "moving the twin…";
    try {
      const s = await post("/api/shaper", { kind, distance_m: f.distance_m, omega_rad_s: f.omega_rad_s, zeta: f.zeta,
        ...(f.cart_gains ? { cart_gains: f.cart_gains } : {}) });
      const row = (name, m, at) => `<tr><td>${name}</td><td>${at}</td><td>${fmt(m.residual_sway_deg, 2)}</td>` +
        `<td>${fmt(m.move_time_s, 2)}</td><td>${fmt(m.peak_voltage_v, 1)}</td></tr>`;
      $("cr-preview-table").tBodies[0].innerHTML = row(NAME[s.kind], s.shaped, s.times_s.map((t) => fmt(t, 3)).join(", ")) +
        row("a step", s.unshaped, "0");
      $("cr-status").textContent = `ω ${fmt(s.omega_rad_s, 3)} rad/s, ζ ${fmt(s.zeta, 4)}: ${NAME[s.kind]} leaves ` +
        `${fmt(100 * s.residual_ratio, 1)} % of the step's sway`;
      plot("cr-chart", [
        { x: s.shaped.t_s, y: s.shaped.alpha_deg, name: `α, ${NAME[s.kind]} (deg)`, mode: "lines", line: { color: HUE.alpha } },
        { x: s.unshaped.t_s, y: s.unshaped.alpha_deg, name: "α, a step (deg)", mode: "lines", line: { color: HUE.measured, dash: "dash" } },
        { x: s.shaped.t_s, y: s.shaped.x_m, name: `x_c, ${NAME[s.kind]} (m)`, mode: "lines", yaxis: "y2", line: { color: HUE.x } },
      ], {
        margin: { l: 56, r: 56, t: 20, b: 36 }, xaxis: { title: { text: "t (s)" } }, yaxis: { title: { text: "α (deg)" } },
        yaxis2: { title: { text: "x_c (m)" }, overlaying: "y", side: "right", showgrid: false, zeroline: false }, legend: { orientation: "h", y: 1.15 },
      });
      const rob = s.robustness, pct = (v) => v.map((x) => 100 * x);
      plot("cr-robust", ["zv", "zvd", "ei"].map((k, i) => ({
        x: rob.length_error_pct, y: pct(rob[k]), name: NAME[k], mode: "lines+markers",
        line: { color: [HUE.alpha, HUE.x, HUE.v][i], dash: k === s.kind ? "solid" : "dot" } })), {
        margin: { l: 56, r: 20, t: 20, b: 36 }, xaxis: { title: { text: "pendulum length error (%)" } },
        yaxis: { title: { text: "sway left (% of a step's)" }, rangemode: "tozero" }, legend: { orientation: "h", y: 1.15 },
      });
    } catch (err) { showError($("cr-error"), err); $("cr-status").textContent = ""; }
  }

  async run() {
    showError($("cr-error"));
    const f = this.form(); if (!f) return;
    $("cr-status").textContent = `running: ${NAME[f.kind]}, ${f.distance_m} m…`;
    try {
      const r = await this.nb.run({ plan: "shaped_move", shaper: f.kind, distance_m: f.distance_m,
        omega_rad_s: f.omega_rad_s, zeta: f.zeta, ...(f.cart_gains ? { cart_gains: f.cart_gains } : {}) });
      const m = r.result.metrics.residual_sway_deg;
      $("cr-status").textContent = `${NAME[f.kind]}: ${fmt(m.measured, 2)}° of sway left (the twin predicted ${fmt(m.predicted, 2)}°)`;
    } catch (err) { showError($("cr-error"), err); $("cr-status").textContent = ""; }
  }

  // the map of shaper kinds by the cart loop's speed (POST /api/explore/crane): the fastest move within 1° of sway
  async tune() {
    showError($("cr-error"));
    const f = nums({ distance_m: "cr-distance" }); if (!f) return;
    $("cr-status").textContent = "mapping shapers by cart loop on the twin…";
    try {
      const m = await post("/api/explore/crane", { distance_m: f.distance_m });
      if (!m.best) throw new Error(`none of the ${m.cells.length} designs keeps within 1° of sway and 90 % of the voltage`);
      const b = m.best;
      this.gains = b.K; $("cr-kind").value = b.inputs.shaper;
      $("cr-status").textContent = `auto-tuned: ${NAME[b.inputs.shaper]} with the cart loop (${fmt(b.K[0], 1)} V/m, ` +
        `${fmt(b.K[1], 1)} V·s/m): ${fmt(b.metrics.move_time_s, 2)} s, ${fmt(b.metrics.residual_sway_deg, 2)}° of sway ` +
        `(${m.feasible} of ${m.cells.length} designs feasible); preview or run it`;
    } catch (err) { showError($("cr-error"), err); $("cr-status").textContent = ""; }
  }

  runs(nb) {
    // the last free swing of part (i) can design the shaper: the frequency the student measured, not the model's
    const swing = nb.runs.filter((r) => r.plan === "free_swing" && r.state === "done" && r.result).pop();
    const usable = swing && swing.result.zeta >= 0 && swing.result.zeta <= 0.5;
    this.swing = usable ? { omega_rad_s: swing.result.omega_p_rad_s, zeta: swing.result.zeta } : null;
    $("cr-swing").hidden = !usable; // another notebook's swing never designs this one's shaper
    if (usable) $("cr-swing-text").textContent = `design from my free swing (run ${swing.id}: ω_p ${fmt(this.swing.omega_rad_s, 4)} rad/s, ζ ${fmt(this.swing.zeta, 4)})`;
    const moves = nb.runs.filter((r) => r.plan === "shaped_move" && r.state === "done" && r.result);
    $("cr-runs").tBodies[0].innerHTML = !moves.length ? `<tr><td colspan="6" class="muted">no crane moves yet</td></tr>` : moves.map((r) => {
      const m = r.result.metrics;
      return `<tr><td>${esc(r.id)}</td><td>${esc(NAME[r.params.shaper] || r.params.shaper)}, ${fmt(r.params.distance_m, 2)} m</td>` +
        `<td>${fmt(m.residual_sway_deg.measured, 2)}</td><td>${fmt(m.residual_sway_deg.predicted, 2)}</td>` +
        `<td>${fmt(m.move_time_s.measured, 2)}</td><td>${fmt(m.peak_voltage_v.measured, 1)}</td></tr>`;
    }).join("");
  }
}
