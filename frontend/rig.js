// The rig drawn: the track with its end stops and the safety window, the cart at x_c, the pendulum at α
// (0 hanging down, counter-clockwise positive, so the bob is at x_c + L sin α), the voltage as a bar.
// A ghost (a prediction) can be drawn beside the measured rig, paler and dashed.

import { lowerBound } from "./strip.js";

const DPR = () => Math.min(2, window.devicePixelRatio || 1);

export class RigView {
  // limits: { stops_m: [l, r], window_m: [lo, hi], v_max }; length_m: the pendulum's length (drawn to scale)
  constructor(canvas, limits, length_m = 0.6413) {
    this.cv = canvas; this.ctx = canvas.getContext("2d"); this.limits = limits; this.length_m = length_m;
    this.draws = 0; this.key = ""; this.bg = null;
  }

  setLimits(limits) { this.limits = limits; this.key = ""; this.bg = null; }

  // state: { x, alpha, v } or null (no data); ghost likewise (drawn first, behind); label: a line of text on top
  draw(state, ghost = null, label = "") {
    const dpr = DPR(), w = Math.round(this.cv.clientWidth * dpr), h = Math.round(this.cv.clientHeight * dpr);
    if (w < 10 || h < 10) return;
    if (this.cv.width !== w || this.cv.height !== h) { this.cv.width = w; this.cv.height = h; this.bg = null; }
    if (!this.bg) this.background(w, h, dpr);
    const g = this.geo, X = (x) => g.cx + x * g.k;
    // redrawn only when something moved by half a pixel or more (a still rig costs nothing)
    const q = (v) => Math.round(2 * v);
    const pose = (st) => st ? [q(X(st.x)), q(this.rod * Math.sin(st.alpha)), q(this.rod * Math.cos(st.alpha))] : [];
    const key = `${w}x${h}|${pose(state)}|${state ? q(60 * state.v / (this.limits.v_max || 10)) : ""}|${pose(ghost)}|${label}`;
    if (key === this.key) return;
    this.key = key; this.draws++;
    const ctx = this.ctx;
    ctx.drawImage(this.bg, 0, 0);
    if (ghost) this.cart(ctx, X(ghost.x), g.trackY, ghost.alpha, g.k, dpr, true);
    ctx.font = `${Math.round(11 * dpr)}px system-ui, sans-serif`; ctx.fillStyle = "#4a525c";
    if (!state) { ctx.textAlign = "center"; ctx.textBaseline = "middle"; ctx.fillText("no session", w / 2, h / 2); return; }
    this.cart(ctx, X(state.x), g.trackY, state.alpha, g.k, dpr, false);
    // the voltage: a bar from the middle, red at the limit (its figure is in the readout below the drawing)
    const vm = this.limits.v_max || 10, frac = Math.max(-1, Math.min(1, state.v / vm));
    ctx.fillStyle = Math.abs(frac) >= 0.999 ? "#b3261e" : "#b35a0b";
    ctx.fillRect(Math.min(g.mid, g.mid + frac * g.bw / 2), g.by - 4 * dpr, Math.abs(frac) * g.bw / 2, 8 * dpr);
    if (label) { ctx.fillStyle = "#1b1f24"; ctx.textAlign = "left"; ctx.textBaseline = "top"; ctx.fillText(label, 14 * dpr, 2 * dpr); }
  }

