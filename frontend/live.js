// The live session: websocket stream, operator/observer role, state and events; the live strips and the rig
// drawn at the display's frame rate (requestAnimationFrame), from the full-rate samples kept here; for a
// reader who asked their system for less motion (prefers-reduced-motion), four times a second instead.
import { post } from "./api.js";
import { RigView, stateAt } from "./rig.js";
import { StripChart } from "./strip.js";

const WINDOW_S = 30;
const KEEP_S = 600; // samples kept in the page for the live charts (pause never loses data)
const LAG_S = 0.08; // the rig is drawn this far behind the newest sample, so there is a sample either side
// prefers-reduced-motion: the strips step and the cart moves four times a second, not scrolling at the frame
// rate (WCAG 2.3.3); the page then draws a sixteenth of the frames (a headless browser's CPU in the tests too)
const REDUCED_FRAME_MS = 250;
const REDUCED = window.matchMedia("(prefers-reduced-motion: reduce)");

export class Live {
  constructor() {
    this.session = null; this.token = null; this.role = null; this.ws = null;
    this.t = []; this.x = []; this.alpha = []; this.v = [];
    this.paused = false; this.listeners = new Set(); this.vmax = 10;
    this.heartbeat = null; this.dirty = false;
    this.removed = 0; // samples cut from the front of the arrays (the charts' cursors are absolute)
    this.shadow = { t: [], x: [], alpha: [], removed: 0 }; // the shadow twin's residual, while a law runs
    this.rate = 1; this.arrived = null; // session seconds per wall second (a twin may run faster), and when
  }

  on(fn) { this.listeners.add(fn); }
  emit(msg) { for (const fn of this.listeners) fn(msg); }
  get isOperator() { return this.role === "operator"; }
  get latestT() { return this.t.length ? this.t[this.t.length - 1] : 0; }

  // a session on this server's twin or board, or (rig) on a lab rig that a rig agent serves through the broker
  async start(backend, person, rig, extra = {}) {
    const s = await post("/api/sessions", rig ? { rig } : { backend, ...extra }, person);
    sessionStorage.setItem(`gantry-token-${s.id}`, s.operator_token);
    this.connect(s.id, s.operator_token);
    return s;
  }

  watch(id) { this.connect(id, sessionStorage.getItem(`gantry-token-${id}`)); }

