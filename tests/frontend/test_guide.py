"""Each part's guide on the page ("what to do next"): the labs' steps (GET /api/labs, gantry_core.labs), the same
text the student's guide is built from, seen in a real Chromium, with axe clean on every tab that has one."""

from __future__ import annotations

import httpx
import pytest

from gantry_core.labs import LABS

from .conftest import doc_shot, ensure_session, tab
from .test_layout import axe_violations

pytestmark = pytest.mark.browser
TWIN_SPEED = 1.0  # nothing here runs on the twin: its session idles at the wall's pace (conftest.base)

SECTION = {"i": "part1", "ii": "part2", "iii": "part3", "iv": "part4", "crane": "crane", "balance": "inverted"}


def test_each_part_shows_its_steps_from_the_labs_with_the_controls_in_bold_and_axe_clean(page, base):
    served = httpx.get(base + "/api/labs").json()
    assert [p["key"] for lab in served for p in lab["parts"]] == list(SECTION)
    found = {}
    for lab in served:
        for part in lab["parts"]:
            sid = SECTION[part["key"]]
            tab(page, sid)
            guide = page.locator(f"#{sid} details.lab-guide")
            assert guide.count() == 1 and guide.get_attribute("open") is not None
            assert page.inner_text(f"#{sid} details.lab-guide summary") == "What to do next"
            shown = page.eval_on_selector_all(f"#{sid} details.lab-guide li", "els => els.map(e => e.textContent)")
            assert shown == [s.replace("**", "") for s in part["steps"]], sid
            bold = page.eval_on_selector_all(f"#{sid} details.lab-guide li strong", "els => els.map(e => e.textContent)")
            assert bold == [b for s in part["steps"] for b in s.split("**")[1::2]], sid
            # the guide sits under the part's text, before the part's own controls
            assert page.evaluate(f"document.querySelector('#{sid} p.lab-text').nextElementSibling.matches('details.lab-guide')")
            found[sid] = axe_violations(page)
    assert found == {sid: [] for sid in SECTION.values()}
    # what the page serves is gantry_core's: the same steps the docs' hook writes into the student's guide
    assert {p["key"]: p["steps"] for lab in served for p in lab["parts"]} == {
        p.key: list(p.steps) for lab in LABS.values() for p in lab.parts}


def test_the_guide_folds_away_and_the_overview_picture(page):
    ensure_session(page)
    tab(page, "part1")
    summary = page.locator("#part1 details.lab-guide summary")
    summary.click()  # a details element: closed by a click (or Enter), and open again
    assert page.locator("#part1 details.lab-guide li").first.is_hidden()
    summary.press("Enter")
    assert page.locator("#part1 details.lab-guide li").first.is_visible()
    page.wait_for_function("window.gantry.live.t.length > 200")  # the live strips have a few seconds drawn
    page.evaluate("document.activeElement.blur()")  # the picture without a focus ring
    doc_shot(page, "overview", full_page=False)
    assert page.errors == []
