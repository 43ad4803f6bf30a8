// Parts (iii) and (iv): pole placement, the twin's prediction, the run on the rig, the overlay.
import { cx, fmt, post, showError } from "./api.js";
import { HUE, plot } from "./charts.js";
import { fieldError, nums, polesFromText } from "./form.js";
import { renderTable } from "./notebook.js";
import { RigView, stateAt } from "./rig.js";

const CONFIG = {
  part3: { controller: "regulator", title: "Part (iii): a regulator that damps a tapped pendulum",
    poles: "-1.8182+1.9067j, -10, -20", extra: "-10, -20", n: 4, duration: 8, plan: "tap_response", table: "table5_6" },
  part4: { controller: "integral", title: "Part (iv): integral control, move the cart and settle the pendulum",
    poles: "-2+2j, -7+3j, -10", extra: "-10, -20, -30", n: 5, duration: 10, plan: "step_response", table: "table7_8" },
};

export class ControlPart {
  constructor(id, live, state, notebook) {
    this.id = id; this.cfg = CONFIG[id]; this.live = live; this.state = state; this.nb = notebook; this.K = null;
    const el = document.getElementById(id);
    const reg = this.cfg.controller === "regulator";
    el.innerHTML = `<h2>${this.cfg.title}</h2>
      <div class="row"><label>Poles (${this.cfg.n}; a complex pole's conjugate is added)
        <input id="${id}-poles" size="42" value="${this.cfg.poles}"></label>
        ${reg ? "" : `<label>Target (m) <input id="${id}-target" type="number" value="0.5" step="0.05"></label>
          <label>from (m) <input id="${id}-start" type="number" value="0" step="0.05"></label>`}
        ${reg ? `<label>Tap α̇ (rad/s) <input id="${id}-tap" type="number" value="1.571" step="0.1"></label>` : ""}
        <button id="${id}-compute" type="button">Compute gains and predict</button>
        </div>
      <div class="error" id="${id}-poles-error" role="alert"></div>
      <div class="row muted">Spec helper:
        <label>overshoot (%) <input id="${id}-os" type="number" value="5" step="0.5" min="0.01" max="99"></label>
        <label>settling time, 2 % (s) <input id="${id}-ts" type="number" value="2.2" step="0.1" min="0.01" max="1000"></label>
        <label>extra poles <input id="${id}-extra" size="14" value="${this.cfg.extra}"></label>
        <button id="${id}-spec" type="button">Poles from spec</button>
        <span id="${id}-spec-out"></span></div>
      <div class="row"><strong>K =</strong> <span id="${id}-K" class="mono">—</span>
        <span id="${id}-cl" class="muted"></span></div>
      <div id="${id}-warnings" class="warn"></div>
      <div id="${id}-chart" class="chart mid" role="figure" aria-describedby="${id}-table"
        aria-label="the twin's prediction (solid) and the last run measured (dashed): α and x_c against time; the figures are in the table below">
        <p class="placeholder">Compute the gains to see the twin's prediction here; a run's measured response is drawn over it.</p></div>
      <div class="row"><button id="${id}-replay" type="button" disabled>Replay the run beside its prediction</button>
        <span class="muted" id="${id}-replay-info"></span></div>
      <canvas id="${id}-rig" class="rigview" hidden role="img" aria-label="the last run replayed: the measured rig, and the prediction as a pale dashed ghost"></canvas>
      <div class="row">
        <button id="${id}-run" type="button" data-operator>${reg ? "Run: regulate, then tap" : "Run: move the cart"}</button>
        <button id="${id}-off" type="button" data-operator>Motor off</button>
        <span id="${id}-status" class="muted" aria-live="polite"></span><span class="error" id="${id}-run-error" role="alert"></span></div>
      <table id="${id}-table" tabindex="0"><caption>The last run: measured, and the twin's prediction from the same start state</caption>
        <thead><tr><th scope="col"></th><th scope="col">predicted (twin)</th><th scope="col">measured</th></tr></thead><tbody></tbody></table>
      <table id="${id}-notebook"></table>`;
    const $ = (s) => document.getElementById(`${id}-${s}`);
    this.$ = $;
    $("compute").addEventListener("click", () => this.compute());
    $("poles").addEventListener("keydown", (e) => { if (e.key === "Enter") this.compute(); });
    // a K and a prediction belong to the inputs they were computed from: a change makes them stale
    // a K and a prediction belong to the inputs they were computed from: new poles make K stale; a new tap,
    // target or start keeps K and predicts again (a warning that no longer holds goes with the old prediction)
    for (const f of ["poles", "tap", "target", "start"]) {
      const el = $(f); if (el) el.addEventListener("input", () => this.stale(f === "poles"));
    }
    $("replay").addEventListener("click", () => this.replay());
    $("spec").addEventListener("click", () => this.spec());
    $("run").addEventListener("click", () => this.run());
    $("off").addEventListener("click", () => this.live.command({ type: "stop" }).catch((e) => showError($("run-error"), e)));
    notebook.on(() => { renderTable($("notebook"), notebook.table(this.cfg.table)); this.showRun(notebook.latest(this.cfg.plan)); });
  }

