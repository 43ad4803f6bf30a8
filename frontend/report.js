// The report to hand in: its authors (the owner and the lab partners added by name from the class), section,
// where failed runs go, the runs it leaves out, and a discussion per part, written on the page and saved in
// the notebook (PATCH /api/notebooks/{id}); the links to the PDF, HTML, Jupyter and zip exports.
import { api, esc, post, showError } from "./api.js";

const $ = (id) => document.getElementById(id);
const PARTS = [["i", "part1"], ["ii", "part2"], ["iii", "part3"], ["iv", "part4"], ["crane", "crane"], ["balance", "inverted"]];
const PLANS = { free_swing: "free swing", sine_test: "sine test", bode_sweep: "Bode sweep", tap_response: "tap response",
  step_response: "step response", shaped_move: "crane move", balance_tap: "balance tapped" };
const FORMATS = ["pdf", "html", "ipynb", "zip"];

export class Report {
  constructor(notebook) {
    this.notebook = notebook;
    this.saving = {};
    for (const [key, section] of PARTS) this.discussionField(key, $(section));
    notebook.on((nb) => this.show(nb));
    $("partner-form").addEventListener("submit", (e) => { e.preventDefault(); this.addPartner(); });
    $("report-section").addEventListener("change", () => this.save({ section: $("report-section").value }, $("report-error")));
    $("report-title").addEventListener("change", () => {
      if ($("report-title").value.trim()) this.save({ title: $("report-title").value.trim() }, $("report-error"));
    });
    $("report-failed").addEventListener("change", () => this.save({ failed_runs: $("report-failed").value }, $("report-error")));
    $("report-runs").addEventListener("change", () => {
      const out = [...$("report-runs").querySelectorAll("input[type=checkbox]")].filter((c) => !c.checked).map((c) => c.value);
      this.save({ left_out: out }, $("report-error"));
    });
    $("partners").addEventListener("click", (e) => {
      const id = e.target.dataset && e.target.dataset.partner;
      if (id) this.removePartner(id);
    });
  }

  discussionField(key, section) {
    if (!section) return;
    const box = document.createElement("div");
    box.className = "discussion";
    const what = { crane: "the crane moves", balance: "the balance" }[key] || `part (${key})`;
    box.innerHTML = `<h3><label for="discussion-${key}">Discussion of ${what}, for the report</label></h3>` +
      `<textarea id="discussion-${key}" rows="4" maxlength="20000" placeholder="What the runs show, and why they differ from the twin"></textarea>` +
      `<span id="discussion-${key}-saved" class="muted" aria-live="polite"></span>`;
    section.append(box);
    const area = box.querySelector("textarea");
    let timer = null;
    const save = () => {
      clearTimeout(timer);
      if (!this.notebook.id || area.value === (this.discussion(key))) return;
      $(`discussion-${key}-saved`).textContent = "saving…";
      this.save({ discussion: { [key]: area.value } }, $(`discussion-${key}-saved`))
        .then((ok) => { if (ok) $(`discussion-${key}-saved`).textContent = `saved ${new Date().toLocaleTimeString()}`; });
    };
    area.addEventListener("input", () => { clearTimeout(timer); timer = setTimeout(save, 1500); });
    area.addEventListener("blur", save);
  }

  discussion(key) { const d = this.notebook.data && this.notebook.data.discussion; return (d && d[key]) || ""; }

  // the server's answer updates the notebook's fields (not its runs or tables)
  async save(changes, errorEl) {
    try {
      const nb = await api("PATCH", `/api/notebooks/${this.notebook.id}`, changes);
      Object.assign(this.notebook.data, nb);
      showError(errorEl);
      this.show(this.notebook.data, true);
      return true;
    } catch (e) { showError(errorEl, e); return false; }
  }

  async addPartner() {
    showError($("partner-error"));
    const name = $("partner-name").value.trim();
    if (!name) return;
    try {
      const nb = await post(`/api/notebooks/${this.notebook.id}/partners`, { name });
      Object.assign(this.notebook.data, nb);
      $("partner-name").value = "";
      await this.notebook.refresh(); // the authors' names come with the notebook
    } catch (e) { showError($("partner-error"), e); }
  }

  async removePartner(id) {
    try {
      await api("DELETE", `/api/notebooks/${this.notebook.id}/partners/${encodeURIComponent(id)}`);
      await this.notebook.refresh();
    } catch (e) { showError($("partner-error"), e); }
  }

  show(nb, fieldsOnly = false) {
    if (!nb) return;
    for (const f of FORMATS) $(`report-${f}`).href = this.notebook.report(f);
    const authors = nb.authors || [];
    $("report-authors").textContent = authors.length ? authors.join(", ") : "no names yet (join the class, then add your partners)";
    $("partners").innerHTML = (nb.partners || []).map((p) =>
      `<li>${esc(p.name)} <button type="button" data-partner="${esc(p.id)}" aria-label="Remove ${esc(p.name)}">remove</button></li>`).join("");
    $("partner-form").hidden = !(nb.owner || "").startsWith("student:");
    if (document.activeElement !== $("report-section")) $("report-section").value = nb.section || "";
    if (document.activeElement !== $("report-title")) $("report-title").value = nb.title || "";
    $("report-failed").value = nb.failed_runs || "appendix";
    for (const [key] of PARTS) {
      const area = $(`discussion-${key}`);
      if (area && document.activeElement !== area && !fieldsOnly) area.value = this.discussion(key);
    }
    if (fieldsOnly && !nb.runs) return;
    const out = new Set(nb.left_out || []);
    const runs = (nb.runs || []).filter((r) => PLANS[r.plan]);
    $("report-runs").innerHTML = runs.length ? runs.map((r) =>
      `<li><label><input type="checkbox" value="${esc(r.id)}" ${out.has(r.id) ? "" : "checked"}> ${esc(PLANS[r.plan])} ${esc(r.id)}` +
      ` <span class="muted">${esc(r.state)}</span></label></li>`).join("") : `<li class="muted">no runs yet</li>`;
  }
}
