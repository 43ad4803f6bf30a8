// The inverted pendulum (the SIP on the same cart): a twin session of its own (kind ip02_sip), its balance
// designed (POST /api/gains, controller "balance": the courseware's LQR about upright), engaged, tapped and
// measured beside the twin's prediction (the balance_tap run). The tab's text is the lab's own (GET /api/labs).
import { api, cx, esc, fmt, get, post, showError } from "./api.js";
import { HUE, plot } from "./charts.js";
import { nums } from "./form.js";
import { Live } from "./live.js";
import { renderTable } from "./notebook.js";

const $ = (id) => document.getElementById(id);
const DEG = 180 / Math.PI;
const up = (a) => { const e = (a - Math.PI) % (2 * Math.PI); return (e < -Math.PI ? e + 2 * Math.PI : e >= Math.PI ? e - 2 * Math.PI : e) * DEG; };
const SHOW_S = 15;

export class Inverted {
  constructor(notebook) {
    this.nb = notebook; this.live = new Live(); this.K = null; this.drawn = 0;
    $("inverted").innerHTML = `<h2 id="inv-title">Balance on the inverted pendulum</h2><p id="inv-text" class="muted"></p>
      <div class="row">
        <label>Start, from upright (°) <input id="inv-start" type="number" value="5" step="1" min="-45" max="45"></label>
        <button id="inv-open" type="button">Open the inverted pendulum (twin)</button>
        <button id="inv-close" type="button" hidden>Close it</button>
        <span id="inv-state" class="muted" aria-live="polite"></span>
      </div>
      <div class="row">
        <label>Q diagonal <input id="inv-q" type="text" value="35, 350, 0.1, 0.1" size="16"></label>
        <label>R <input id="inv-r" type="number" value="0.02" step="0.01" min="0.0001"></label>
        <button id="inv-design" type="button">Design the balance (LQR)</button>
        <button id="inv-tune" type="button">Auto-tune Q and R</button>
        <span id="inv-gains" class="muted" aria-live="polite"></span>
      </div>
      <div class="row">
        <button id="inv-balance" type="button" disabled>Balance</button>
        <button id="inv-tap" type="button" disabled>Tap π/2 rad/s</button>
        <button id="inv-raise" type="button" disabled>Stop and raise it again</button>
        <button id="inv-run" type="button" disabled>Run the balance test</button>
        <span id="inv-status" class="muted" aria-live="polite"></span><span class="error" id="inv-error" role="alert"></span>
      </div>
      <div id="inv-chart" class="chart mid" role="figure" aria-label="the pendulum's angle from upright and the cart's position, the last 15 s">
        <p class="placeholder">Open the inverted pendulum to see its angle from upright and the cart, live.</p></div>
      <table id="inv-table"></table>`;
    $("inv-open").addEventListener("click", () => this.open());
    $("inv-close").addEventListener("click", () => this.close());
    $("inv-design").addEventListener("click", () => this.design());
    $("inv-tune").addEventListener("click", () => this.tune());
    $("inv-balance").addEventListener("click", () => this.act(() => this.live.command({ type: "balance", K: this.K })));
    $("inv-tap").addEventListener("click", () => this.act(() => this.live.command({ type: "tap", alpha_dot_rad_s: Math.PI / 2 })));
    $("inv-raise").addEventListener("click", () => this.act(async () => {
      await this.live.command({ type: "stop" });
      return this.live.command({ type: "raise", alpha_deg: Number($("inv-start").value) || 0 });
    }));
    $("inv-run").addEventListener("click", () => this.run());
    this.live.on((msg) => { if (msg.type === "state" || msg.type === "hello" || msg.type === "event") this.show(msg); });
    notebook.on((nb) => renderTable($("inv-table"), nb.tables.find((t) => t.id === "tableS") || {
      id: "tableS", title: "Table S - the balance tapped: the twin (predicted) and the experiment", columns: ["run"], rows: [] }));
    setInterval(() => this.draw(), 300);
    get("/api/labs").then((labs) => { // the lab's own words (its part's heading and text come from labs.js)
      const lab = labs.find((l) => l.key === "inverted");
      if (lab) $("inv-text").textContent = lab.text;
    }).catch((e) => showError($("inv-error"), e));
  }

  async open() {
    showError($("inv-error"));
    const f = nums({ start: "inv-start" });
    if (!f) return;
    try {
      this.session = await this.live.start("sim", undefined, undefined, { kind: "ip02_sip", alpha0_deg: f.start });
      $("inv-open").hidden = true; $("inv-close").hidden = false;
      if (!this.K) await this.design();
      this.enable();
    } catch (e) { showError($("inv-error"), e); }
  }

  async close() {
    const s = this.live.session;
    if (s) await api("DELETE", `/api/sessions/${s.id}`, undefined, this.live.token).catch(() => {});
    if (this.live.ws) this.live.ws.close();
    this.live.session = null; this.session = null;
    $("inv-open").hidden = false; $("inv-close").hidden = true; $("inv-state").textContent = "";
    this.enable();
  }

  enable() {
    const on = !!this.live.session && !!this.K;
    for (const id of ["inv-balance", "inv-tap", "inv-raise", "inv-run"]) $(id).disabled = !on;
  }

