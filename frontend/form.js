// Inputs that cannot lie: a field that is empty, not a number or out of its limits is an error shown next to
// it (and announced), and the caller sends nothing. Limits are the field's min and max, which the page sets
// from the server's (GET /api/limits, or the session's own window and tap limit).

function errorSpan(el) {
  const id = `${el.id}-error`;
  let span = document.getElementById(id);
  if (!span) {
    span = document.createElement("span");
    span.id = id; span.className = "error field-error"; span.setAttribute("role", "alert");
    (el.closest("label") || el).after(span);
  }
  if (!el.dataset.checked) { el.dataset.checked = "1"; el.addEventListener("input", () => fieldError(el, "")); }
  return span;
}

export function fieldError(el, text) {
  const span = errorSpan(el);
  span.textContent = text;
  if (text) { el.setAttribute("aria-invalid", "true"); el.setAttribute("aria-describedby", span.id); }
  else { el.removeAttribute("aria-invalid"); el.removeAttribute("aria-describedby"); }
}

const label = (el) => {
  const l = el.closest("label");
  return l ? l.textContent.replace(/\s+/g, " ").trim() : el.id;
};

// the field's number, or null (with the error shown) if it is empty, not a number or outside [min, max]
export function num(id) {
  const el = document.getElementById(id);
  const raw = el.value.trim(), name = label(el);
  const min = el.min === "" ? -Infinity : Number(el.min), max = el.max === "" ? Infinity : Number(el.max);
  let why = "";
  const v = Number(raw);
  if (el.validity && el.validity.badInput) why = `${name}: not a number`;
  else if (raw === "") why = `${name}: enter a number`;
  else if (!Number.isFinite(v)) why = `${name}: not a number`;
  else if (v < min || v > max) why = `${name}: must be between ${min} and ${max}`;
  else if (el.step === "1" && !Number.isInteger(v)) why = `${name}: must be a whole number`;
  fieldError(el, why);
  return why ? null : v;
}

// every field of ids read (each error shown), or null if any is wrong: then nothing is to be sent
export function nums(ids) {
  const out = {};
  let ok = true;
  for (const [key, id] of Object.entries(ids)) { out[key] = num(id); if (out[key] === null) ok = false; }
  return ok ? out : null;
}

export function setBounds(id, min, max) {
  const el = document.getElementById(id);
  if (!el) return;
  el.min = String(+min.toFixed(4)); el.max = String(+max.toFixed(4));
}

// "-1.8182 + 1.9067j, -10" -> ["-1.8182+1.9067j", "-1.8182-1.9067j", "-10"]; i or j, spaces anywhere around the
// sign; a complex pole's conjugate is added unless given. Throws with the text it could not read.
const NUM = String.raw`\d+(?:\.\d*)?(?:e[-+]?\d+)?|\.\d+(?:e[-+]?\d+)?`;
const POLE = new RegExp(String.raw`^([-+]?(?:${NUM}))(?:([-+])(${NUM})?[ij])?$|^([-+]?(?:${NUM})?)[ij]$`, "i");

export function polesFromText(text) {
  // a sign with spaces around it joins an imaginary part to its real part: "-1.8 + 1.9j" is one pole, "-10 -20" two
  const joined = text.replace(/([\d.])\s+([ij])(?![a-z])/gi, "$1$2").replace(new RegExp(String.raw`\s*([-+])\s*(?=(?:${NUM})?[ij](?![a-z]))`, "gi"), "$1");
  const items = joined.split(/[,;]|\s+/).map((s) => s.trim()).filter(Boolean);
  if (!items.length) throw new Error("enter the poles, e.g. -1.8182+1.9067j, -10, -20");
  const parsed = items.map((item) => {
    const m = item.match(POLE);
    if (!m) throw new Error(`could not read "${item}" as a pole: write it as -2, -1.8+1.9j or -1.8 + 1.9i`);
    if (m[4] !== undefined) { const im = m[4] === "" || m[4] === "+" ? 1 : m[4] === "-" ? -1 : Number(m[4]); return [0, im]; }
    const im = m[2] ? (m[2] === "-" ? -1 : 1) * (m[3] === undefined ? 1 : Number(m[3])) : 0;
    return [Number(m[1]), im];
  });
  const key = ([re, im]) => `${re}|${im}`;
  const have = new Set(parsed.map(key));
  const out = [];
  for (const [re, im] of parsed) {
    out.push(text1(re, im));
    if (im !== 0 && !have.has(key([re, -im]))) { out.push(text1(re, -im)); have.add(key([re, -im])); }
  }
  return out;
}

const text1 = (re, im) => (im === 0 ? String(re) : `${re}${im < 0 ? "-" : "+"}${Math.abs(im)}j`);
