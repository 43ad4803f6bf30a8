// Calls to the server; errors become readable sentences shown next to the field they concern.

export class ApiError extends Error {
  constructor(status, message, fields) { super(message); this.status = status; this.fields = fields; }
}

function describe(status, body) {
  const d = body && body.detail;
  if (Array.isArray(d)) {
    const fields = d.map((e) => (e.loc || []).filter((p) => p !== "body").join("."));
    const text = d.map((e, i) => (fields[i] ? `${fields[i]}: ` : "") + e.msg).join("; ");
    return new ApiError(status, text, fields);
  }
  return new ApiError(status, typeof d === "string" ? d : `request failed (HTTP ${status})`, []);
}

export async function api(method, path, body, token) {
  const headers = { "content-type": "application/json" };
  if (token) headers.authorization = `Bearer ${token}`;
  const res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const data = await res.json().catch(() => null);
  if (!res.ok) throw describe(res.status, data);
  return data;
}

export const post = (path, body, token) => api("POST", path, body, token);
export const get = (path) => api("GET", path);

export function showError(el, err) {
  if (!el) return;
  el.textContent = err ? (err.message || String(err)) : "";
  if (err) console.warn(`#${el.id}: ${el.textContent}`); // for whoever reads the console (a test's failure report)
}

// text typed by a user (a recording's label) goes into HTML escaped: a watcher's page must not run it
export const esc = (v) => String(v).replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);

export const fmt = (v, d = 3) => (v === null || v === undefined || Number.isNaN(v) ? "—" : Number(v).toFixed(d));
export const cx = (p) => (Math.abs(p[1]) < 1e-9 ? fmt(p[0], 4) : `${fmt(p[0], 4)}${p[1] < 0 ? "−" : "+"}${fmt(Math.abs(p[1]), 4)}j`);