  // the rig's limits (GET /api/limits, or the session's own): the fields' bounds, checked before anything is sent
  setLimits(lim) {
    const el = (f) => this.$(f);
    const moved = this.limits && String(this.limits.window_m) !== String(lim.window_m);
    this.limits = { window_m: [...lim.window_m] };
    if (moved) this.stale(false); // part (iii) starts mid-window: another window, another prediction
    // the tap: the largest a run may ask for (the regulator in the session may allow less: the rig says so)
    if (el("tap")) { const t = lim.tap_max_rad_s; el("tap").min = String(-t); el("tap").max = String(t); }
    if (el("target")) for (const f of ["target", "start"]) { el(f).min = String(lim.window_m[0]); el(f).max = String(lim.window_m[1]); }
  }

  stale(polesChanged) {
    const $ = this.$;
    clearTimeout(this.again);
    if (polesChanged && this.K) { this.K = null; $("K").textContent = "— (the poles changed: compute again)"; $("cl").textContent = ""; }
    const had = this.prediction || this.predicting || this.pending;
    this.prediction = null; this.predicting = null; this.pending = false;
    if (!had) return;
    if (!this.K) { $("warnings").textContent = "the prediction is for the old poles: compute again"; return; }
    $("warnings").textContent = "";
    this.pending = true;
    this.again = setTimeout(() => {
      this.pending = false;
      const f = this.inputs(); if (f) this.predict(f).catch((err) => showError($("poles-error"), err));
    }, 300);
  }

  async spec() {
    const $ = this.$;
    showError($("poles-error"));
    const f = nums({ overshoot_pct: `${this.id}-os`, settling_time_s: `${this.id}-ts` });
    if (!f) return;
    try {
      const r = await post("/api/poles/from-spec", { ...f, extra_poles: polesFromText($("extra").value) });
      $("spec-out").textContent = `ζ = ${fmt(r.zeta, 4)}, ω_n = ${fmt(r.omega_n_rad_s, 4)} rad/s`;
      $("poles").value = r.poles.filter((p) => p[1] >= 0).map(cx).join(", ").replace(/−/g, "-");
      this.stale(true);
    } catch (err) { showError($("poles-error"), err); }
  }

  // the tap (iii) or the target and start (iv), each checked against the rig's limits; null if any is wrong
  inputs() {
    const id = this.id;
    return this.cfg.controller === "regulator" ? nums({ tap: `${id}-tap` }) : nums({ target: `${id}-target`, start: `${id}-start` });
  }

  // where the run will start: part (iii)'s run re-centres the cart (mid-window), part (iv)'s moves it to "from"
  startM(f) {
    const w = (this.limits || window.gantry.limits).window_m;
    return this.cfg.controller === "regulator" ? 0.5 * (w[0] + w[1]) : f.start;
  }

  scenario(f) {
    const start = { x_m: this.startM(f) };
    return this.cfg.controller === "regulator"
      ? { controller: { type: "regulator", K: this.K }, tap: { alpha_dot_rad_s: f.tap, at_s: 0 }, start }
      : { controller: { type: "integral", K: this.K, target_m: f.target }, start };
  }

  // the twin's prediction of the run from where it starts; its warnings (each once) replace the last ones
  async predict(f) {
    const $ = this.$, req = { ...this.scenario(f), duration_s: this.cfg.duration, output_rate_hz: 200 };
    this.predicting = req;
    const p = await post("/api/simulate", req);
    if (this.predicting !== req) return; // the inputs changed meanwhile: a newer prediction is on its way
    this.predicting = null; this.prediction = p; this.shown = "prediction";
    const from = `from x_c = ${fmt(req.start.x_m, 3)} m`;
    const warn = p.events.map((e) => `predicted ${from}: ${e.kind.replace(/_/g, " ")} at ${fmt(e.t_s, 2)} s (${e.detail})`);
    if (p.metrics.voltage_std_last_2s_v > 0.5) {
      warn.push(`predicted ${from}: the voltage chatters at rest (std ${fmt(p.metrics.voltage_std_last_2s_v, 2)} V): gains this large were erratic on hardware`);
    }
    $("warnings").textContent = [...new Set(warn)].join(" · ");
    this.draw();
  }

  async compute() {
    const $ = this.$;
    showError($("poles-error")); showError($("run-error")); $("warnings").textContent = "";
    fieldError($("poles"), "");
    this.K = null; this.prediction = null; $("K").textContent = "—"; $("cl").textContent = "";
    const f = this.inputs();
    let poles;
    try { poles = polesFromText($("poles").value); } catch (err) { fieldError($("poles"), err.message); return; }
    if (!f) return;
    try {
      const g = await post("/api/gains", { controller: this.cfg.controller, poles });
      $("K").textContent = `[${g.K.map((k) => fmt(k, 2)).join(", ")}]`;
      $("cl").textContent = `closed-loop poles: ${g.closed_loop_poles.map(cx).join(", ")}`;
      this.K = g.K; this.computedFor = f;
      // the gains' own warnings are the twin's from x_c = 0: the page predicts from where the run starts instead
      await this.predict(f);
    } catch (err) { showError($("poles-error"), err); }
  }

