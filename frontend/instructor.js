// The instructor's console: every rig with its state, holder and queue, a live thumbnail, STOP and clear;
// every open session, with reset and end; the class codes. The key stays in this tab (session storage).
import { api, esc, showError } from "./api.js";

const $ = (id) => document.getElementById(id);
const KEY = "gantry-instructor";
const key = () => sessionStorage.getItem(KEY);
const call = (method, path, body) => api(method, path, body, key());
const thumbs = new Map(); // session id -> {ws, t, a, x}
const shown = new Map(); // what each table body shows: rewritten only when it changes (focus stays put)
function fill(el, html) { if (shown.get(el) !== html) { el.innerHTML = html; shown.set(el, html); } }

function thumb(sid) {
  if (!sid) return null;
  let th = thumbs.get(sid);
  if (!th) {
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/sessions/${sid}/stream`);
    th = { ws, t: [], a: [], x: [] };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type !== "samples") return;
      th.t.push(...m.t_s); th.a.push(...m.alpha_rad); th.x.push(...m.x_m);
      const keep = th.t.length - 2500; // the last 10 s at 250 samples a second
      if (keep > 0) { th.t.splice(0, keep); th.a.splice(0, keep); th.x.splice(0, keep); }
    };
    thumbs.set(sid, th);
  }
  return th;
}

// the last 10 s of α (deg, left scale, blue) and x_c (m, right scale, orange), with a time axis: read at a glance
const A_DEG = 20, X_M = 0.5; // the scales' limits: ±20° and ±0.5 m
function draw(canvas, th) {
  const g = canvas.getContext("2d"), w = canvas.width, h = canvas.height;
  const L = 30, R = 36, T = 4, B = 14, pw = w - L - R, ph = h - T - B, mid = T + ph / 2;
  g.clearRect(0, 0, w, h);
  g.font = "9px sans-serif"; g.lineWidth = 1;
  g.strokeStyle = "#bbb"; g.strokeRect(L, T, pw, ph);
  g.beginPath(); g.moveTo(L, mid); g.lineTo(L + pw, mid); g.stroke();
  g.fillStyle = "#0b5fb3"; g.textAlign = "right";
  g.fillText(`+${A_DEG}°`, L - 2, T + 8); g.fillText("α 0", L - 2, mid + 3); g.fillText(`−${A_DEG}°`, L - 2, T + ph);
  g.fillStyle = "#b35c0b"; g.textAlign = "left";
  g.fillText(`+${X_M} m`, L + pw + 2, T + 8); g.fillText("x 0", L + pw + 2, mid + 3); g.fillText(`−${X_M} m`, L + pw + 2, T + ph);
  g.fillStyle = "#555"; g.textAlign = "left"; g.fillText("−10 s", L, h - 2);
  g.textAlign = "right"; g.fillText("now", L + pw, h - 2);
  if (!th || th.t.length < 2) { canvas.setAttribute("aria-label", "no samples yet"); return; }
  const t1 = th.t[th.t.length - 1], t0 = t1 - 10;
  const clip = (v) => Math.max(-1, Math.min(1, v));
  for (const [ys, scale, colour] of [[th.a.map((a) => (a * 180) / Math.PI), A_DEG, "#0b5fb3"], [th.x, X_M, "#b35c0b"]]) {
    g.strokeStyle = colour; g.beginPath();
    ys.forEach((y, i) => {
      const px = L + ((th.t[i] - t0) / 10) * pw, py = mid - clip(y / scale) * (ph / 2);
      i ? g.lineTo(px, py) : g.moveTo(px, py);
    });
    g.stroke();
  }
  canvas.setAttribute("aria-label", `last 10 s: α ${(th.a[th.a.length - 1] * 180 / Math.PI).toFixed(1)}°, x_c ${th.x[th.x.length - 1].toFixed(3)} m`);
}

const age = (s) => (s < 60 ? "under a minute" : s < 3600 ? `${Math.floor(s / 60)} min` : `${(s / 3600).toFixed(1)} h`);
const canvas = (sid) => `<canvas width="260" height="64" role="img" data-sid="${esc(sid)}" aria-label="no samples yet"></canvas>`;

async function act(fn) {
  showError($("console-error"));
  try { await fn(); await refresh(); } catch (err) { showError($("console-error"), err); }
}

async function refresh() {
  const [rigs, sessions, classes] = await Promise.all([api("GET", "/api/rigs"), call("GET", "/api/sessions"), call("GET", "/api/classes")]);
  fill($("rigs").tBodies[0], rigs.map((r) => `<tr data-rig="${esc(r.id)}">
    <th scope="row">${esc(r.name)} <span class="muted">(${esc(r.id)})</span></th>
    <td class="rig-state">${esc(r.state)}${r.flag ? `: ${esc(r.flag)}` : ""}</td>
    <td>${r.holder ? esc(r.holder.name) : r.kind === "twin" ? `${r.sessions} session(s)` : "—"}</td>
    <td>${r.queue_length}</td>
    <td>${r.session_id ? canvas(r.session_id) : ""}</td>
    <td><button type="button" class="stop" data-stop="${esc(r.id)}">${r.kind === "twin" ? "STOP all twins" : "STOP"}</button>
        ${r.flag ? `<button type="button" data-clear="${esc(r.id)}">Clear (I have looked at it)</button>` : ""}</td></tr>`).join(""));
  const queued = rigs.filter((r) => r.queue_length); // the board's queue, and each lab rig's (shared by the replicas)
  const lines = await Promise.all(queued.map(async (r) => {
    const q = await call("GET", `/api/rigs/${r.id}/queue`);
    return `waiting for ${r.id}: ` + q.waiting.map((w) => `${w.position}. ${w.name}`).join(", ");
  }));
  $("queue").textContent = lines.join("; ");
  const open = sessions.filter((s) => s.state !== "closed");
  fill($("sessions").tBodies[0], open.map((s) => `<tr data-session="${esc(s.id)}"><th scope="row">${esc(s.student || "?")}
      <span class="muted">(${esc(s.id)})</span></th>
    <td>${esc(s.rig || (s.backend === "sim" ? "twin" : "board"))}</td><td>${esc(s.state)}</td>
    <td>${s.run ? `${esc(s.run.plan.replace(/_/g, " "))} (${esc(s.run.state)}, ${Math.round(100 * (s.run.progress || 0))} %)` : esc(s.mode)}</td>
    <td>${age(s.age_s || 0)}</td><td>${canvas(s.id)}</td><td>${s.observers}</td>
    <td><button type="button" class="stop" data-stop-session="${esc(s.id)}">STOP</button>
      <button type="button" data-reset="${esc(s.id)}">Reset</button> <button type="button" data-end="${esc(s.id)}">End</button>
      ${s.owner ? `<button type="button" data-notebooks="${esc(s.owner)}" data-name="${esc(s.student)}">Notebooks</button>` : ""}</td></tr>`).join(""));
  fill($("classes"), classes.map((c) => `<li><code>${esc(c)}</code></li>`).join(""));
  for (const c of document.querySelectorAll("canvas[data-sid]")) draw(c, thumb(c.dataset.sid));
  for (const [sid, th] of thumbs) if (!open.some((s) => s.id === sid)) { th.ws.close(); thumbs.delete(sid); }
}

document.addEventListener("click", (e) => {
  const b = e.target.closest("button");
  if (!b) return;
  if (b.dataset.stop) act(() => call("POST", `/api/rigs/${b.dataset.stop}/stop`));
  else if (b.dataset.clear) act(() => call("POST", `/api/rigs/${b.dataset.clear}/clear`));
  else if (b.dataset.stopSession) act(() => call("POST", `/api/sessions/${b.dataset.stopSession}/commands`, { type: "stop" }));
  else if (b.dataset.reset) act(() => call("POST", `/api/sessions/${b.dataset.reset}/commands`, { type: "reset" }));
  else if (b.dataset.end) act(() => call("DELETE", `/api/sessions/${b.dataset.end}`));
  else if (b.dataset.notebooks) act(() => notebooks(b.dataset.notebooks, b.dataset.name));
  else if (b.dataset.report) act(() => report(b.dataset.report));
});
// a student's notebooks, read-only: each with its runs (plan, state, when) and its report to download
async function notebooks(owner, name) {
  const mine = (await call("GET", "/api/notebooks")).filter((n) => n.owner === owner);
  const full = await Promise.all(mine.map((n) => call("GET", `/api/notebooks/${n.id}`)));
  $("notebooks-h").textContent = `${name}'s notebooks (read-only)`;
  $("notebooks-list").innerHTML = full.length ? full.map((n) => `<article class="notebook" data-notebook="${esc(n.id)}">
    <h3>${esc(n.title || "untitled")} <span class="muted">(${esc(n.id)}, ${n.runs.length} run(s))</span>
      <button type="button" data-report="${esc(n.id)}">Report (HTML)</button></h3>
    ${n.runs.length ? `<ul>${n.runs.map((r) => `<li>${esc(r.plan.replace(/_/g, " "))}: ${esc(r.state)}
      <span class="muted">(${new Date(r.created_at * 1000).toLocaleTimeString()}, session ${esc(r.session_id)})</span></li>`).join("")}</ul>`
    : `<p class="muted">no runs yet</p>`}</article>`).join("") : `<p class="muted">${esc(name)} has no notebook yet</p>`;
  $("notebooks").hidden = false;
}

// the report as the student hands it in, fetched with the key (a link would not carry it) and saved
async function report(nid) {
  const r = await fetch(`/api/notebooks/${nid}/report?format=html`, { headers: { Authorization: `Bearer ${key()}` } });
  if (!r.ok) throw new Error(`the report could not be made (${r.status})`);
  const a = document.createElement("a");
  a.href = URL.createObjectURL(await r.blob()); a.download = `gantry-notebook-${nid}.html`;
  a.click(); setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

$("new-class").addEventListener("click", () => act(() => call("POST", "/api/classes")));

async function signIn(k) {
  sessionStorage.setItem(KEY, k);
  const me = await call("GET", "/api/auth/me").catch((err) => {
    if (err.status === 401 || err.status === 403) return { kind: "wrong" };
    throw err;
  });
  if (me.kind !== "instructor") {
    sessionStorage.removeItem(KEY);
    throw new Error(me.kind === "student" ? "that is a student's token, not the instructor's key"
      : "that is not the instructor's key: the server printed it once when it first started (or it is the " +
        "GANTRY_INSTRUCTOR_KEY it was started with); check for a typing mistake and try again");
  }
  $("signin").hidden = true; $("console").hidden = false;
  await refresh();
  setInterval(() => refresh().catch((err) => showError($("console-error"), err)), 2000);
  setInterval(() => { for (const c of document.querySelectorAll("canvas[data-sid]")) draw(c, thumbs.get(c.dataset.sid)); }, 250);
}

$("signin").addEventListener("submit", (e) => {
  e.preventDefault();
  showError($("signin-error"));
  signIn($("key").value).catch((err) => { sessionStorage.removeItem(KEY); showError($("signin-error"), err); });
});
if (key()) signIn(key()).catch(() => sessionStorage.removeItem(KEY));
window.gantryConsole = { refresh, thumbs };