  // what does not move, drawn once (again on a resize or new limits) and copied under each frame
  background(w, h, dpr) {
    const bg = document.createElement("canvas"); bg.width = w; bg.height = h;
    const ctx = bg.getContext("2d"), L = this.limits, [sl, sr] = L.stops_m, span = sr - sl;
    const m = 14 * dpr, trackY = Math.round(h * 0.2);
    // metres to pixels: the track fills the width; the pendulum at the same scale when it fits the height below
    // the track, else shortened to fit (its angle is always true)
    const k = (w - 2 * m) / (span + 0.06), cx = w / 2 - ((sl + sr) / 2) * k, X = (x) => cx + x * k;
    this.rod = Math.min(this.length_m * k, h - trackY - 26 * dpr);
    const bw = Math.min(w * 0.4, 160 * dpr), by = h - 10 * dpr, mid = w - m - bw / 2;
    this.geo = { k, cx, trackY, bw, by, mid };
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, w, h);
    ctx.fillStyle = "#e6f0fa"; ctx.fillRect(X(L.window_m[0]), trackY - 12 * dpr, (L.window_m[1] - L.window_m[0]) * k, 24 * dpr);
    ctx.fillStyle = "#1b1f24"; ctx.fillRect(X(sl), trackY - dpr, span * k, 2 * dpr);
    ctx.fillStyle = "#444c56";
    for (const s of [sl, sr]) ctx.fillRect(X(s) - (s === sl ? 6 * dpr : 0), trackY - 14 * dpr, 6 * dpr, 28 * dpr);
    ctx.strokeStyle = "#0b5fb3"; ctx.lineWidth = dpr; ctx.setLineDash([4 * dpr, 3 * dpr]);
    for (const x of L.window_m) { ctx.beginPath(); ctx.moveTo(X(x), trackY - 14 * dpr); ctx.lineTo(X(x), trackY + 14 * dpr); ctx.stroke(); }
    ctx.setLineDash([]);
    ctx.font = `${Math.round(11 * dpr)}px system-ui, sans-serif`; ctx.fillStyle = "#4a525c";
    ctx.textAlign = "right"; ctx.textBaseline = "top";
    ctx.fillText(`end stops; the travel window ${L.window_m[0].toFixed(2)} to ${L.window_m[1].toFixed(2)} m`, w - m, trackY + 16 * dpr);
    ctx.fillStyle = "#eceff2"; ctx.fillRect(w - m - bw, by - 4 * dpr, bw, 8 * dpr);
    ctx.fillStyle = "#1b1f24"; ctx.fillRect(mid, by - 6 * dpr, dpr, 12 * dpr);
    ctx.fillStyle = "#4a525c"; ctx.textBaseline = "middle"; ctx.fillText(`voltage (±${L.v_max} V)`, w - m - bw - 6 * dpr, by);
    this.bg = bg;
  }

  cart(ctx, px, y, alpha, k, dpr, ghost) {
    const cw = 0.1 * k, ch = 14 * dpr, L = this.rod;
    ctx.globalAlpha = ghost ? 0.45 : 1;
    ctx.fillStyle = ghost ? "#9aa4b0" : "#0b5fb3"; ctx.fillRect(px - cw / 2, y - ch / 2, cw, ch);
    const bx = px + L * Math.sin(alpha), by = y + L * Math.cos(alpha);
    ctx.strokeStyle = ghost ? "#6b7580" : "#1b1f24"; ctx.lineWidth = 3 * dpr;
    if (ghost) ctx.setLineDash([6 * dpr, 4 * dpr]);
    ctx.beginPath(); ctx.moveTo(px, y); ctx.lineTo(bx, by); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = ghost ? "#9aa4b0" : "#b35a0b"; ctx.beginPath(); ctx.arc(bx, by, 6 * dpr, 0, 2 * Math.PI); ctx.fill();
    ctx.globalAlpha = 1;
  }
}

// the state at time t of a series { t_s, x_m, alpha_rad, voltage_v? } (linear between samples; arrays or typed)
export function stateAt(t, ts, x, alpha, v) {
  const n = ts.length; if (!n) return null;
  const i = lowerBound(ts, t);
  if (i <= 0) return { x: x[0], alpha: alpha[0], v: v ? v[0] : 0 };
  if (i >= n) return { x: x[n - 1], alpha: alpha[n - 1], v: v ? v[n - 1] : 0 };
  const f = (t - ts[i - 1]) / (ts[i] - ts[i - 1] || 1);
  const lerp = (a) => a[i - 1] + f * (a[i] - a[i - 1]);
  return { x: lerp(x), alpha: lerp(alpha), v: v ? v[f < 0.5 ? i - 1 : i] : 0 }; // the voltage is held, not blended
}
