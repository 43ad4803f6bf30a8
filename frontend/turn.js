// The board is a student's (or the instructor's): joining the class, asking for the board, waiting in its queue.
import { api, esc, showError } from "./api.js";

const $ = (id) => document.getElementById(id);
const KEY = "gantry-person"; // the personal token from joining (a Bearer, kept on this computer)

export class Turn {
  constructor(live) {
    this.live = live; this.ticket = null; this.timer = null; this.rig = null;
    $("join").addEventListener("submit", (e) => { e.preventDefault(); this.join(); });
    $("leave-turn").addEventListener("click", () => this.leave());
  }

  get token() { return localStorage.getItem(KEY); }

  async show(backend) {
    if (backend !== "quanser") return;
    const rigs = await api("GET", "/api/rigs");
    this.rig = rigs.find((r) => r.kind === "quanser") || null;
    $("join").hidden = Boolean(this.token);
  }

  async join() {
    showError($("join-error"));
    try {
      const got = await api("POST", "/api/auth/join", { code: $("class-code").value.trim(), name: $("your-name").value.trim() });
      localStorage.setItem(KEY, got.token);
      $("join").hidden = true;
      $("turn-info").textContent = `joined as ${$("your-name").value.trim()}`;
    } catch (err) { showError($("join-error"), err); }
  }

  // a session at once if the rig (the board, or a lab rig's `rigId`) is free; else a place in its queue, and
  // the session when the turn comes
  async start(rigId) {
    try {
      return await this.live.start(rigId ? undefined : "quanser", this.token, rigId);
    } catch (err) {
      const id = rigId || (this.rig && this.rig.id);
      if (err.status !== 409 || !id || !this.token || !/queue/.test(err.message)) throw err;
      this.ticket = await api("POST", `/api/rigs/${id}/queue`, undefined, this.token);
      this.poll();
      return null;
    }
  }

  // the ticket's changes pushed over a websocket (GET /api/tickets/{t} every second if it cannot connect)
  poll() {
    clearInterval(this.timer);
    const ticket = this.ticket;
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/tickets/${ticket.ticket}/stream`);
    this.ws = ws;
    let heard = false;
    ws.onopen = () => ws.send(JSON.stringify({ type: "auth", token: this.token }));
    ws.onmessage = (ev) => { heard = true; this.pushed = true; this.update(JSON.parse(ev.data)); };
    ws.onclose = () => { if (this.ticket === ticket && this.ws === ws) this.fallback(heard); };
  }

  fallback(heard) {
    if (heard) { this.poll(); return; } // the push ended early (a restart): connect again
    const tick = async () => {
      try { this.update(await api("GET", `/api/tickets/${this.ticket.ticket}`, undefined, this.token)); }
      catch (err) { showError($("session-error"), err); }
    };
    tick();
    this.timer = setInterval(tick, 1000);
  }

  update(t) {
    this.render(t);
    if (t.state === "granted" && t.operator_token && (!this.live.session || this.live.session.id !== t.session_id)) {
      sessionStorage.setItem(`gantry-token-${t.session_id}`, t.operator_token);
      this.live.connect(t.session_id, t.operator_token);
    }
    if (t.state === "done" || t.state === "expired") { clearInterval(this.timer); this.ticket = null; this.ws = null; }
  }

  render(t) {
    $("leave-turn").hidden = !(t.state === "waiting" || t.state === "granted");
    $("leave-turn").textContent = t.state === "granted" ? "End my turn" : "Leave the queue";
    const min = (s) => `${Math.ceil(s / 60)} min`;
    $("turn-info").innerHTML = t.state === "waiting"
      ? (t.readying ? "the rig is being made ready for you…" : `in the queue: place ${t.position}, at most ${min(t.wait_s)}`)
      : t.state === "granted" ? `your turn: ${min(t.slot_left_s)} left` : esc(t.reason || t.state);
  }

  async leave() {
    if (!this.ticket) return;
    try { this.render(await api("DELETE", `/api/tickets/${this.ticket.ticket}`, undefined, this.token)); } catch (err) { showError($("session-error"), err); }
  }
}
