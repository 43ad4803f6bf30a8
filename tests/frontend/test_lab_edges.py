"""The rough edges of the lab's parts (#27), in the browser: predictions from where a run starts, the sweep."""

from __future__ import annotations

import json

import pytest

from .conftest import ensure_session, tab

pytestmark = pytest.mark.browser


def simulate_bodies(pg):
    """The bodies of the page's POST /api/simulate requests from now on."""
    seen: list[dict] = []
    pg.on("request", lambda r: seen.append(json.loads(r.post_data)) if r.url.endswith("/api/simulate") else None)
    return seen


def test_part_iii_predicts_from_mid_window_and_part_iv_from_its_start(page):
    """The auto-tuned regulator's tap from x_c = 0 would leave the window by its left edge (5 cm away); the run
    starts mid-window after a centre, and the page predicts from there: no warning. Part (iv)'s warning (a move
    to 0.59 m overshoots the window) shows once, and goes when the target changes to one that fits."""
    ensure_session(page)
    tuned = page.evaluate("fetch('/api/autotune', {method: 'POST', headers: {'content-type': 'application/json'},"
                          " body: JSON.stringify({controller: 'regulator'})}).then(r => r.json())")
    poles = ", ".join(f"{re:.6g}{im:+.6g}j" if im else f"{re:.6g}" for re, im in tuned["best"]["poles"] if im >= 0)
    bodies = simulate_bodies(page)
    tab(page, "part3")
    page.fill("#part3-poles", poles)
    page.click("#part3-compute")
    page.wait_for_function("(document.getElementById('part3-chart').data || []).length === 2")
    mid = sum(page.evaluate("window.gantry.limits.window_m")) / 2
    assert bodies[-1]["start"] == {"x_m": pytest.approx(mid, abs=1e-12)} and mid == pytest.approx(0.275, abs=1e-9)
    assert page.inner_text("#part3-warnings") == ""
    x = page.evaluate("document.getElementById('part3-chart').data[1].y")
    assert x[0] == pytest.approx(0.275, abs=1e-3)

    tab(page, "part4")
    page.fill("#part4-poles", "-2+2j, -7+3j, -10")
    page.fill("#part4-start", "0")
    page.fill("#part4-target", "0.59")
    page.click("#part4-compute")
    page.wait_for_function("document.getElementById('part4-warnings').innerText.includes('x limit')")
    warning = page.inner_text("#part4-warnings")
    assert warning.count("x limit") == 1 and "from x_c = 0" in warning, warning
    n = len(bodies)
    page.fill("#part4-target", "0.5")  # K stays; the page predicts again, and the warning no longer holds
    page.wait_for_function("(y => Math.abs(y[y.length - 1] - 0.5) < 0.005)(document.getElementById('part4-chart').data[1].y)")
    assert page.inner_text("#part4-warnings") == "" and page.inner_text("#part4-K").startswith("[")
    assert len(bodies) > n and bodies[-1]["controller"]["target_m"] == 0.5 and bodies[-1]["start"] == {"x_m": 0}
    page.fill("#part4-start", "0.3")  # from 0.3 m
    page.wait_for_function("document.getElementById('part4-chart').data[1].y[0] > 0.29")
    assert bodies[-1]["start"] == {"x_m": 0.3}
    assert page.inner_text("#part4-warnings") == ""
    assert page.errors == []
