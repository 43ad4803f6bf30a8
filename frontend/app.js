// The page: session bar, tabs, events, recordings; parts in parts.js and control.js.
import { esc, fmt, get, showError } from "./api.js";
import { ControlPart } from "./control.js";
import { Crane } from "./crane.js";
import { Inverted } from "./inverted.js";
import { applyLabs } from "./labs.js";
import { Explorer } from "./explore.js";
import { num, setBounds } from "./form.js";
import { Live, LiveView } from "./live.js";
import { Notebook, hashParams, setHash } from "./notebook.js";
import { BodePart, ModelPart } from "./parts.js";
import { Report } from "./report.js";
import { RigCheck } from "./rigcheck.js";
import { Turn } from "./turn.js";

const $ = (id) => document.getElementById(id);
const live = new Live();
const state = { model: null, onModel: [] };
const notebook = new Notebook(live);
// the rig's limits until the server's arrive (GET /api/limits) and then the session's own
const limits = { v_max: 10, x_max_m: 0.6, window_m: [-0.05, 0.6], stops_m: [-0.1, 0.714], tap_max_rad_s: 5, tap_limit_rad_s: 0 };
window.gantry = { live, state, notebook, limits }; // for notebooks in the browser console and for the browser tests

function operatorControls() {
  const op = live.isOperator && live.session && live.session.state !== "closed";
  for (const el of document.querySelectorAll("[data-operator]")) {
    el.disabled = !op;
    el.title = op ? "" : live.session ? "observers watch; only the session's operator can command" : "start a session first";
  }
  $("stop").disabled = !op;
  $("reset").disabled = !op || live.session.state !== "tripped";
}

function sessionBar() {
  const s = live.session;
  const imp = s && s.imperfection;
  $("session-info").textContent = s ? `session ${s.id} · ${s.backend === "sim" ? (imp ? `digital twin, imperfect (seed ${imp.seed})` : "digital twin") : "Quanser rig"} · ${s.mode}` +
    (s.commissioned === false ? " · not commissioned: see Rig check" : "") : "no session";
  $("role").textContent = live.role ? (live.isOperator ? "you are the operator" : "observer (watching only)") : "";
  const held = s && s.hold && s.hold.held;
  $("state").textContent = s ? (held ? "held" : s.state) : "";
  $("state").className = `badge state ${s ? (held ? "held" : s.state) : ""}`;
  $("window-info").textContent = s && s.window_m ? `travel window ${fmt(s.window_m[0], 3)} to ${fmt(s.window_m[1], 3)} m` +
    (s.tap_limit_rad_s ? ` · taps up to ±${fmt(s.tap_limit_rad_s, 2)} rad/s` : "") : "";
  operatorControls();
}

function addEvent(ev) {
  const li = document.createElement("li");
  li.className = ev.kind;
  li.textContent = `t = ${fmt(ev.t_s, 2)} s · ${ev.kind.replace(/_/g, " ")}${ev.detail ? ` — ${ev.detail}` : ""}`;
  $("events").prepend(li);
}

// back after a reload (or a lost connection): the motor stopped when this page went away; say so
async function returned(msg) {
  if (msg.type !== "hello" || msg.role !== "operator" || msg.state !== "tripped") return;
  const s = await get(`/api/sessions/${msg.id}`).catch(() => null);
  const ev = s && [...s.events].reverse().find((e) => e.kind !== "centred" && e.kind !== "voltage_saturation");
  $("session-notice").textContent = `You are the operator again. The motor stopped${ev ? ` (${ev.kind.replace(/_/g, " ")}: ${ev.detail})` : ""}; press Reset to go on.`;
}

// what the instructor did to this session (stopped it, ended it): kept on screen until another session
let told = "", toldFor = null;
let controls = [];
function applyLimits(src) {
  for (const k of ["v_max", "x_max_m", "window_m", "stops_m", "tap_max_rad_s", "tap_limit_rad_s"]) if (src[k] !== undefined) limits[k] = src[k];
  view.setLimits(limits);
  for (const c of controls) c.setLimits(limits);
  setBounds("sine-amp", 0.1, limits.v_max); setBounds("sweep-amp", 0.1, limits.v_max);
}

// the readout under the rig, 4 times a second (a screen reader's user reads it when they want to)
let readAt = 0;
function readout() {
  const now = performance.now(); if (now - readAt < 250 || !live.t.length) return;
  readAt = now;
  const i = live.t.length - 1;
  $("live-info").textContent = `t = ${fmt(live.t[i], 1)} s · α = ${fmt((live.alpha[i] * 180) / Math.PI, 2)}° · ` +
    `x_c = ${fmt(live.x[i], 3)} m · V = ${fmt(live.v[i], 2)} V`;
}

