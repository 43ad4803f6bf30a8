"""The design explorer in the browser: the map draws as its cells stream in, a click loads the poles, auto-tune."""

from __future__ import annotations

import pytest

from .conftest import doc_shot, tab

pytestmark = pytest.mark.browser
TWIN_SPEED = 1.0  # nothing here runs on the twin: its session idles at the wall's pace (conftest.base)

# every value the bar was given: a callback comes once for all the changes of a task (chunks that arrive in one
# read are drawn in one), so each change's value is read from the records (the next one's old value), not the bar
WATCH_PROGRESS = """() => {
  const p = document.getElementById('ex-progress');
  window.__progress = [];
  new MutationObserver((records) => {
    for (const r of records.slice(1)) window.__progress.push(Number(r.oldValue));
    window.__progress.push(p.value);
  }).observe(p, { attributes: true, attributeFilter: ['value'], attributeOldValue: true });
}"""


def test_the_map_draws_with_progress_and_a_click_loads_the_poles(page, shots):
    tab(page, "explore")
    page.select_option("#ex-controller", "integral")
    page.fill("#ex-x-n", "12")
    page.fill("#ex-y-n", "12")
    page.evaluate(WATCH_PROGRESS)
    page.click("#ex-draw")
    page.wait_for_function("document.getElementById('ex-status').innerText.includes('twin runs in')", timeout=60_000)
    progress = page.evaluate("window.__progress")
    assert len(set(progress)) >= 5 and progress[-1] == 1 and progress == sorted(progress), progress
    cells = page.evaluate("window.gantry.explorer.cells")
    assert len(cells) == 144 and all(c is not None for c in cells)  # every cell arrived
    z = page.evaluate("document.getElementById('ex-chart').data[0].z")
    assert len(z) == 12 and all(len(row) == 12 for row in z)
    # blank (null) only where the design never settles, and such a cell is crossed as breaking 'settling'
    for r, row in enumerate(z):
        for c, v in enumerate(row):
            assert (v is None) == (cells[r * 12 + c]["m"]["settling_time_s"] is None)
            assert v is not None or "settling" in cells[r * 12 + c]["b"]
    pins = page.evaluate("document.getElementById('ex-chart').data[2].text")
    assert pins == ["table 7", "table 8"]
    label = page.get_attribute("#ex-chart", "aria-label")
    assert "table 7 breaks" in label and "table 8 feasible" in label
    doc_shot(page, "explorer-map")  # the docs' picture

    # a real click on the first cell (slowest omega_n, slowest extra poles: a feasible corner)
    page.locator("#ex-chart").scroll_into_view_if_needed()
    xy = page.evaluate("""() => {
      const el = document.getElementById('ex-chart'), L = el._fullLayout, b = el.getBoundingClientRect();
      const xv = el.data[0].x[0], yv = el.data[0].y[0];
      return [b.left + L.xaxis._offset + L.xaxis.l2p(xv), b.top + L.yaxis._offset + L.yaxis.l2p(yv)];
    }""")
    page.mouse.move(xy[0] + 3, xy[1] - 3)
    page.mouse.click(xy[0] + 3, xy[1] - 3)
    page.wait_for_function("document.getElementById('ex-pick').innerText.startsWith('Loaded into part (iv)')")
    poles = page.input_value("#part4-poles")
    assert poles.startswith("-") and poles.count(",") == 2, poles  # the upper half: the pair, a pair, a real pole
    assert "within every limit" in page.inner_text("#ex-pick")
    tab(page, "part4")
    page.click("#part4-compute")
    page.wait_for_function("document.getElementById('part4-K').innerText.startsWith('[')")
    assert page.evaluate("window.gantry") and page.errors == []


def test_auto_tune_explains_its_limit_and_loads_its_poles(page):
    tab(page, "explore")
    page.select_option("#ex-controller", "regulator")
    page.click("#ex-tune")
    page.wait_for_function("document.getElementById('ex-tuned').innerText.includes('Limited by')", timeout=90_000)
    text = page.inner_text("#ex-tuned")
    assert "twin runs" in text and ("voltage" in text or "travel" in text or "chatter" in text), text
    page.click("#ex-load-tuned")
    page.wait_for_function("document.getElementById('ex-pick').innerText.startsWith('Loaded into part (iii)')")
    assert page.input_value("#part3-poles").count(",") == 2
    assert page.errors == []
