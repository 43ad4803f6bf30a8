// The design explorer: a map of designs drawn as its cells stream in, the report's designs on it, auto-tune.
import { ApiError, cx, esc, fmt, post, showError } from "./api.js";
import { plot } from "./charts.js";
import { nums } from "./form.js";

const AXES = { zeta: "ζ (damping of the dominant pair)", omega_n_rad_s: "ω_n of the dominant pair (rad/s)",
  extra_scale: "speed of the extra poles (× the base pattern)" };
const METRICS = { settling_time_s: "settling time (s)", alpha_settling_time_s: "α settling time (s)",
  peak_voltage_v: "peak voltage (V)", chatter_v: "voltage rms at rest (V)", max_travel_m: "max travel (m)",
  x_overshoot_pct: "cart overshoot (%)", peak_alpha_deg: "peak α (deg)" };
const DEFAULTS = {
  regulator: { x: ["zeta", 0.4, 1.0, 25], y: ["omega_n_rad_s", 1.0, 8.0, 25], part: "part3" },
  integral: { x: ["omega_n_rad_s", 1.5, 5.0, 25], y: ["extra_scale", 0.4, 2.4, 25], part: "part4" },
};
const opts = (o, sel) => Object.entries(o).map(([k, v]) => `<option value="${k}"${k === sel ? " selected" : ""}>${esc(v)}</option>`).join("");

// the map's stream, line by line (newline-delimited JSON), to onLine as each arrives
async function streamLines(path, body, onLine) {
  const res = await fetch(path, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body) });
  if (!res.ok) {
    const data = await res.json().catch(() => null);
    const d = data && data.detail;
    throw new ApiError(res.status, Array.isArray(d) ? d.map((e) => `${e.loc.filter((p) => p !== "body").join(".")}: ${e.msg}`).join("; ")
      : String(d || `request failed (HTTP ${res.status})`), []);
  }
  const reader = res.body.getReader();
  const dec = new TextDecoder();
  let buf = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buf += dec.decode(value, { stream: true });
    let nl;
    while ((nl = buf.indexOf("\n")) >= 0) {
      const line = buf.slice(0, nl); buf = buf.slice(nl + 1);
      if (line.trim()) onLine(JSON.parse(line));
    }
  }
}

export class Explorer {
  constructor() {
    const el = document.getElementById("explore");
    el.innerHTML = `<h2>Design explorer: which poles can the rig carry?</h2>
      <p class="muted">Each cell is a run of the digital twin (saturation, encoder steps and the filtered velocity
        estimate included) in the lab's test: the tap of part (iii) or the 0.5 m move of part (iv).
        Crossed cells break a limit. Click a cell to load its poles into the part.</p>
      <div class="row">
        <label>Controller <select id="ex-controller"><option value="regulator">(iii) regulator, tap</option>
          <option value="integral">(iv) integral, 0.5 m move</option></select></label>
        <label>Colour by <select id="ex-metric">${opts(METRICS, "settling_time_s")}</select></label>
      </div>
      <div class="row">
        <label>x <select id="ex-x">${opts(AXES)}</select></label>
        <label>from <input id="ex-x-lo" type="number" step="any"></label><label>to <input id="ex-x-hi" type="number" step="any"></label>
        <label>points <input id="ex-x-n" type="number" min="2" max="50"></label>
      </div>
      <div class="row">
        <label>y <select id="ex-y">${opts(AXES)}</select></label>
        <label>from <input id="ex-y-lo" type="number" step="any"></label><label>to <input id="ex-y-hi" type="number" step="any"></label>
        <label>points <input id="ex-y-n" type="number" min="2" max="50"></label>
      </div>
      <div class="row">Limits:
        <label>|V| ≤ (share of 10 V) <input id="ex-vm" type="number" value="0.9" step="0.05" min="0.1" max="1"></label>
        <label>chatter ≤ (V rms) <input id="ex-chatter" type="number" value="0.5" step="0.1" min="0.01"></label>
        <label>overshoot ≤ (%) <input id="ex-os" type="number" value="5" step="1" min="0.1"></label>
      </div>
      <div class="row">
        <button id="ex-draw" type="button">Draw the map</button>
        <progress id="ex-progress" max="1" value="0" aria-label="map progress"></progress>
        <span id="ex-status" class="muted" aria-live="polite"></span>
        <button id="ex-tune" type="button">Auto-tune: the fastest design within the limits</button>
        <span class="error" id="ex-error" role="alert"></span>
      </div>
      <div id="ex-chart" class="chart tall" role="figure" aria-label="map of designs"><p class="placeholder">Choose the axes and draw the map: each cell is a twin run of that design.</p></div>
      <p id="ex-pick" aria-live="polite"></p>
      <div id="ex-tuned"></div>`;
    this.$ = (s) => document.getElementById(`ex-${s}`);
    this.$("controller").addEventListener("change", () => this.defaults());
    this.$("draw").addEventListener("click", () => this.draw());
    this.$("tune").addEventListener("click", () => this.tune());
    this.$("metric").addEventListener("change", () => this.paint());
    this.defaults();
  }

