// Plotly for the analysis charts, loaded after the page is up (its 4.8 MB bundle does not hold back the
// first paint or the live view); a chart drawn before it arrives waits for it.
let loading = null;

export function plotly() {
  if (window.Plotly) return Promise.resolve(window.Plotly);
  if (!loading) {
    loading = new Promise((resolve, reject) => {
      const s = document.createElement("script");
      s.src = "/vendor/plotly.min.js"; s.async = true;
      s.onload = () => resolve(window.Plotly);
      s.onerror = () => { loading = null; reject(new Error("the chart library did not load: reload the page")); };
      document.head.append(s);
    });
  }
  return loading;
}

// the same options on every chart: no cloud or lasso buttons, the mode bar only on hover and out of the Tab
// order (keyboard users have the chart's table), responsive to its box
export const CONFIG = { responsive: true, displaylogo: false, showSendToCloud: false, showEditInChartStudio: false,
  modeBarButtonsToRemove: ["sendDataToCloud", "lasso2d", "select2d", "toggleSpikelines"] };

export async function plot(id, traces, layout) {
  const P = await plotly();
  const el = document.getElementById(id);
  const empty = el.querySelector(".placeholder");
  if (empty) empty.remove();
  await P.react(el, traces, layout, CONFIG);
  for (const a of el.querySelectorAll(".modebar-btn")) a.setAttribute("tabindex", "-1");
  return el;
}

// predicted and measured of one quantity share a hue: predicted solid, measured dashed
export const HUE = { alpha: "#0b5fb3", x: "#2c7d35", v: "#b35a0b", model: "#0b5fb3", measured: "#b3261e" };
