// The board is a student's (or the instructor's): joining the class, asking for the board, waiting in its queue
// (watching the rig meanwhile), the turn with End my turn and the time left, and the student's open sessions.
import { api, esc, showError } from "./api.js";

const $ = (id) => document.getElementById(id);
const KEY = "gantry-person"; // the personal token from joining (a Bearer, kept on this computer)

export class Turn {
  constructor(live) {
    this.live = live; this.ticket = null; this.timer = null; this.rig = null; this.watching = null;
    $("join").addEventListener("submit", (e) => { e.preventDefault(); this.join(); });
    $("leave-turn").addEventListener("click", () => this.leave());
    $("my-sessions").addEventListener("click", (e) => {
      const b = e.target.closest("button[data-end]");
      if (b) this.end(b.dataset.end);
    });
    setInterval(() => { if (this.token) this.sessions().catch(() => {}); }, 5000);
  }

  get token() { return localStorage.getItem(KEY); }

  async show(backend) {
    if (this.token) { this.resume().catch(() => {}); this.sessions().catch(() => {}); }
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

  // a reload or a new tab: the place in a queue, or the turn (back within the grace, it is still yours)
  async resume() {
    if (this.ticket) return;
    const mine = await api("GET", "/api/tickets", undefined, this.token);
    const t = mine.find((x) => x.state === "granted") || mine[0];
    if (t && !this.ticket) { this.ticket = t; this.update(t); this.poll(); }
  }

  // a session at once if the rig (the board, or a lab rig's `rigId`) is free; else a place in its queue, and
  // the session when the turn comes. Either way the turn has a ticket: End my turn and the time left.
  async start(rigId) {
    try {
      const s = await this.live.start(rigId ? undefined : "quanser", this.token, rigId);
      if (s.ticket) { this.ticket = s.ticket; this.render(s.ticket); this.poll(); }
      this.sessions().catch(() => {});
      return s;
    } catch (err) {
      const id = rigId || (this.rig && this.rig.id);
      if (err.status !== 409 || !id || !this.token || !/queue/.test(err.message)) throw err;
      this.ticket = await api("POST", `/api/rigs/${id}/queue`, undefined, this.token);
      this.update(this.ticket);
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
    const s = this.live.session;
    if (t.state === "granted" && t.operator_token && this.live.token !== t.operator_token) { // not connected as it yet
      sessionStorage.setItem(`gantry-token-${t.session_id}`, t.operator_token);
      this.watching = null;
      this.live.connect(t.session_id, t.operator_token);
      this.sessions().catch(() => {});
    } else if (t.state === "waiting" && t.watch_session_id && t.watch_session_id !== this.watching
               && !(s && this.live.isOperator && s.state !== "closed")) {
      this.watching = t.watch_session_id; // the rig they wait for, live, as an observer (never their own work)
      this.live.connect(t.watch_session_id, null);
    }
    if (t.state === "done" || t.state === "expired") { clearInterval(this.timer); this.ticket = null; this.ws = null; }
  }

  render(t) {
    $("leave-turn").hidden = !(t.state === "waiting" || t.state === "granted");
    $("leave-turn").textContent = t.state === "granted" ? "End my turn" : "Leave the queue";
    const min = (s) => (s < 60 ? `${Math.max(0, Math.round(s))} s` : `${Math.ceil(s / 60)} min`);
    $("turn-info").innerHTML = t.state === "waiting"
      ? (t.readying ? "the rig is being made ready for you…"
        : `in the queue: place ${t.position}, at most ${min(t.wait_s)}${t.watch_session_id ? " · watching the rig" : ""}`)
      : t.state === "granted" ? `your turn: ${min(t.slot_left_s)} left` : esc(t.reason || t.state);
  }

  async leave() {
    if (!this.ticket) return;
    try { this.update(await api("DELETE", `/api/tickets/${this.ticket.ticket}`, undefined, this.token)); } catch (err) { showError($("session-error"), err); }
  }

  // the student's open sessions, wherever they were opened (another tab, a script), each with End
  async sessions() {
    if (!this.token) return;
    const open = await api("GET", "/api/sessions?mine=true", undefined, this.token);
    const box = $("my-sessions");
    box.hidden = !open.length;
    const html = open.length ? "Your open sessions: " + open.map((s) => `<span class="my-session" data-session="${esc(s.id)}">` +
      `${esc(s.id)} (${s.backend === "sim" ? "twin" : esc(s.rig || "board")}, ${esc(s.state)}) ` +
      `<button type="button" data-end="${esc(s.id)}">End</button></span>`).join(" ") : "";
    if (box.innerHTML !== html) box.innerHTML = html;
  }

  async end(sid) {
    showError($("session-error"));
    try {
      await api("DELETE", `/api/sessions/${sid}`, undefined, this.token);
      await this.sessions();
    } catch (err) { showError($("session-error"), err); }
  }
}
