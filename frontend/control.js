// Parts (iii) and (iv): pole placement, the twin's prediction, the run on the rig, the overlay.
import { cx, fmt, polesFromText, post, showError } from "./api.js";

const CONFIG = {
  part3: { controller: "regulator", title: "Part (iii): a regulator that damps a tapped pendulum",
    poles: "-1.8182+1.9067j, -10, -20", extra: "-10, -20", n: 4, duration: 8 },
  part4: { controller: "integral", title: "Part (iv): integral control, move the cart and settle the pendulum",
    poles: "-2+2j, -7+3j, -10", extra: "-10, -20, -30", n: 5, duration: 8 },
};

export class ControlPart {
  constructor(id, live, state) {
    this.id = id; this.cfg = CONFIG[id]; this.live = live; this.state = state; this.K = null;
    const el = document.getElementById(id);
    const reg = this.cfg.controller === "regulator";
    el.innerHTML = `<h2>${this.cfg.title}</h2>
      <div class="row"><label>Poles (${this.cfg.n}; a complex pole's conjugate is added)
        <input id="${id}-poles" size="42" value="${this.cfg.poles}"></label>
        ${reg ? "" : `<label>Target (m) <input id="${id}-target" type="number" value="0.5" step="0.05" min="-0.6" max="0.6"></label>`}
        ${reg ? `<label>Tap α̇ (rad/s) <input id="${id}-tap" type="number" value="1.571" step="0.1" min="-5" max="5"></label>` : ""}
        <button id="${id}-compute" type="button">Compute gains and predict</button>
        <span class="error" id="${id}-poles-error" role="alert"></span></div>
      <div class="row muted">Spec helper:
        <label>overshoot (%) <input id="${id}-os" type="number" value="5" step="0.5"></label>
        <label>settling time, 2 % (s) <input id="${id}-ts" type="number" value="2.2" step="0.1"></label>
        <label>extra poles <input id="${id}-extra" size="14" value="${this.cfg.extra}"></label>
        <button id="${id}-spec" type="button">Poles from spec</button>
        <span id="${id}-spec-out"></span></div>
      <div class="row"><strong>K =</strong> <span id="${id}-K" class="mono">—</span>
        <span id="${id}-cl" class="muted"></span></div>
      <div id="${id}-warnings" class="warn"></div>
      <div id="${id}-chart" class="chart mid"></div>
      <div class="row">
        <button id="${id}-run" type="button" data-operator>Run on rig</button>
        ${reg ? `<button id="${id}-do-tap" type="button" data-operator>Tap (twin)</button>` : ""}
        <button id="${id}-off" type="button" data-operator>Motor off</button>
        <span id="${id}-status" class="muted"></span><span class="error" id="${id}-run-error" role="alert"></span></div>
      <table id="${id}-table"><thead><tr><th></th><th>predicted (twin)</th><th>measured</th></tr></thead><tbody></tbody></table>`;
    const $ = (s) => document.getElementById(`${id}-${s}`);
    this.$ = $;
    $("compute").addEventListener("click", () => this.compute());
    $("poles").addEventListener("keydown", (e) => { if (e.key === "Enter") this.compute(); });
    $("spec").addEventListener("click", () => this.spec());
    $("run").addEventListener("click", () => this.run());
    $("off").addEventListener("click", () => this.live.command({ type: "stop" }).catch((e) => showError($("run-error"), e)));
    if (reg) $("do-tap").addEventListener("click", () => this.tap());
  }

  async spec() {
    const $ = this.$;
    showError($("poles-error"));
    try {
      const r = await post("/api/poles/from-spec", { overshoot_pct: Number($("os").value),
        settling_time_s: Number($("ts").value), extra_poles: polesFromText($("extra").value) });
      $("spec-out").textContent = `ζ = ${fmt(r.zeta, 4)}, ω_n = ${fmt(r.omega_n_rad_s, 4)} rad/s`;
      $("poles").value = r.poles.filter((p) => p[1] >= 0).map(cx).join(", ").replace(/−/g, "-");
    } catch (err) { showError($("poles-error"), err); }
  }

  scenario() {
    const $ = this.$;
    return this.cfg.controller === "regulator"
      ? { controller: { type: "regulator", K: this.K }, tap: { alpha_dot_rad_s: Number($("tap").value), at_s: 0 } }
      : { controller: { type: "integral", K: this.K, target_m: Number($("target").value) } };
  }

  async compute() {
    const $ = this.$;
    showError($("poles-error")); $("warnings").textContent = "";
    try {
      const g = await post("/api/gains", { controller: this.cfg.controller, poles: polesFromText($("poles").value) });
      this.K = g.K;
      $("K").textContent = `[${g.K.map((k) => fmt(k, 2)).join(", ")}]`;
      $("cl").textContent = `closed-loop poles: ${g.closed_loop_poles.map(cx).join(", ")}`;
      const p = await post("/api/simulate", { ...this.scenario(), duration_s: this.cfg.duration, output_rate_hz: 200 });
      this.prediction = p; this.measured = null; this.measuredMetrics = null;
      const warn = [...g.warnings, ...p.events.map((e) => `predicted ${e.kind.replace(/_/g, " ")} at ${fmt(e.t_s, 2)} s: ${e.detail}`)];
      $("warnings").textContent = warn.join(" · ");
      this.draw(); this.table();
    } catch (err) { showError($("poles-error"), err); }
  }