  defaults() {
    const d = DEFAULTS[this.$("controller").value];
    for (const ax of ["x", "y"]) {
      const [p, lo, hi, n] = d[ax];
      this.$(ax).value = p; this.$(`${ax}-lo`).value = lo; this.$(`${ax}-hi`).value = hi; this.$(`${ax}-n`).value = n;
    }
  }

  // null (each wrong field marked, nothing sent) unless every field is a number within its limits
  constraints() {
    return nums({ v_margin: "ex-vm", chatter_v: "ex-chatter", overshoot_pct: "ex-os" });
  }

  body() {
    const c = this.constraints(), ax = nums({ xlo: "ex-x-lo", xhi: "ex-x-hi", xn: "ex-x-n", ylo: "ex-y-lo", yhi: "ex-y-hi", yn: "ex-y-n" });
    if (!c || !ax) return null;
    const axis = (a) => ({ param: this.$(a).value, lo: ax[`${a}lo`], hi: ax[`${a}hi`], count: Math.round(ax[`${a}n`]) });
    return { controller: this.$("controller").value, x: axis("x"), y: axis("y"), metric: this.$("metric").value, constraints: c };
  }

  async draw() {
    showError(this.$("error"));
    const body = this.body();
    if (!body) return;
    this.head = null; this.cells = []; this.painted = Promise.resolve();
    this.$("progress").value = 0; this.$("status").textContent = "starting the twin runs…";
    this.$("draw").disabled = true;
    try {
      await streamLines("/api/explore", body, (msg) => {
        if (msg.type === "map") { this.head = msg; this.cells = new Array(msg.cells).fill(null); this.paint(); }
        else if (msg.type === "cells") {
          msg.cells.forEach((c, i) => { this.cells[msg.start + i] = c; });
          this.$("progress").value = msg.progress;
          this.$("status").textContent = `${Math.round(100 * msg.progress)} % of ${this.head.cells} designs`;
          this.paint();
        } else if (msg.type === "done") {  // said once the map shows every cell (the last paint drawn)
          const said = `${msg.runs} twin runs in ${fmt(msg.elapsed_s, 2)} s`;
          this.painted.then(() => { this.$("status").textContent = said; });
        } else if (msg.type === "error") throw new ApiError(msg.status, String(msg.detail), []);
      });
    } catch (err) { showError(this.$("error"), err); this.$("status").textContent = ""; }
    this.$("draw").disabled = false;
  }

