// Each part's heading and text from the labs as data (GET /api/labs, gantry_core.labs): the page says what the
// report and the notebook say, from one place. The parts' forms and charts are their own modules'.
import { get } from "./api.js";

export const SECTION = { i: "part1", ii: "part2", iii: "part3", iv: "part4", crane: "crane", balance: "inverted" };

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
      section.dataset.lab = lab.key;
    }
  }
  window.gantry.labs = labs;
  return labs;
}