  async run() {
    const $ = this.$;
    showError($("run-error"));
    if (!this.K) { showError($("run-error"), new Error("compute the gains first")); return; }
    try {
      const body = this.cfg.controller === "regulator" ? { type: "regulate", K: this.K }
        : { type: "track", K: this.K, target_m: Number($("target").value) };
      const rest = this.offRest();
      const r = await this.live.command(body);
      $("status").textContent = r.warnings.length ? r.warnings.join(" · ") : "running";
      if (this.cfg.controller === "integral") this.capture(this.live.latestT, rest);
    } catch (err) { showError($("run-error"), err); }
  }

  async tap() {
    const $ = this.$;
    showError($("run-error"));
    try {
      const rest = this.offRest();
      await this.live.command({ type: "tap", alpha_dot_rad_s: Number($("tap").value) });
      this.capture(this.live.latestT, rest);
    } catch (err) { showError($("run-error"), err); }
  }

  // the prediction starts at rest at x_c = 0: say so when the rig does not, so the overlay is read for what it is
  offRest() {
    const L = this.live, i = L.t.length - 1;
    if (i < 0) return "";
    const a = (L.alpha[i] * 180) / Math.PI, x = L.x[i];
    const moving = Math.abs(a) > 0.5 || (this.cfg.controller === "integral" && Math.abs(x) > 0.01);
    return moving ? ` (note: this run started from α = ${fmt(a, 1)}°, x_c = ${fmt(x, 3)} m, not from rest at 0 as ` +
      "predicted: let the pendulum settle first for a like-for-like comparison)" : "";
  }

  async capture(t0, note = "") {
    const $ = this.$;
    $("status").textContent = `recording the response for ${this.cfg.duration} s…`;
    try {
      await this.live.waitUntil(t0 + this.cfg.duration, this.cfg.controller === "integral" ? "track" : "regulate");
    } catch (err) { showError($("run-error"), err); $("status").textContent = ""; return; }
    this.measured = this.live.since(t0, t0 + this.cfg.duration);
    const d = this.measured;
    const [alpha, x] = await Promise.all([
      post("/api/analysis/metrics", { t_s: d.t, y: d.alpha, disturbance_band: 0.05 }),
      this.cfg.controller === "integral" ? post("/api/analysis/metrics", { t_s: d.t, y: d.x, y_final: Number($("target").value) }) : null,
    ]).catch((err) => { showError($("run-error"), err); return [null, null]; });
    this.measuredMetrics = { alpha, x, peakV: Math.max(...d.v.map(Math.abs)), maxX: Math.max(...d.x.map(Math.abs)), xFinal: d.x[d.x.length - 1] };
    $("status").textContent = `measured response overlaid on the prediction${note}`;
    this.draw(); this.table();
  }

  draw() {
    const p = this.prediction; if (!p) return;
    const deg = (a) => a.map((v) => (v * 180) / Math.PI);
    const traces = [
      { x: p.t_s, y: deg(p.alpha_rad), name: "α predicted (deg)", mode: "lines" },
      { x: p.t_s, y: p.x_m, name: "x_c predicted (m)", mode: "lines", yaxis: "y2" },
    ];
    if (this.measured) {
      traces.push({ x: this.measured.t, y: deg(this.measured.alpha), name: "α measured (deg)", mode: "lines", line: { dash: "dot" } });
      traces.push({ x: this.measured.t, y: this.measured.x, name: "x_c measured (m)", mode: "lines", yaxis: "y2", line: { dash: "dot" } });
    }
    Plotly.react(`${this.id}-chart`, traces, {
      margin: { l: 56, r: 56, t: 20, b: 36 }, xaxis: { title: { text: "t (s)" } }, yaxis: { title: { text: "α (deg)" } },
      yaxis2: { title: { text: "x_c (m)" }, overlaying: "y", side: "right", showgrid: false, zeroline: false, tickmode: "auto", nticks: 6 }, legend: { orientation: "h", y: 1.15 },
    }, { responsive: true, displaylogo: false });
  }

  table() {
    const m = this.prediction ? this.prediction.metrics : {}, s = this.measuredMetrics;
    const rows = [["α settling time, 5 % of peak (s)", m.alpha_settling_time_s, s && s.alpha && s.alpha.settling_time_disturbance_s],
      ["peak |α| (deg)", m.peak_alpha_rad * 57.29578, s && s.alpha && Math.abs(s.alpha.peak) * 57.29578],
      ["peak voltage (V)", m.peak_voltage_v, s && s.peakV],
      ["max travel |x_c| (m)", m.max_abs_x_m, s && s.maxX]];
    if (this.cfg.controller === "integral") {
      rows.push(["x_c overshoot (%)", m.x_overshoot_pct, s && s.x && s.x.overshoot_pct],
        ["x_c settling time, 2 % (s)", m.x_settling_time_s, s && s.x && s.x.settling_time_initial_final_s],
        ["final x_c (m)", m.x_final_m, s && s.xFinal]);
    }
    this.$("table").tBodies[0].innerHTML = rows.map(([a, b, c]) => `<tr><td>${a}</td><td>${fmt(b)}</td><td>${fmt(c)}</td></tr>`).join("");
  }
}
