// Each part's heading, text and guide ("what to do next") from the labs as data (GET /api/labs,
// gantry_core.labs): the page says what the report, the notebook and the student's guide say, from one place.
// The parts' forms and charts are their own modules'.
import { get } from "./api.js";

export const SECTION = { i: "part1", ii: "part2", iii: "part3", iv: "part4", crane: "crane", balance: "inverted" };

// "**Run free swing** when …": the bold names a control; built from text nodes, never as HTML
function step(text) {
  const li = document.createElement("li");
  text.split("**").forEach((piece, i) => {
    if (!piece) return;
    if (i % 2) {
      const b = document.createElement("strong");
      b.textContent = piece;
      li.append(b);
    } else li.append(piece);
  });
  return li;
}

function guide(section, part) {
  let box = section.querySelector("details.lab-guide");
  if (!box) {
    box = document.createElement("details");
    box.className = "lab-guide";
    box.open = true;
    const summary = document.createElement("summary");
    summary.textContent = "What to do next";
    box.append(summary, document.createElement("ol"));
  }
  box.querySelector("ol").replaceChildren(...part.steps.map(step));
  return box;
}

export async function applyLabs() {
  const labs = await get("/api/labs");
  for (const lab of labs) {
    for (const part of lab.parts) {
      const section = document.getElementById(SECTION[part.key]);
      if (!section) continue;
      const h2 = section.querySelector("h2");
      if (h2) h2.textContent = part.title;
      let text = section.querySelector("p.lab-text");
      if (!text) {
        text = document.createElement("p");
        text.className = "lab-text";
        (h2 || section.firstChild) ? (h2 || section.firstChild).after(text) : section.prepend(text);
      }
      text.textContent = part.text;
      text.after(guide(section, part));
      section.dataset.lab = lab.key;
    }
  }
  window.gantry.labs = labs;
  return labs;
}