live.on((msg) => {
  if (msg.type === "hello") { returned(msg); view.restart(); if (msg.id !== toldFor) told = ""; }
  if (msg.type === "hello" || msg.type === "state") {
    const changed = msg.tap_limit_rad_s !== limits.tap_limit_rad_s || String(msg.window_m) !== String(limits.window_m) || msg.v_max !== limits.v_max;
    if (changed) applyLimits(msg);
  }
  if (msg.type === "state" && msg.state !== "tripped") {
    // the twin holds for its operator (a reload, a lost connection): it goes on by itself when they are back;
    // otherwise the notice is what the instructor last told this session ("" if nothing)
    $("session-notice").textContent = msg.hold && msg.hold.held
      ? `The twin holds, its clock stopped: ${msg.hold.why}. It goes on when the operator is back (within ${fmt(msg.hold.grace_s, 2)} s); nothing is measured across the pause.`
      : told;
  }
  if (msg.type === "hello" || msg.type === "state") sessionBar();
  else if (msg.type === "event") addEvent(msg);
  else if (msg.type === "recording") { $("rec-status").textContent = `recording ${msg.state}: ${msg.label}`; loadRecordings(); }
  else if (msg.type === "dropped") $("session-notice").textContent = `slow connection: ${msg.frames} frames skipped`;
  else if (msg.type === "closed") { $("session-error").textContent = msg.reason; }
  else if (msg.type === "notice") { told = msg.detail; toldFor = live.session && live.session.id; $("session-notice").textContent = told; }
  else if (msg.type === "samples") readout();
});

async function start(backend) {
  showError($("session-error"));
  try {
    // a twin as imperfect as a rig (friction, motor, pendulum within the IP02's tolerances; noisy encoders), unless unticked
    const s = backend === "quanser" ? await turn.start() : await live.start(backend, undefined, undefined, { imperfect: $("imperfect").checked });
    if (s) setHash({ session: s.id });
  } catch (err) { showError($("session-error"), err); }
}

// the lab's rigs on other machines (rig agents, GET /api/rigs gives them a host): a free one can be started
// (a rig in use has a queue: a student who has joined the class takes a place in it)
async function labRigs() {
  const rigs = (await get("/api/rigs")).filter((r) => r.host);
  $("lab-rigs").hidden = !rigs.length;
  if (rigs.length && !turn.token) $("join").hidden = false;
  const chosen = $("lab-rig").value;
  $("lab-rig").innerHTML = rigs.map((r) => `<option value="${esc(r.id)}"${r.state === "offline" ? " disabled" : ""}` +
    `${r.id === chosen ? " selected" : ""}>${esc(r.name)} (${r.kind === "twin" ? "twin" : "board"}, ` +
    `${esc(r.state.replace("_", " "))}${r.queue_length ? `, ${r.queue_length} waiting` : ""})</option>`).join("");
}

$("start-rig").addEventListener("click", async () => {
  showError($("session-error"));
  try {
    const s = await turn.start($("lab-rig").value);
    if (s) setHash({ session: s.id });
  } catch (err) { showError($("session-error"), err); }
  labRigs().catch(() => {});
});
$("start-sim").addEventListener("click", () => start("sim"));
$("start-hw").addEventListener("click", () => start("quanser"));
$("watch").addEventListener("click", () => { if ($("watch-id").value.trim()) live.watch($("watch-id").value.trim()); });
const stop = () => live.command({ type: "stop" }).catch((e) => showError($("session-error"), e));
$("stop").addEventListener("click", stop);
$("centre").addEventListener("click", () => live.command({ type: "centre" }).catch((e) => showError($("session-error"), e)));
$("reset").addEventListener("click", () => live.command({ type: "reset" }).catch((e) => showError($("session-error"), e)));
document.addEventListener("keydown", (e) => { if (e.key === "Escape" && live.isOperator) stop(); });
$("pause").addEventListener("click", () => {
  live.paused = !live.paused; live.dirty = true; view.invalidate();
  $("pause").textContent = live.paused ? "Resume" : "Pause";
  $("pause").setAttribute("aria-pressed", String(live.paused));
});

// the WAI-ARIA tabs pattern: one tab in the Tab order (the selected one), arrows, Home and End move between them
const tabs = [...document.querySelectorAll("[role=tab]")];
function select(tab, focus = false) {
  for (const t of tabs) { t.setAttribute("aria-selected", String(t === tab)); t.tabIndex = t === tab ? 0 : -1; }
  for (const p of document.querySelectorAll(".part")) p.hidden = p.id !== tab.dataset.tab;
  if (focus) tab.focus();
  window.dispatchEvent(new Event("resize")); // let Plotly size charts that were hidden
}
for (const tab of tabs) {
  tab.addEventListener("click", () => select(tab));
  tab.addEventListener("keydown", (e) => {
    const i = tabs.indexOf(tab), n = tabs.length;
    const to = { ArrowRight: (i + 1) % n, ArrowLeft: (i - 1 + n) % n, Home: 0, End: n - 1 }[e.key];
    if (to === undefined) return;
    e.preventDefault(); select(tabs[to], true);
  });
}

