// The page: session bar, tabs, events, recordings; parts in parts.js and control.js.
import { esc, fmt, get, showError } from "./api.js";
import { ControlPart } from "./control.js";
import { Explorer } from "./explore.js";
import { Live, LiveCharts } from "./live.js";
import { Notebook, hashParams, setHash } from "./notebook.js";
import { BodePart, ModelPart } from "./parts.js";

const $ = (id) => document.getElementById(id);
const live = new Live();
const state = { model: null, onModel: [] };
const notebook = new Notebook(live);
window.gantry = { live, state, notebook }; // for notebooks in the browser console and for the browser tests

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
  $("session-info").textContent = s ? `session ${s.id} · ${s.backend === "sim" ? "digital twin" : "Quanser rig"} · ${s.mode}` : "no session";
  $("role").textContent = live.role ? (live.isOperator ? "you are the operator" : "observer (watching only)") : "";
  $("state").textContent = s ? s.state : "";
  $("state").className = `badge state ${s ? s.state : ""}`;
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

live.on((msg) => {
  if (msg.type === "hello") returned(msg);
  if (msg.type === "state" && msg.state !== "tripped") $("session-notice").textContent = "";
  if (msg.type === "hello" || msg.type === "state") sessionBar();
  else if (msg.type === "event") addEvent(msg);
  else if (msg.type === "recording") { $("rec-status").textContent = `recording ${msg.state}: ${msg.label}`; loadRecordings(); }
  else if (msg.type === "dropped") $("live-info").textContent = `slow connection: ${msg.frames} frames skipped`;
  else if (msg.type === "closed") { $("session-error").textContent = msg.reason; }
  else if (msg.type === "samples") $("live-info").textContent = `t = ${fmt(live.latestT, 1)} s`;
});

async function start(backend) {
  showError($("session-error"));
  try {
    const s = await live.start(backend);
    setHash({ session: s.id });
  } catch (err) { showError($("session-error"), err); }
}

$("start-sim").addEventListener("click", () => start("sim"));
$("start-hw").addEventListener("click", () => start("quanser"));
$("watch").addEventListener("click", () => { if ($("watch-id").value.trim()) live.watch($("watch-id").value.trim()); });
const stop = () => live.command({ type: "stop" }).catch((e) => showError($("session-error"), e));
$("stop").addEventListener("click", stop);
$("centre").addEventListener("click", () => live.command({ type: "centre" }).catch((e) => showError($("session-error"), e)));
$("reset").addEventListener("click", () => live.command({ type: "reset" }).catch((e) => showError($("session-error"), e)));
document.addEventListener("keydown", (e) => { if (e.key === "Escape" && live.isOperator) stop(); });
$("pause").addEventListener("click", () => {
  live.paused = !live.paused; live.dirty = true;
  $("pause").textContent = live.paused ? "Resume" : "Pause";
  $("pause").setAttribute("aria-pressed", String(live.paused));
});

for (const tab of document.querySelectorAll("[role=tab]")) {
  tab.addEventListener("click", () => {
    for (const t of document.querySelectorAll("[role=tab]")) t.setAttribute("aria-selected", String(t === tab));
    for (const p of document.querySelectorAll(".part")) p.hidden = p.id !== tab.dataset.tab;
    window.dispatchEvent(new Event("resize")); // let Plotly size charts that were hidden
  });
}

async function loadRecordings() {
  if (!live.session) return;
  const recs = await get(`/api/recordings?session_id=${live.session.id}`);
  $("rec-table").tBodies[0].innerHTML = recs.reverse().map((r) => { // the newest first
    const len = r.t_end_s === null ? "recording…" : fmt(r.t_end_s - r.t_start_s, 1);
    const what = r.plan ? `run: ${esc(r.plan.plan)}` : `${esc(r.controller.type)} (${esc(r.controller.mode)})`;
    const links = ["csv", "mat", "json"].map((f) => `<a href="/api/recordings/${r.id}?format=${f}" download>${f.toUpperCase()}</a>`).join(" ");
    return `<tr><td>${r.id}</td><td>${esc(r.label)}</td><td>${len}</td><td>${what}</td><td>${links}</td></tr>`;
  }).join("");
}

$("record").addEventListener("click", () => live.command({ type: "record", label: $("rec-label").value,
  duration_s: Number($("rec-length").value) }).catch((e) => showError($("rec-error"), e)));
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
  for (const f of ["html", "ipynb", "zip"]) $(`report-${f}`).href = notebook.report(f);
  loadRecordings();
});

new LiveCharts(live);
const model = new ModelPart(live, state, notebook);
new BodePart(live, state, notebook);
new ControlPart("part3", live, state, notebook);
new ControlPart("part4", live, state, notebook);
window.gantry.explorer = new Explorer();
sessionBar();
get("/api/health").then((h) => { $("start-hw").hidden = h.backend !== "quanser"; });
model.load();
notebook.open().catch((e) => showError($("session-error"), e));
const sid = hashParams().get("session");
if (sid) live.watch(sid); // the token kept in session storage makes this page the operator again
