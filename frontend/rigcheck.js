// The rig check (commissioning): a board takes no law until it passes; on the twin it shows what it checks.
import { esc, fmt, get, post, showError } from "./api.js";
import { nums } from "./form.js";

const $ = (id) => document.getElementById(id);
const mark = (p) => (p === true ? "passed" : p === false ? "FAILED" : "n/a");

export class RigCheck {
  constructor(live, notebook) {
    this.live = live; this.nb = notebook;
    $("commission").innerHTML = `<h2>Rig check: is the rig wired and scaled as the model assumes?</h2>
      <p>With the motor off the pendulum must hang at 0°; then a small open-loop pulse (the cart moves about 2 cm)
        and one back, each compared with the twin driven by the same volts; the loop's timing; and on a board, its
        watchdog. A Quanser board takes no law, no centring and no sine until this check passes; each check that
        fails says what to fix.</p>
      <p id="rc-status" class="muted" aria-live="polite">…</p>
      <div class="row">
        <label>Pulse (V) <input id="rc-volts" type="number" value="1" step="0.1" min="0.3" max="1.5"></label>
        <button id="rc-run" type="button" data-operator>Run the rig check</button>
        <span class="error" id="rc-error" role="alert"></span>
      </div>
      <table id="rc-table" tabindex="0"><caption>The last rig check</caption>
        <thead><tr><th scope="col">check</th><th scope="col">result</th><th scope="col">what it found</th></tr></thead>
        <tbody><tr><td colspan="3" class="muted">not run yet</td></tr></tbody></table>
      <h2>Calibration: the model fitted to this rig's runs</h2>
      <p>Least squares on the nonlinear twin, driven by the volts each run applied: B_eq (the cart's friction),
        B_p (the pendulum's) and the actuator gain, each with its standard error, and each run's prediction error
        before and after. Choose done runs of parts (i) to (iv) from this notebook.</p>
      <fieldset id="cal-runs" class="row"><legend>Runs to fit</legend><span class="muted">no runs yet</span></fieldset>
      <div class="row"><button id="cal-fit" type="button">Fit the model</button>
        <button id="cal-accept" type="button" hidden>Accept as the board's model</button>
        <span id="cal-status" class="muted" aria-live="polite"></span><span class="error" id="cal-error" role="alert"></span></div>
      <table id="cal-table" tabindex="0"><caption>Fitted parameters</caption>
        <thead><tr><th scope="col">parameter</th><th scope="col">model</th><th scope="col">fitted</th>
          <th scope="col">± (1 s.d.)</th></tr></thead><tbody></tbody></table>
      <table id="cal-runs-table" tabindex="0"><caption>RMS α prediction error of each run (deg)</caption>
        <thead><tr><th scope="col">run</th><th scope="col">before</th><th scope="col">after</th></tr></thead><tbody></tbody></table>`;
    $("rc-run").addEventListener("click", () => this.run());
    $("cal-fit").addEventListener("click", () => this.fit());
    $("cal-accept").addEventListener("click", () => this.accept());
    notebook.on((nb) => this.choices(nb));
    live.on((msg) => { if (msg.type === "hello") this.load(); });
    this.load();
  }

  async load() {
    const r = await get("/api/rig/commissioning").catch(() => null);
    if (!r) return;
    $("rc-status").textContent = !r.required ? "This server drives the digital twin: it needs no commissioning (run the check to see what it does)."
      : r.passed ? `Board ${r.board}: passed its last rig check (run ${r.run_id}); it takes laws.`
        : `Board ${r.board}: ${r.passed === false ? "FAILED its last rig check" : "not checked yet"}; until the check passes it takes only pulses and motor off.`;
    if (r.checks.length) this.show(r.checks);
  }

  show(checks) {
    $("rc-table").tBodies[0].innerHTML = checks.map((c) =>
      `<tr class="${c.passed === false ? "bad" : ""}"><td>${esc(c.name)}</td><td>${mark(c.passed)}</td><td>${esc(c.message)}</td></tr>`).join("");
  }

  choices(nb) {
    const runs = nb.runs.filter((r) => r.state === "done" && ["free_swing", "sine_test", "tap_response", "step_response"].includes(r.plan));
    if (!runs.length) return;
    $("cal-runs").innerHTML = "<legend>Runs to fit</legend>" + runs.map((r) =>
      `<label><input type="checkbox" value="${esc(r.id)}" checked> ${esc(r.plan.replace(/_/g, " "))} (${esc(r.id)})</label>`).join("");
  }

  async fit() {
    showError($("cal-error"));
    const ids = [...$("cal-runs").querySelectorAll("input:checked")].map((i) => i.value);
    if (!ids.length) { showError($("cal-error"), new Error("choose at least one run to fit")); return; }
    $("cal-status").textContent = "fitting on the twin…";
    try {
      const c = await post("/api/calibrate", { run_ids: ids });
      this.cal = c;
      $("cal-table").tBodies[0].innerHTML = c.names.map((n) => `<tr><td>${esc(n)}</td><td>${fmt(c.model[n], 5)}</td>` +
        `<td>${fmt(c.fitted[n], 5)}</td><td>${fmt(c.std[n], 5)}</td></tr>`).join("");
      $("cal-runs-table").tBodies[0].innerHTML = c.per_run.map((r) => `<tr><td>${esc(r.plan.replace(/_/g, " "))} (${esc(r.id)})</td>` +
        `<td>${fmt(r.rms_alpha_deg_before, 3)}</td><td>${fmt(r.rms_alpha_deg_after, 3)}</td></tr>`).join("");
      $("cal-status").textContent = `${c.evaluations} twin runs in ${fmt(c.elapsed_s, 1)} s`;
      $("cal-accept").hidden = !(this.live.session && this.live.session.backend === "quanser" && this.live.isOperator);
    } catch (err) { showError($("cal-error"), err); $("cal-status").textContent = ""; }
  }

  async accept() {
    showError($("cal-error"));
    try {
      await post("/api/rig/calibration", { fitted: this.cal.fitted }, this.live.token);
      $("cal-status").textContent = "accepted: new sessions on the board predict and check with these values";
    } catch (err) { showError($("cal-error"), err); }
  }

  async run() {
    showError($("rc-error"));
    const f = nums({ voltage_v: "rc-volts" });
    if (!f) return;
    try {
      const run = await this.nb.run({ plan: "commission", ...f });
      this.show(run.result.checks);
      this.load();
    } catch (err) { showError($("rc-error"), err); }
  }
}
