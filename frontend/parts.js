// Parts (i) and (ii): the model and free swing; the Bode plot and the sine tests.
import { cx, fmt, post, showError } from "./api.js";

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
  constructor(live, state) {
    this.live = live; this.state = state;
    $("model-form").addEventListener("submit", (e) => { e.preventDefault(); this.load(); });
    $("release").addEventListener("click", () => this.swing(true));
    $("free-swing").addEventListener("click", () => this.swing(false));
    $("analyse-swing").addEventListener("click", () => this.analyse());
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
      this.table1();
      this.state.onModel.forEach((fn) => fn(m));
    } catch (err) { showError($("model-error"), err); }
  }

  async swing(release) {
    showError($("swing-error"));
    try {
      const body = release ? { type: "release", alpha0_deg: Number($("alpha0").value) } : { type: "free_swing" };
      await this.live.command(body);
      this.swingStart = this.live.latestT;
    } catch (err) { showError($("swing-error"), err); }
  }

  async analyse() {
    showError($("swing-error"));
    try {
      const d = this.live.since(this.swingStart ?? 0);
      const r = await post("/api/analysis/free-swing", { t_s: d.t, alpha_rad: d.alpha });
      this.measured = r;
      this.table1();
    } catch (err) { showError($("swing-error"), err); }
  }

  table1() {
    const m = this.state.model, r = this.measured;
    const rows = [["ω_p from eq. (11)", fmt(m && m.omega_p_rad_s, 4)],
      ["ω_p from the free swing (mean period between peaks)", r ? fmt(r.omega_p_rad_s, 4) : "—"],
      ["difference (%)", r && m ? fmt((100 * (r.omega_p_rad_s - m.omega_p_rad_s)) / m.omega_p_rad_s, 2) : "—"],
      ["damping ratio (log decrement)", r ? fmt(r.damping_ratio, 4) : "—"]];
    $("table1").tBodies[0].innerHTML = rows.map(([a, b]) => `<tr><td>${a}</td><td>${b}</td></tr>`).join("");
  }
}

export class BodePart {
  constructor(live, state) {
    this.live = live; this.state = state; this.points = [];
    state.onModel.push(() => this.load());
    for (const b of document.querySelectorAll(".preset")) {
      b.addEventListener("click", () => {
        $("sine-omega").value = b.dataset.omega === "wn" ? fmt(this.wn, 4) : b.dataset.omega;
      });
    }
    $("run-sine").addEventListener("click", () => this.run());
  }

  async load() {
    const body = { omega_min_rad_s: 0.5, omega_max_rad_s: 50, points: 500, model: {
      pendulum: $("pendulum").value, cart_weight: $("cart-weight").checked } };
    const b = await post("/api/bode", body);
    this.bode = b; this.wn = b.omega_n_rad_s;
    $("preset-wn").textContent = `ω_n = ${fmt(this.wn, 3)}`;
    this.draw();
  }

  draw() {
    const b = this.bode; if (!b) return;
    const traces = [
      { x: b.omega_rad_s, y: b.magnitude_db, name: "|G| model (dB)", mode: "lines" },
      { x: b.omega_rad_s, y: b.phase_deg, name: "phase model (deg)", mode: "lines", yaxis: "y2", xaxis: "x2" },
      { x: this.points.map((p) => p.omega_rad_s), y: this.points.map((p) => p.gain_db), name: "measured |G| (dB)",
        mode: "markers", marker: { size: 11, color: "#b3261e", symbol: "x" } },
    ];
    const wnLine = (yref) => ({ type: "line", x0: this.wn, x1: this.wn, yref, y0: 0, y1: 1, line: { dash: "dot", color: "#555" } });
    Plotly.react("chart-bode", traces, {
      margin: { l: 60, r: 20, t: 24, b: 40 }, grid: { rows: 2, columns: 1, pattern: "independent" },
      xaxis: { type: "log", title: { text: "" } }, xaxis2: { type: "log", title: { text: "ω (rad/s)" } },
      yaxis: { title: { text: "|G| (dB)" } }, yaxis2: { title: { text: "phase (deg)" } },
      shapes: [wnLine("y domain"), wnLine("y2 domain")], legend: { orientation: "h", y: 1.12 },
      annotations: [{ x: Math.log10(this.wn), y: 1, yref: "y domain", text: `ω_n ${fmt(this.wn, 3)} rad/s`, showarrow: false, xanchor: "left" }],
    }, { responsive: true, displaylogo: false });
  }

  async run() {
    showError($("sine-error"));
    const amplitude_v = Number($("sine-amp").value), omega_rad_s = Number($("sine-omega").value);
    const length = Number($("sine-length").value);
    try {
      await this.live.command({ type: "sine", amplitude_v, omega_rad_s });
      const t0 = this.live.latestT;
      $("sine-status").textContent = `driving ${amplitude_v} V at ${omega_rad_s} rad/s for ${length} s…`;
      await this.live.waitUntil(t0 + length, "sine");
      await this.live.command({ type: "stop" });
      const d = this.live.since(t0, t0 + length);
      const r = await post("/api/analysis/sine", { t_s: d.t, alpha_rad: d.alpha, voltage_v: d.v, omega_rad_s,
        steady_after_s: length / 2 });
      this.points.push(r);
      $("sine-status").textContent = `measured |G| = ${fmt(r.gain, 4)} rad/V at ${omega_rad_s} rad/s`;
      this.table();
      this.draw();
    } catch (err) { showError($("sine-error"), err); $("sine-status").textContent = ""; }
  }

  table() {
    $("table4").tBodies[0].innerHTML = this.points.map((p) => `<tr><td>${fmt(p.omega_rad_s, 4)}</td>` +
      `<td>${fmt(p.model_magnitude, 4)}</td><td>${fmt(p.gain, 4)}</td><td>${fmt(p.model_magnitude_db, 2)}</td>` +
      `<td>${fmt(p.gain_db, 2)}</td><td>${fmt(p.phase_deg, 1)}</td></tr>`).join("");
  }
}