  // the run: the server re-centres (or moves to the start), engages the law, taps at an exact sample
  // (part iii) or moves the cart (part iv), records, and measures beside the prediction from that state
  async run() {
    const $ = this.$;
    showError($("run-error"));
    const f = this.inputs();
    if (!f) return;
    if (!this.K) { showError($("run-error"), new Error("compute the gains first: Run uses exactly the K shown, from the poles above")); return; }
    const plan = this.cfg.controller === "regulator"
      ? { plan: "tap_response", K: this.K, alpha_dot_rad_s: f.tap, duration_s: this.cfg.duration }
      : { plan: "step_response", K: this.K, target_m: f.target, start_m: f.start, duration_s: this.cfg.duration };
    $("status").textContent = "run in progress…";
    try {
      const run = await this.nb.run(plan);
      $("status").textContent = `measured response overlaid on the prediction (run ${run.id})`;
    } catch (err) { showError($("run-error"), err); $("status").textContent = ""; }
  }

  showRun(run) {
    if (!run) return;
    this.lastRun = run; this.shown = "run";
    this.$("replay").disabled = !(run.result && run.result.series);
    this.draw(); this.table();
  }

  // the last run played back at its own speed on a drawing of the rig, the prediction as a ghost beside it
  replay() {
    const r = this.lastRun; if (!r || !r.result.series) return;
    const cv = this.$("rig"); cv.hidden = false;
    const lim = window.gantry.limits, view = new RigView(cv, lim);
    const m = r.result.series, p = r.prediction.series, t0 = m.t_s[0], t1 = m.t_s[m.t_s.length - 1];
    const start = performance.now();
    const step = (now) => {
      const t = Math.min(t1, t0 + (now - start) / 1000);
      view.draw(stateAt(t, m.t_s, m.x_m, m.alpha_rad, m.voltage_v), stateAt(t - t0 + p.t_s[0], p.t_s, p.x_m, p.alpha_rad, null),
        `t = ${(t - t0).toFixed(2)} s · measured (solid) and predicted (ghost)`);
      this.$("replay-info").textContent = t < t1 ? "replaying…" : "replayed";
      if (t < t1) requestAnimationFrame(step);
    };
    requestAnimationFrame(step);
  }

  draw() {
    // the last run against the twin's prediction from its own start state, or a new design's prediction
    const r = this.shown === "run" ? this.lastRun : null;
    const p = r ? r.prediction.series : this.prediction; if (!p) return;
    const deg = (a) => a.map((v) => (v * 180) / Math.PI);
    const traces = [
      { x: p.t_s, y: deg(p.alpha_rad), name: "α predicted (deg)", mode: "lines", line: { color: HUE.alpha } },
      { x: p.t_s, y: p.x_m, name: "x_c predicted (m)", mode: "lines", yaxis: "y2", line: { color: HUE.x } },
    ];
    if (r && r.result && r.result.series) {
      const m = r.result.series;
      traces.push({ x: m.t_s, y: deg(m.alpha_rad), name: "α measured (deg)", mode: "lines", line: { color: HUE.alpha, dash: "dash" } });
      traces.push({ x: m.t_s, y: m.x_m, name: "x_c measured (m)", mode: "lines", yaxis: "y2", line: { color: HUE.x, dash: "dash" } });
    }
    plot(`${this.id}-chart`, traces, {
      margin: { l: 56, r: 56, t: 20, b: 36 }, xaxis: { title: { text: "t (s)" } }, yaxis: { title: { text: "α (deg)" } },
      yaxis2: { title: { text: "x_c (m)" }, overlaying: "y", side: "right", showgrid: false, zeroline: false, tickmode: "auto", nticks: 6 }, legend: { orientation: "h", y: 1.15 },
    });
  }

  table() {
    const r = this.lastRun; if (!r) return;
    const m = r.result.metrics;
    // each settling time by its rule, as the server names it (the report's τ_s is the 5 %-of-peak one)
    const defs = r.result.definitions || {};
    const label = (k, fallback) => (defs[k] ? `${defs[k]} (s)` : fallback);
    const names = [["peak_alpha_deg", "peak |α| (deg)"],
      ["alpha_settling_time_s", label("alpha_settling_time_s", "α settling time τ_s, the report's: within 5 % of its peak (s)")],
      ["alpha_settling_time_peak_error_s", label("alpha_settling_time_peak_error_s", "α settling time, stepinfo rule: 5 % of the peak error about 0.5° (s)")],
      ["peak_voltage_v", "peak voltage (V)"],
      ["max_abs_x_m", "max |x_c| (m)"], ["x_overshoot_pct", "x_c overshoot (%)"],
      ["x_settling_time_s", label("x_settling_time_s", "x_c settling time: within 2 % of the move (s)")],
      ["x_final_m", "final x_c (m)"]].filter(([k]) => m[k]);
    this.$("table").tBodies[0].innerHTML = names.map(([k, label]) =>
      `<tr><td>${label}</td><td>${fmt(m[k].predicted)}</td><td>${fmt(m[k].measured)}</td></tr>`).join("");
  }
}