// the notebook's recordings, whichever session made them (a run's, by its run; an earlier session's too), and
// this session's own: never those of a session the page only watches (another student's, while in the queue)
async function loadRecordings() {
  const nb = notebook.data;
  const own = live.session && live.isOperator ? live.session.id : null;
  const runs = new Set(nb ? nb.runs.map((r) => r.id) : []);
  const sids = [...new Set([...(nb ? nb.runs.map((r) => r.session_id) : []), own].filter(Boolean))];
  const lists = await Promise.all(sids.map((sid) => get(`/api/recordings?session_id=${sid}`).catch(() => [])));
  const recs = lists.flat().filter((r) => r.session_id === own || (r.plan && runs.has(r.plan.run_id)))
    .sort((a, b) => b.created_at - a.created_at); // the newest first
  $("rec-table").tBodies[0].innerHTML = recs.map((r) => {
    const len = r.t_end_s === null ? "recording…" : fmt(r.t_end_s - r.t_start_s, 1);
    const what = r.plan ? `run: ${esc(r.plan.plan)}` : `${esc(r.controller.type)} (${esc(r.controller.mode)})`;
    const links = ["csv", "mat", "json"].map((f) => `<a href="/api/recordings/${r.id}?format=${f}" download>${f.toUpperCase()}</a>`).join(" ");
    const from = r.session_id === own ? "this session" : esc(r.session_id);
    return `<tr data-recording="${esc(r.id)}"><td>${r.id}</td><td>${esc(r.label)}</td><td>${len}</td><td>${what}</td>` +
      `<td>${from}</td><td>${links}</td></tr>`;
  }).join("");
}

$("record").addEventListener("click", () => {
  showError($("rec-error"));
  const duration = num("rec-length");
  if (duration === null) return;
  live.command({ type: "record", label: $("rec-label").value, duration_s: duration }).catch((e) => showError($("rec-error"), e));
});
$("record-stop").addEventListener("click", () => live.command({ type: "record_stop" }).catch((e) => showError($("rec-error"), e)));

notebook.onRun((run) => {
  $("run-status").textContent = run ? `run ${run.plan.replace(/_/g, " ")}: ${run.state} ${Math.round(100 * (run.progress || 0))} %`
    + (run.step ? ` · ${run.step}` : "") : "";
  $("run-progress").hidden = !run; $("run-progress").value = run ? run.progress || 0 : 0;
  $("run-abort").hidden = !run || !live.isOperator;
});
$("run-abort").addEventListener("click", () => notebook.abort().catch((e) => showError($("session-error"), e)));
notebook.on((nb) => {
  $("notebook-info").textContent = `notebook ${nb.id} · ${nb.runs.length} run(s)`;
  loadRecordings();
});

const view = new LiveView(live, limits);
window.gantry.view = view;
const model = new ModelPart(live, state, notebook);
new BodePart(live, state, notebook);
controls = [new ControlPart("part3", live, state, notebook), new ControlPart("part4", live, state, notebook)];
window.gantry.crane = new Crane(live, notebook);
window.gantry.inverted = new Inverted(notebook);
applyLabs().catch((e) => showError($("session-error"), e)); // each part's heading and text, from the labs as data
window.gantry.report = new Report(notebook); // after the parts: each part's discussion goes at its end
window.gantry.explorer = new Explorer();
window.gantry.rigcheck = new RigCheck(live, notebook);
applyLimits(limits);
sessionBar();
const turn = new Turn(live);
window.gantry.turn = turn;
// a server's first start compiles the twin's kernels in its processes (later starts load them in a second or
// two): until all have, the page says how far it is instead of a silent wait (/api/health's warm_up)
function warmUp(h) {
  const w = $("warm-up");
  w.hidden = h.warm;
  if (h.warm) return;
  w.textContent = `warming up (first start only): kernels ready ${h.warm_up.ready} of ${h.warm_up.total}`;
  setTimeout(() => get("/api/health").then(warmUp).catch(() => { w.hidden = true; }), 1000);
}
get("/api/health").then((h) => { $("start-hw").hidden = h.backend !== "quanser"; warmUp(h); return turn.show(h.backend); })
  .catch((e) => showError($("session-error"), e));
labRigs().catch((e) => showError($("session-error"), e));
setInterval(() => { if (!$("lab-rigs").hidden) labRigs().catch(() => {}); }, 5000); // states and queues change
get("/api/limits").then((l) => { if (!live.session) applyLimits(l); window.gantry.limitsLoaded = true; });
model.load();
notebook.open().catch((e) => showError($("session-error"), e));
const sid = hashParams().get("session");
if (sid) live.watch(sid); // the token kept in session storage makes this page the operator again