  async design() {
    showError($("inv-error"));
    const q = $("inv-q").value.split(/[,\s]+/).filter(Boolean).map(Number);
    const R = Number($("inv-r").value);
    if (q.length !== 4 || q.some((v) => !Number.isFinite(v) || v < 0) || !(R > 0)) {
      showError($("inv-error"), new Error("Q: four numbers ≥ 0, and R > 0"));
      return;
    }
    const Q = q.map((v, i) => q.map((_, j) => (i === j ? v : 0)));
    try {
      const g = await post("/api/gains", { controller: "balance", method: "lqr", Q, R });
      this.K = g.K;
      $("inv-gains").innerHTML = `K = [${g.K.map((k) => fmt(k, 2)).join(", ")}]; poles ${g.closed_loop_poles.map(cx).join(", ")}` +
        (g.warnings.length ? `<br>${g.warnings.map(esc).join("<br>")}` : "");
      this.enable();
    } catch (e) { showError($("inv-error"), e); }
  }

  // the map of the weight on α by R (POST /api/explore/balance): the balance that settles a π/2 tap soonest
  async tune() {
    showError($("inv-error"));
    $("inv-gains").textContent = "mapping Q and R on the twin…";
    try {
      const m = await post("/api/explore/balance", {});
      if (!m.best) throw new Error(`none of the ${m.cells.length} designs recovers the tap with the margins`);
      const q = $("inv-q").value.split(/[,\s]+/).filter(Boolean).map(Number);
      q[1] = Number(m.best.inputs.q_alpha.toPrecision(4));
      $("inv-q").value = q.join(", "); $("inv-r").value = String(Number(m.best.inputs.R.toPrecision(4)));
      await this.design();
      $("inv-status").textContent = `auto-tuned (${m.feasible} of ${m.cells.length} designs feasible): the twin settles the tap in ` +
        `${fmt(m.best.metrics.alpha_settling_time_s, 2)} s, peak ${fmt(m.best.metrics.peak_alpha_deg, 1)}°, the cart ${fmt(m.best.metrics.max_travel_m, 3)} m`;
    } catch (e) { showError($("inv-error"), e); }
  }

  async act(fn) {
    showError($("inv-error"));
    try { const r = await fn(); $("inv-status").textContent = (r && r.warnings && r.warnings.join("; ")) || ""; } catch (e) { showError($("inv-error"), e); }
  }

  async run() {
    showError($("inv-error"));
    $("inv-status").textContent = "running the balance test…";
    try {
      const r = await post(`/api/sessions/${this.live.session.id}/runs`, { plan: "balance_tap", K: this.K, notebook_id: this.nb.id }, this.live.token);
      let run;
      do { await new Promise((ok) => setTimeout(ok, 500)); run = await get(`/api/runs/${r.id}`); } while (!["done", "failed", "interrupted"].includes(run.state));
      await this.nb.refresh();
      if (run.state !== "done") throw new Error(`the balance test ${run.state}: ${run.reason}`);
      const m = run.result.metrics;
      $("inv-status").textContent = `recovered: peak ${fmt(m.peak_alpha_deg.measured, 2)}° from upright (twin ${fmt(m.peak_alpha_deg.predicted, 2)}°), the cart ${fmt(m.max_travel_m.measured, 3)} m (twin ${fmt(m.max_travel_m.predicted, 3)} m)`;
    } catch (e) { $("inv-status").textContent = ""; showError($("inv-error"), e); }
  }

  show(msg) {
    if (msg.type === "event") { $("inv-status").textContent = `${msg.kind.replace(/_/g, " ")}: ${msg.detail}`; return; }
    const s = this.live.session;
    if (!s || s.kind !== "ip02_sip") return;
    const what = s.held_up ? "held up by the twin's hand" : s.balance_engaged ? "balanced" : s.mode;
    $("inv-state").textContent = `${s.state}, ${what}`;
  }

  draw() {
    const L = this.live;
    if ($("inverted").hidden || !L.session || L.t.length === 0 || L.t.length === this.drawn) return;
    this.drawn = L.t.length;
    const t1 = L.latestT, i0 = Math.max(0, L.t.findIndex((t) => t >= t1 - SHOW_S));
    // a fallen pendulum is off the chart: a gap, not a line wrapping at ±180°
    const t = L.t.slice(i0), a = L.alpha.slice(i0).map((v) => { const d = up(v); return Math.abs(d) > 30 ? null : d; });
    const x = L.x.slice(i0);
    plot("inv-chart", [
      { x: t, y: a, name: "α from upright (°)", line: { color: HUE.alpha } },
      { x: t, y: x, name: "x_c (m)", yaxis: "y2", line: { color: HUE.x } },
    ], { margin: { t: 10, r: 60, b: 40, l: 60 }, xaxis: { title: { text: "t (s)" } },
      yaxis: { title: { text: "α from upright (°)" }, range: [-25, 25] },
      yaxis2: { title: { text: "x_c (m)" }, overlaying: "y", side: "right", range: [-0.4, 0.4] }, showlegend: true });
  }
}