  connect(id, token, again = false) {
    if (this.ws) this.ws.close();
    if (!again) this.retries = 0;
    this.t = []; this.x = []; this.alpha = []; this.v = []; this.removed = 0; this.arrived = null; this.rate = 1;
    this.shadow = { t: [], x: [], alpha: [], removed: 0 };
    this.token = token || null;
    // the token goes as the first message, never in the URL (URLs end up in logs)
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/sessions/${id}/stream`);
    this.ws = ws;
    const auth = this.token;
    ws.onopen = () => { if (auth) ws.send(JSON.stringify({ type: "auth", token: auth })); };
    ws.onmessage = (ev) => this.receive(JSON.parse(ev.data));
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.emit({ type: "closed", reason: ev.reason || "stream closed" });
      // the operator's connection lost (a network drop, a server restart): back in a second, and again, while the
      // twin holds for them; a wrong token or a session that is gone (4403, 4404) or closed is the end
      const s = this.session;
      if (auth && ev.code < 4000 && s && s.id === id && s.state !== "closed") {
        this.retries = (this.retries || 0) + 1;
        if (this.retries <= 90) setTimeout(() => { if (this.ws === ws) this.connect(id, auth, true); }, 1000);
      }
    };
    clearInterval(this.heartbeat);
    if (this.token) {
      this.heartbeat = setInterval(() => { if (ws.readyState === 1) ws.send('{"type":"heartbeat"}'); }, 200);
    }
  }

  receive(msg) {
    if (msg.type === "samples") {
      const before = this.latestT, now = performance.now();
      this.t.push(...msg.t_s); this.x.push(...msg.x_m); this.alpha.push(...msg.alpha_rad); this.v.push(...msg.voltage_v);
      if (this.arrived && now > this.arrived.wall) {
        const r = (this.latestT - before) / ((now - this.arrived.wall) / 1000);
        if (r > 0 && r < 50) this.rate = 0.9 * this.rate + 0.1 * r;
      }
      this.arrived = { wall: now, t: this.latestT };
      if (this.t[0] < this.latestT - KEEP_S - 10) { // cut in large blocks: the arrays shift seldom
        const cut = this.t.findIndex((tt) => tt >= this.latestT - KEEP_S);
        for (const a of [this.t, this.x, this.alpha, this.v]) a.splice(0, cut);
        this.removed += cut;
      }
      this.dirty = true;
    } else if (msg.type === "shadow") {
      const sh = this.shadow;
      sh.t.push(msg.t_s); sh.x.push(msg.x_res_m); sh.alpha.push(msg.alpha_res_rad);
      if (sh.t.length > 20000) { for (const a of [sh.t, sh.x, sh.alpha]) a.splice(0, 5000); sh.removed += 5000; }
    } else if (msg.type === "hello" || msg.type === "state") {
      if (msg.type === "hello" && (msg.role === "operator" || !this.token)) { this.role = msg.role; this.retries = 0; }
      this.session = msg; this.vmax = msg.v_max;
    }
    this.emit(msg);
  }

  command(body) {
    if (!this.session) return Promise.reject(new Error("start or watch a session first"));
    return post(`/api/sessions/${this.session.id}/commands`, body, this.token);
  }
}

const DEG = 180 / Math.PI;
const ALPHA_STEPS = [2, 5, 10, 20, 45, 90, 180]; // deg: the α strip's range grows through these (never shrinks in a session)

// the live strips and the rig, drawn in one requestAnimationFrame loop: only what moved is drawn
export class LiveView {
  constructor(live, limits) {
    this.live = live; this.limits = limits; this.frames = 0;
    const L = () => this.limits;
    const strip = (id, o) => new StripChart(document.getElementById(id), { windowS: WINDOW_S, ...o });
    this.strips = [
      [strip("chart-alpha", { title: () => "α (deg)", color: "#0b5fb3", scale: (a) => a * DEG, initial: [-5, 5],
        range: (lo, hi) => { const need = Math.max(Math.abs(lo), Math.abs(hi)); const s = ALPHA_STEPS.find((v) => v >= need) || 180; return [-s, s]; } }),
      () => live.alpha],
      [strip("chart-x", { title: () => "x_c (m), the travel window dashed", color: "#2c7d35", scale: (v) => v,
        initial: [-0.3, 0.7], range: (lo, hi, r) => [Math.min(r[0], Math.floor(lo * 10) / 10), Math.max(r[1], Math.ceil(hi * 10) / 10)],
        lines: () => L().window_m.map((y) => ({ y, color: "#0b5fb3" })) }), () => live.x],
      [strip("chart-v", { title: () => `voltage (V), limits ±${L().v_max} V`, color: "#b35a0b", scale: (v) => v,
        initial: [-11.5, 11.5], range: (lo, hi, r) => r, lines: () => [-1, 1].map((s) => ({ y: s * L().v_max, color: "#b3261e" })) }),
      () => live.v],
    ];
    // the shadow twin's residual (measured minus the model fed with the same volts), while a law runs
    const sym = (lo, hi, r) => { const m = Math.max(Math.abs(lo), Math.abs(hi), r[1]); return [-m * 1.25, m * 1.25]; };
    this.residual = [
      [strip("chart-res-x", { title: () => "shadow residual x_c (mm), bound ±1 mm dashed", color: "#2c7d35", scale: (v) => v * 1e3,
        initial: [-2, 2], range: sym, lines: () => [-1, 1].map((y) => ({ y, color: "#b3261e" })) }), () => live.shadow.x],
      [strip("chart-res-a", { title: () => "shadow residual α (deg), bound ±0.5° dashed", color: "#0b5fb3", scale: (a) => a * DEG,
        initial: [-1, 1], range: sym, lines: () => [-0.5, 0.5].map((y) => ({ y, color: "#b3261e" })) }), () => live.shadow.alpha],
    ];
    this.rig = new RigView(document.getElementById("rig"), limits);
    this.shown = null; // the session time the rig shows (runs at the stream's rate, LAG_S behind)
    this.wall = null;
    new ResizeObserver(() => this.invalidate()).observe(document.getElementById("live"));
    this.drawn = -Infinity; // when the last frame was drawn (ms, the frame clock)
    const tick = (now) => {
      if (!REDUCED.matches || now - this.drawn >= REDUCED_FRAME_MS - 1) { this.drawn = now; this.frames++; this.frame(now); }
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  setLimits(limits) {
    this.limits = limits; this.rig.setLimits(limits);
    const [strip] = this.strips[1]; strip.reset([Math.min(-0.1, limits.window_m[0] - 0.05), Math.max(0.1, limits.window_m[1] + 0.1)]);
    this.invalidate();
  }

  invalidate() { for (const [s] of [...this.strips, ...this.residual]) s.invalidate(); this.rig.key = ""; }
  restart() {
    for (const [s] of [...this.strips, ...this.residual]) s.reset();
    document.getElementById("shadow-box").hidden = true;
    this.shown = null; this.setLimits(this.limits);
  }

  // the time the rig shows: advanced by the wall clock at the stream's own rate, pulled gently to LAG_S
  // behind the newest sample (snapped when it is far off), so the cart moves at the frame rate between messages
  clock(now) {
    const L = this.live, target = L.latestT - LAG_S;
    if (this.shown === null || Math.abs(this.shown - target) > 0.25) this.shown = target;
    else this.shown = Math.min(L.latestT, this.shown + ((now - this.wall) / 1000) * L.rate + 0.05 * (target - this.shown));
    this.wall = now;
    return this.shown;
  }

  frame(now) {
    const L = this.live;
    if (!L.t.length) {
      for (const [s] of this.strips) s.frame({ t: L.t, y: [], removed: 0 }, 0);
      this.rig.draw(null); return;
    }
    const t = this.clock(now);
    if (L.paused) return;
    for (const [s, y] of this.strips) s.frame({ t: L.t, y: y(), removed: L.removed }, L.latestT);
    const sh = L.shadow;
    if (sh.t.length) {
      document.getElementById("shadow-box").hidden = false;
      for (const [s, y] of this.residual) s.frame({ t: sh.t, y: y(), removed: sh.removed }, L.latestT);
    }
    this.rig.draw(stateAt(t, L.t, L.x, L.alpha, L.v));
  }
}
