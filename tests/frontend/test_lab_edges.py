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


def test_a_sweep_from_the_page_names_its_frequency_and_table_4_reads_in_order(page):
    """The sweep's amplitude left empty (the server picks it); the status names the point and frequency running;
    Table 4 comes by omega (a sine test run after it in its place), one line a row, a long note under it.

    The sweep is above the coupled mode (9 V chosen, the pendulum within about 11 deg), and the test beyond the
    linear range (7 V at 7 rad/s, about 24 deg) comes last: a centring from so large a swing was seen to trip
    x_limit on a loaded machine (the session's events said so), which is the next run's concern, not this test's."""
    ensure_session(page)
    tab(page, "part2")
    page.fill("#sweep-min", "12")
    page.fill("#sweep-max", "14")
    page.fill("#sweep-count", "2")
    assert page.input_value("#sweep-amp") == ""
    page.click("#run-sweep")
    page.wait_for_function("document.getElementById('sine-status').innerText.includes('point 2 of 2, 14 rad/s')",
                           timeout=90_000)
    page.wait_for_function("document.getElementById('sine-status').innerText.includes('points measured at')",
                           timeout=90_000)
    status = page.inner_text("#sine-status")
    assert "the largest that stays in the window at every point" in status, status
    page.evaluate("window.gantry.notebook.run({plan: 'sine_test', amplitude_v: 7, omega_rad_s: 7})")
    page.wait_for_function("window.gantry.notebook.table('table4').rows.length === 3", timeout=60_000)
    rows = page.evaluate("Array.from(document.querySelector('#table4 tbody').rows).map(r => "
                         "[Number(r.cells[0].innerText), r.getBoundingClientRect().height, r.cells[10].innerText])")
    assert [r[0] for r in rows] == [7, 12, 14]
    line = page.evaluate("document.querySelector('#table4 thead tr').getBoundingClientRect().height")
    assert all(r[1] <= 1.5 * line for r in rows), rows  # one line a row, however long the note
    noted = [r for r in rows if r[2] != "—"]
    assert noted and all(r[2].startswith("see note ") for r in noted), rows
    notes = page.evaluate("Array.from(document.querySelectorAll('#table4-notes li')).map(li => li.innerText)")
    assert notes and all("linear" in n for n in notes), notes
    assert page.errors == []
