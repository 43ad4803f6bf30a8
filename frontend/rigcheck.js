// The rig check (commissioning): a board takes no law until it passes; on the twin it shows what it checks.
import { esc, get, showError } from "./api.js";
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
        <tbody><tr><td colspan="3" class="muted">not run yet</td></tr></tbody></table>`;
    $("rc-run").addEventListener("click", () => this.run());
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
