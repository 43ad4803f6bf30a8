// The lab notebook: its id in the URL and in local storage, its runs and tables from the server,
// and the runs the page starts (the server carries them out; the page shows progress and results).
import { api, esc, get, post } from "./api.js";

const FINAL = ["done", "interrupted", "failed"];

export function hashParams() { return new URLSearchParams(location.hash.slice(1)); }
export function setHash(values) {
  const p = hashParams();
  for (const [k, v] of Object.entries(values)) { if (v) p.set(k, v); else p.delete(k); }
  history.replaceState(null, "", `#${p.toString()}`);
}

// 5 significant figures (the report quotes 4.7543 rad/s); text as it is (escaped)
const cell = (v) => (v === null || v === undefined ? "—" : typeof v === "number" ? (Number.isInteger(v) ? String(v) : v.toPrecision(5)) : esc(v));

export function renderTable(el, table) {
  if (!el || !table) return;
  el.tabIndex = 0; // a wide table scrolls inside its box: the keyboard can reach it
  el.innerHTML = `<caption>${esc(table.title)}</caption><thead><tr>${table.columns.map((c) => `<th scope="col">${esc(c)}</th>`).join("")}</tr></thead>` +
    `<tbody>${table.rows.length ? table.rows.map((r) => `<tr>${r.map((v) => `<td>${cell(v)}</td>`).join("")}</tr>`).join("")
      : `<tr><td colspan="${table.columns.length}" class="muted">no runs of this part yet</td></tr>`}</tbody>`;
}

export class Notebook {
  constructor(live) {
    this.live = live; this.id = null; this.data = null; this.active = null;
    this.listeners = []; this.runListeners = [];
    live.on((msg) => { if (msg.type === "run") this.progress(msg); });
  }

  on(fn) { this.listeners.push(fn); }
  onRun(fn) { this.runListeners.push(fn); }
  emit() { for (const fn of this.listeners) fn(this.data); }
  emitRun() { for (const fn of this.runListeners) fn(this.active); }

  // the notebook of the URL, else the one this browser used last, else a new one
  async open() {
    for (const id of [hashParams().get("notebook"), localStorage.getItem("gantry-notebook")]) {
      if (!id) continue;
      try { this.data = await get(`/api/notebooks/${id}`); this.id = id; break; } catch { /* gone: try the next */ }
    }
    if (!this.id) {
      const nb = await post("/api/notebooks", { title: `gantry lab, ${new Date().toLocaleString()}` });
      this.id = nb.id;
      this.data = await get(`/api/notebooks/${nb.id}`);
    }
    localStorage.setItem("gantry-notebook", this.id);
    setHash({ notebook: this.id });
    this.emit();
    const running = this.data.runs.find((r) => !FINAL.includes(r.state));
    if (running) this.follow(running.id, running.plan);
    return this.data;
  }

  async refresh() { this.data = await get(`/api/notebooks/${this.id}`); this.emit(); }
  table(id) { return this.data ? this.data.tables.find((t) => t.id === id) : null; }
  latest(plan) { const rs = this.data ? this.data.runs.filter((r) => r.plan === plan && r.state === "done") : []; return rs[rs.length - 1] || null; }

  // start a run; resolves with the finished run when done, rejects with its reason otherwise
  async run(plan) {
    if (!this.live.session) throw new Error("start a session first");
    const r = await post(`/api/sessions/${this.live.session.id}/runs`, { ...plan, notebook_id: this.id }, this.live.token);
    return this.follow(r.id, plan.plan);
  }

  // the stream tells progress; a poll every second makes sure the end is never missed
  follow(id, plan) {
    this.active = { id, plan, state: "running", progress: 0 }; this.emitRun();
    return new Promise((resolve, reject) => {
      const poll = async () => {
        let run;
        try { run = await get(`/api/runs/${id}`); } catch { setTimeout(poll, 1000); return; }
        if (!FINAL.includes(run.state)) { setTimeout(poll, 1000); return; }
        this.active = null; this.emitRun();
        await this.refresh().catch(() => {});
        if (run.state === "done") resolve(run);
        else reject(new Error(`${run.plan.replace(/_/g, " ")} run ${run.state}: ${run.reason}`));
      };
      setTimeout(poll, 500);
    });
  }

  progress(msg) {
    if (!this.active || msg.id !== this.active.id || FINAL.includes(msg.state)) return;
    this.active = { ...this.active, ...msg }; this.emitRun();
  }

  abort() {
    if (!this.active) return Promise.resolve();
    return api("DELETE", `/api/runs/${this.active.id}`, undefined, this.live.token);
  }

  report(format) { return `/api/notebooks/${this.id}/report?format=${format}`; }
}
