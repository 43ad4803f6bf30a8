// A live strip chart on a canvas whose cost does not grow with its history.
//
// Written here rather than drawn with Plotly (or uPlot): a chart library redraws the whole window at each
// update (Plotly took 27-66 ms per redraw of 7,500 points, three charts, 10 times a second), while a strip
// moves at one pixel column per (window / width) seconds: 20 columns a second on a 600 px chart over 30 s.
// So each frame shifts the bitmap left by the columns completed since the last frame and draws only those,
// each as the min/max of its samples (joined to the column before), which is what a full redraw decimated to
// the pixel width would show. A full redraw happens only on a resize, a new range, a resume or a new session.

const DPR = () => Math.min(2, window.devicePixelRatio || 1);
const PAD = { l: 44, r: 6, t: 16, b: 16 }; // CSS px: y labels on the left, time labels along the bottom

// min and max of y over each of `cols` equal columns of [t0, t1): the decimation a column of the chart shows.
// t is sorted; columns without a sample are NaN. Exported for the tests, which check it against numpy.
export function decimate(t, y, t0, t1, cols) {
  const lo = new Float64Array(cols).fill(NaN), hi = new Float64Array(cols).fill(NaN);
  const dt = (t1 - t0) / cols;
  for (let i = lowerBound(t, t0); i < t.length && t[i] < t1; i++) {
    const c = Math.min(cols - 1, Math.floor((t[i] - t0) / dt)), v = y[i];
    if (!(v >= lo[c])) lo[c] = v; // NaN-safe: the first sample of a column sets both
    if (!(v <= hi[c])) hi[c] = v;
  }
  return { lo, hi };
}

export function lowerBound(a, v, from = 0) {
  let lo = from, hi = a.length;
  while (lo < hi) { const mid = (lo + hi) >> 1; if (a[mid] < v) lo = mid + 1; else hi = mid; }
  return lo;
}

export class StripChart {
  // opts: title, color, windowS, scale (sample -> shown value), range(lo, hi) -> [lo, hi] grown to fit,
  // lines: () => [{ y, dash, color }] (limits), the source: { t, y, removed } arrays of the live stream
  constructor(canvas, opts) {
    this.cv = canvas; this.ctx = canvas.getContext("2d", { alpha: false }); this.o = opts;
    this.range = opts.initial.slice(); this.full = true; this.last = null; this.cursor = 0; this.prev = NaN;
    this.draws = 0;
  }

  invalidate() { this.full = true; }
  reset(range) { this.range = (range || this.o.initial).slice(); this.full = true; this.last = null; }

  geometry() {
    const dpr = DPR(), w = Math.max(60, Math.round(this.cv.clientWidth * dpr)), h = Math.max(40, Math.round(this.cv.clientHeight * dpr));
    if (this.cv.width !== w || this.cv.height !== h) { this.cv.width = w; this.cv.height = h; this.full = true; }
    const l = Math.round(PAD.l * dpr), r = Math.round(PAD.r * dpr), t = Math.round(PAD.t * dpr), b = Math.round(PAD.b * dpr);
    return { dpr, w, h, l, t, cols: w - l - r, ph: h - t - b };
  }

  yPx(g, v) { const [lo, hi] = this.range; return g.t + ((hi - v) / (hi - lo)) * g.ph; }

  // draw up to the stream's time tEnd; src = { t, y (raw), removed (samples cut from the front) }
  frame(src, tEnd) {
    const g = this.geometry();
    const colDt = this.o.windowS / g.cols;
    if (!src.t.length) { if (this.full) this.empty(g); return; }
    const newest = Math.floor(tEnd / colDt) - 1; // the last column whose samples are all in
    if (!this.full && this.last !== null && newest <= this.last) return;
    const ctx = this.ctx;
    let first;
    if (this.full || this.last === null || newest - this.last >= g.cols) {
      this.background(g, 0, g.w);
      first = newest - g.cols + 1;
      this.cursor = src.removed + lowerBound(src.t, first * colDt); this.prev = NaN;
      this.full = false;
    } else {
      const n = newest - this.last, x0 = g.l + n;
      ctx.drawImage(this.cv, x0, g.t, g.cols - n, g.h - g.t, g.l, g.t, g.cols - n, g.h - g.t); // the strip moves left n columns (the title row stays)
      this.background(g, g.l + g.cols - n, n);
      first = this.last + 1;
    }
    this.last = newest;
    this.draws++;
    this.columns(g, src, first, newest, colDt);
  }

