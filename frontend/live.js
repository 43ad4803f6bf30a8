// The live session: websocket stream, operator/observer role, state and events, the rolling charts.
import { post } from "./api.js";

const WINDOW_S = 30;
const KEEP_S = 600; // samples kept in the page for the live charts (pause never loses data)

export class Live {
  constructor() {
    this.session = null; this.token = null; this.role = null; this.ws = null;
    this.t = []; this.x = []; this.alpha = []; this.v = [];
    this.paused = false; this.listeners = new Set(); this.vmax = 10;
    this.heartbeat = null; this.dirty = false;
  }

  on(fn) { this.listeners.add(fn); }
  emit(msg) { for (const fn of this.listeners) fn(msg); }
  get isOperator() { return this.role === "operator"; }
  get latestT() { return this.t.length ? this.t[this.t.length - 1] : 0; }

  async start(backend) {
    const s = await post("/api/sessions", { backend });
    sessionStorage.setItem(`gantry-token-${s.id}`, s.operator_token);
    this.connect(s.id, s.operator_token);
    return s;
  }

  watch(id) { this.connect(id, sessionStorage.getItem(`gantry-token-${id}`)); }

  connect(id, token) {
    if (this.ws) this.ws.close();
    this.t = []; this.x = []; this.alpha = []; this.v = [];
    this.token = token || null;
    // the token goes as the first message, never in the URL (URLs end up in logs)
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/sessions/${id}/stream`);
    this.ws = ws;
    const auth = this.token;
    ws.onopen = () => { if (auth) ws.send(JSON.stringify({ type: "auth", token: auth })); };
    ws.onmessage = (ev) => this.receive(JSON.parse(ev.data));
    ws.onclose = (ev) => { if (this.ws === ws) this.emit({ type: "closed", reason: ev.reason || "stream closed" }); };
    clearInterval(this.heartbeat);
    if (this.token) {
      this.heartbeat = setInterval(() => { if (ws.readyState === 1) ws.send('{"type":"heartbeat"}'); }, 200);
    }
  }

  receive(msg) {
    if (msg.type === "samples") {
      this.t.push(...msg.t_s); this.x.push(...msg.x_m); this.alpha.push(...msg.alpha_rad); this.v.push(...msg.voltage_v);
      const cut = this.t.findIndex((tt) => tt >= this.latestT - KEEP_S);
      if (cut > 2000) for (const a of [this.t, this.x, this.alpha, this.v]) a.splice(0, cut);
      this.dirty = true;
    } else if (msg.type === "hello" || msg.type === "state") {
      if (msg.type === "hello" && (msg.role === "operator" || !this.token)) this.role = msg.role;
      this.session = msg; this.vmax = msg.v_max;
    }
    this.emit(msg);
  }

  command(body) {
    if (!this.session) return Promise.reject(new Error("start or watch a session first"));
    return post(`/api/sessions/${this.session.id}/commands`, body, this.token);
  }
}

const layout = (title, unit, extra = {}) => ({
  margin: { l: 56, r: 12, t: 22, b: 26 }, title: { text: title, font: { size: 13 }, x: 0.01 },
  xaxis: { title: { text: "" }, showgrid: true }, yaxis: { title: { text: unit } }, showlegend: false, ...extra,
});

export class LiveCharts {
  constructor(live) {
    this.live = live;
    this.ids = ["chart-alpha", "chart-x", "chart-v"];
    const opts = { responsive: true, displaylogo: false };
    Plotly.newPlot("chart-alpha", [{ x: [], y: [], mode: "lines", line: { width: 1.5 } }], layout("α (deg)", "deg"), opts);
    Plotly.newPlot("chart-x", [{ x: [], y: [], mode: "lines", line: { width: 1.5, color: "#2c7d35" } }], layout("x_c (m)", "m"), opts);
    Plotly.newPlot("chart-v", [{ x: [], y: [], mode: "lines", line: { width: 1.2, color: "#b35a0b" } }], layout("voltage (V)", "V"), opts);
    setInterval(() => this.draw(), 100);
  }

  draw() {
    const L = this.live;
    if (this.live.paused || !L.dirty || !L.t.length) return;
    L.dirty = false;
    const t1 = L.latestT, t0 = Math.max(0, t1 - WINDOW_S);
    let i0 = L.t.findIndex((tt) => tt >= t0); if (i0 < 0) i0 = 0;
    const t = L.t.slice(i0);
    const range = [t0, Math.max(t1, t0 + WINDOW_S)];
    const vm = L.vmax;
    const limits = [-vm, vm].map((y) => ({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y,
      line: { dash: "dash", color: "#b3261e", width: 1 } }));
    Plotly.react("chart-alpha", [{ x: t, y: L.alpha.slice(i0).map((a) => (a * 180) / Math.PI), mode: "lines", line: { width: 1.5 } }],
      layout("α (deg)", "deg", { xaxis: { range } }));
    Plotly.react("chart-x", [{ x: t, y: L.x.slice(i0), mode: "lines", line: { width: 1.5, color: "#2c7d35" } }],
      layout("x_c (m)", "m", { xaxis: { range } }));
    Plotly.react("chart-v", [{ x: t, y: L.v.slice(i0), mode: "lines", line: { width: 1.2, color: "#b35a0b" } }],
      layout(`voltage (V), limits ±${vm} V`, "V", { xaxis: { range }, yaxis: { range: [-vm * 1.15, vm * 1.15] }, shapes: limits }));
  }
}