  paint() {
    const h = this.head;
    if (!h) return;
    const metric = this.$("metric").value;
    const nx = h.x.values.length, ny = h.y.values.length;
    const z = [], bad = { x: [], y: [], text: [] };
    for (let r = 0; r < ny; r++) {
      const row = [];
      for (let c = 0; c < nx; c++) {
        const cell = this.cells[r * nx + c];
        const v = cell ? cell.m[metric] : null;
        row.push(v);
        if (cell && cell.b.length) { bad.x.push(h.x.values[c]); bad.y.push(h.y.values[r]); bad.text.push(cell.b.join(", ")); }
      }
      z.push(row);
    }
    const pins = h.pins;
    const traces = [
      { type: "heatmap", x: h.x.values, y: h.y.values, z, colorscale: "Viridis", reversescale: metric.includes("settling"),
        colorbar: { title: { text: METRICS[metric], side: "right" } }, hovertemplate: `%{x:.3g}, %{y:.3g}: %{z:.3g}<extra></extra>` },
      { type: "scatter", mode: "markers", x: bad.x, y: bad.y, text: bad.text, name: "breaks a limit",
        marker: { symbol: "x-thin", size: 9, line: { width: 1.5, color: "#b3261e" } }, hovertemplate: "breaks: %{text}<extra></extra>" },
      { type: "scatter", mode: "markers+text", x: pins.map((p) => p.x), y: pins.map((p) => p.y), text: pins.map((p) => p.name),
        textposition: "top center", name: "the report's designs",
        marker: { symbol: "star", size: 14, color: pins.map((p) => (p.feasible ? "#1c7c3a" : "#b3261e")), line: { color: "#fff", width: 1 } },
        hovertemplate: "%{text}<extra></extra>" },
    ];
    const layout = { margin: { l: 60, r: 10, t: 10, b: 45 }, showlegend: true, legend: { orientation: "h", y: -0.2 },
      xaxis: { title: { text: AXES[h.x.param] } }, yaxis: { title: { text: AXES[h.y.param] } } };
    const el = this.$("chart");
    this.painted = plot(el.id, traces, layout).then(() => this.clicks(el), (err) => showError(this.$("error"), err));
    this.$("chart").setAttribute("aria-label", `map of ${h.cells} designs, ${bad.x.length} of the computed ones break a limit; ` +
      pins.map((p) => `${p.name} ${p.feasible ? "feasible" : `breaks ${p.broken.join(", ")}`}`).join("; "));
  }

  clicks(el) {
    if (!el.dataset.clicks) {
      el.dataset.clicks = "1";
      el.on("plotly_click", (ev) => this.pick(ev.points[0]));
    }
  }

  cellAt(pt) {
    const h = this.head;
    const c = h.x.values.indexOf(pt.x), r = h.y.values.indexOf(pt.y);
    return c >= 0 && r >= 0 ? this.cells[r * h.x.values.length + c] : null;
  }

  pick(pt) {
    const pin = this.head.pins.find((p) => p.x === pt.x && p.y === pt.y);
    const cell = pin ? { p: pin.poles, b: pin.broken, m: pin.metrics } : this.cellAt(pt);
    if (!cell) return;
    this.load(this.head.controller, cell.p, cell.b.length ? `breaks: ${cell.b.join(", ")}` : "within every limit", cell.m);
  }

  // the poles (upper half of each pair) into part (iii) or (iv), and that part shown
  load(controller, poles, verdict, m) {
    const part = DEFAULTS[controller].part;
    const text = poles.filter((p) => p[1] >= 0).map(cx).join(", ").replace(/−/g, "-");
    document.getElementById(`${part}-poles`).value = text;
    document.getElementById(`${part}-poles`).dispatchEvent(new Event("input"));
    this.$("pick").textContent = `Loaded into ${part === "part3" ? "part (iii)" : "part (iv)"}: ${text} — ${verdict}` +
      (m ? `; settling ${fmt(m.settling_time_s, 2)} s, peak ${fmt(m.peak_voltage_v, 1)} V` : "");
  }

  async tune() {
    showError(this.$("error"));
    const controller = this.$("controller").value, constraints = this.constraints();
    if (!constraints) return;
    this.$("tuned").textContent = "auto-tune: searching on the twin…";
    this.$("tune").disabled = true;
    try {
      const t = await post("/api/autotune", { controller, constraints });
      if (!t.best) { this.$("tuned").textContent = `auto-tune: ${t.explanation}`; return; }
      const b = t.best;
      this.$("tuned").innerHTML = `<p><strong>Auto-tune</strong> (${t.runs} twin runs, ${fmt(t.elapsed_s, 1)} s):
        ζ = ${fmt(b.zeta, 3)}, ω_n = ${fmt(b.omega_n_rad_s, 3)} rad/s, extra poles × ${fmt(b.extra_scale, 2)};
        poles ${b.poles.filter((p) => p[1] >= 0).map(cx).join(", ")}; K = [${b.K.map((k) => fmt(k, 2)).join(", ")}].
        ${esc(t.explanation)}. Limited by: <strong>${esc(t.limited_by)}</strong>.</p>
        <button type="button" id="ex-load-tuned">Load these poles</button>`;
      document.getElementById("ex-load-tuned").addEventListener("click", () => this.load(controller, b.poles, "auto-tuned", b.metrics));
    } catch (err) { showError(this.$("error"), err); this.$("tuned").textContent = ""; }
    finally { this.$("tune").disabled = false; }
  }
}