  columns(g, src, first, newest, colDt) {
    const ctx = this.ctx, scale = this.o.scale, { t, y } = src;
    let i = Math.max(0, this.cursor - src.removed);
    ctx.fillStyle = this.o.color;
    const lw = Math.max(1, Math.round(1.5 * g.dpr));
    const lines = this.o.lines ? this.o.lines() : [];
    let grow = null;
    for (let c = first; c <= newest; c++) {
      const t1 = (c + 1) * colDt;
      let lo = this.prev, hi = this.prev, any = false;
      while (i < t.length && t[i] < t1) {
        if (t[i] >= c * colDt) {
          const v = scale(y[i]);
          if (!(v >= lo)) lo = v; if (!(v <= hi)) hi = v;
          this.prev = v; any = true; this.seen = t[i];
        }
        i++;
      }
      const px = g.l + g.cols - 1 - (newest - c);
      if (any) {
        if (lo < this.range[0] || hi > this.range[1]) grow = [Math.min(lo, grow ? grow[0] : lo), Math.max(hi, grow ? grow[1] : hi)];
        const a = this.yPx(g, hi), b = this.yPx(g, lo);
        ctx.fillRect(px - (lw >> 1), Math.floor(a - lw / 2), lw, Math.max(lw, b - a + lw));
      } else if (!(c * colDt - this.seen < 0.5)) this.prev = NaN; // half a second without data is a gap in the line
      this.timeTick(g, px, c, colDt);
      // the limit lines, dashed by the column's own index so that the dashes move with the strip
      if (((c >> 2) & 1) === 0) for (const line of lines) { ctx.fillStyle = line.color; ctx.fillRect(px, Math.round(this.yPx(g, line.y)), 1, g.dpr); }
      ctx.fillStyle = this.o.color;
    }
    this.cursor = src.removed + i;
    if (grow) { const r = this.o.range(grow[0], grow[1], this.range); if (r[0] !== this.range[0] || r[1] !== this.range[1]) { this.range = r; this.full = true; } }
  }

  // a time grid line and its label where a column holds a multiple of the tick step
  timeTick(g, px, c, colDt) {
    const step = this.o.windowS >= 20 ? 5 : 2;
    const k = Math.floor(((c + 1) * colDt) / step);
    if (k < 0 || k * step < c * colDt || k * step >= (c + 1) * colDt) return;
    const ctx = this.ctx;
    ctx.fillStyle = "#e3e6ea"; ctx.fillRect(px, g.t, 1, g.ph);
    ctx.save(); ctx.beginPath(); ctx.rect(g.l, g.t + g.ph, g.cols, g.h - g.t - g.ph); ctx.clip(); // labels stay in the strip
    ctx.fillStyle = "#4a525c"; ctx.textAlign = "right"; ctx.textBaseline = "bottom";
    ctx.fillText(`${k * step} s`, px - 2, g.h - 1);
    ctx.restore();
  }

  // the background of columns [x, x + n) (all of it when x = 0): white, the y grid and the limit lines
  background(g, x, n) {
    const ctx = this.ctx, dpr = g.dpr;
    ctx.font = `${Math.round(11 * dpr)}px system-ui, sans-serif`;
    const top = x === 0 ? 0 : g.t;
    ctx.fillStyle = "#fff"; ctx.fillRect(x, top, n, g.h - top);
    const x0 = Math.max(x, g.l), x1 = Math.min(x + n, g.l + g.cols);
    for (const v of this.ticks()) {
      ctx.fillStyle = v === 0 ? "#b8bec6" : "#eceff2"; ctx.fillRect(x0, Math.round(this.yPx(g, v)), x1 - x0, 1);
    }
    if (x === 0) this.axes(g);
  }

  ticks() {
    const [lo, hi] = this.range, raw = (hi - lo) / 4, p = 10 ** Math.floor(Math.log10(raw));
    const step = [1, 2, 2.5, 5, 10].map((m) => m * p).find((s) => s >= raw);
    const out = []; for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(Math.abs(v) < 1e-12 ? 0 : v);
    return out;
  }

  axes(g) {
    const ctx = this.ctx, dpr = g.dpr;
    ctx.fillStyle = "#1b1f24"; ctx.textAlign = "left"; ctx.textBaseline = "top";
    ctx.fillText(this.o.title(), g.l, 1);
    ctx.fillStyle = "#4a525c"; ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (const v of this.ticks()) ctx.fillText(String(+v.toPrecision(3)), g.l - 4 * dpr, this.yPx(g, v));
    ctx.textAlign = "left"; ctx.textBaseline = "bottom"; ctx.fillText("t (s)", 2 * dpr, g.h - 1);
    ctx.fillStyle = "#d0d5db"; ctx.fillRect(g.l - 1, g.t, 1, g.ph);
  }

  empty(g) {
    this.background(g, 0, g.w); this.full = false;
    const ctx = this.ctx;
    ctx.fillStyle = "#5b6470"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    ctx.fillText("no data yet: start a session or watch one", g.l + g.cols / 2, g.t + g.ph / 2);
  }
}
