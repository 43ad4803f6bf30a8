"""The page on every screen, by touch, keyboard and screen reader; inputs that cannot lie; the live view's parts.

A real Chromium at 1440, 1024 and 390 px against a real server; axe-core (npm, package-lock.json) checks each
tab at each width. Screenshots of every tab at every width go to artifacts/screenshots/."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
import pytest

from ..conftest import browser_page
from .conftest import ensure_session, tab

pytestmark = pytest.mark.browser
TWIN_SPEED = 1.0  # nothing here runs on the twin: its session idles at the wall's pace (conftest.base)

AXE = Path(__file__).resolve().parents[2] / "node_modules" / "axe-core" / "axe.min.js"
WIDTHS = {"1440": (1440, 900), "1024": (1024, 768), "390": (390, 844)}
TABS = ["part1", "part2", "part3", "part4", "crane", "inverted", "explore", "recordings", "commission"]


def axe_violations(pg) -> list[str]:
    if not pg.evaluate("typeof window.axe !== 'undefined'"):
        assert AXE.is_file(), "axe-core is missing: run the README's test command (bash scripts/check), which runs npm ci"
        pg.add_script_tag(path=str(AXE))
    found = pg.evaluate("""async () => {
        const r = await axe.run(document, { resultTypes: ['violations'] });
        return r.violations.filter(v => v.impact === 'serious' || v.impact === 'critical')
            .map(v => `${v.id} (${v.impact}): ${v.nodes.slice(0, 3).map(n => n.target.join(' ')).join(' | ')}`);
    }""")
    return list(found)


@pytest.mark.parametrize("width", list(WIDTHS))
def test_every_tab_at_every_width_by_touch_and_keyboard_with_stop_in_sight_and_axe_clean(browser, base, shots, width):
    w, h = WIDTHS[width]
    with browser_page(browser, viewport={"width": w, "height": h}, has_touch=True) as (pg, errors):
        pg.goto(base + "/")
        pg.wait_for_function("window.gantry && window.gantry.state.model !== null && window.Plotly !== undefined")
        pg.tap("#start-sim")
        pg.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.t.length > 50")
        found = {}
        for name in TABS:
            pg.tap(f"[data-tab={name}]")  # by touch
            assert pg.is_visible(f"#{name}") and pg.get_attribute(f"[data-tab={name}]", "aria-selected") == "true"
            pg.wait_for_timeout(300)  # Plotly resizes a chart that was hidden
            over = pg.evaluate("document.documentElement.scrollWidth - window.innerWidth")
            assert over <= 0, f"{name} at {w} px scrolls sideways by {over} px"
            pg.evaluate("window.scrollTo(0, document.body.scrollHeight)")
            box = pg.locator("#stop").bounding_box()
            assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= h, f"STOP out of sight: {box}"
            pg.evaluate("window.scrollTo(0, 0)")
            pg.screenshot(path=str(shots / f"layout-{w}-{name}.png"), full_page=True)
            found[name] = axe_violations(pg)
        assert found == {name: [] for name in TABS}
        # the keyboard: one tab stop for the tab list, arrows, Home and End move and select
        pg.focus("[data-tab=part1]")
        pg.tap("[data-tab=part1]")
        for expected in ["part2", "part3", "part4", "crane", "inverted", "explore", "recordings", "commission", "part1"]:
            pg.keyboard.press("ArrowRight")
            assert pg.evaluate("document.activeElement.dataset.tab") == expected
            assert pg.is_visible(f"#{expected}")
        pg.keyboard.press("End")
        assert pg.evaluate("document.activeElement.dataset.tab") == "commission"
        pg.keyboard.press("Home")
        assert pg.evaluate("document.activeElement.dataset.tab") == "part1"
        assert pg.evaluate("[...document.querySelectorAll('[role=tab]')].filter(t => t.tabIndex === 0).length") == 1
        assert pg.locator("h1").count() == 1
        assert errors == []


def sent(pg, action):
    """The API requests the page makes while it does action()."""
    urls: list[str] = []
    listener = lambda r: urls.append(r.url) if "/api/" in r.url and r.method == "POST" else None  # noqa: E731
    pg.on("request", listener)
    try:
        action()
        pg.wait_for_timeout(300)
    finally:
        pg.remove_listener("request", listener)
    return urls


@pytest.mark.parametrize(("part", "field", "value", "words"), [
    ("part3", "part3-tap", "", "enter a number"),
    ("part3", "part3-tap", "9", "between -5 and 5"),
    ("part4", "part4-target", "0.9", "between -0.05 and 0.6"),
    ("part4", "part4-start", "", "enter a number"),
], ids=["empty tap", "tap over the rig's limit", "target outside the window", "empty start"])
def test_a_bad_field_is_an_error_next_to_it_and_nothing_is_sent(page, part, field, value, words):
    ensure_session(page)
    tab(page, part)
    page.fill(f"#{part}-poles", "-1.8182+1.9067j, -10, -20" if part == "part3" else "-2+2j, -7+3j, -10")
    page.fill(f"#{field}", value)
    for button in ("compute", "run"):
        assert sent(page, lambda b=button: page.click(f"#{part}-{b}")) == []
        assert words in page.inner_text(f"#{field}-error")
    assert page.get_attribute(f"#{field}", "aria-invalid") == "true"
    assert page.get_attribute(f"#{field}", "aria-describedby") == f"{field}-error"
    page.fill(f"#{field}", "0.5")  # typing clears the error
    assert page.inner_text(f"#{field}-error") == ""


def test_typed_text_in_a_number_field_is_not_zero(page):
    ensure_session(page)
    tab(page, "part2")
    page.fill("#sine-amp", "")
    page.focus("#sine-amp")
    page.keyboard.type("1e")  # what Chromium lets one type into a number field that is not a number
    assert sent(page, lambda: page.click("#run-sine")) == []
    assert "not a number" in page.inner_text("#sine-amp-error")
    page.fill("#sine-amp", "0.5")


def test_the_fields_limits_are_the_servers(page, base):
    """One source: the page's bounds come from GET /api/limits and agree with the run plans' schema."""
    lim = httpx.get(base + "/api/limits").json()
    plans = httpx.get(base + "/openapi.json").json()["components"]["schemas"]
    tap = plans["TapResponsePlan"]["properties"]["alpha_dot_rad_s"]
    page.wait_for_function("window.gantry.limitsLoaded === true")
    bounds = page.evaluate("""() => Object.fromEntries(['part3-tap', 'part4-target', 'part4-start', 'sine-amp']
        .map(id => [id, [Number(document.getElementById(id).min), Number(document.getElementById(id).max)]]))""")
    assert bounds["part3-tap"] == [-lim["tap_max_rad_s"], lim["tap_max_rad_s"]] == [tap["minimum"], tap["maximum"]]
    assert bounds["part4-target"] == bounds["part4-start"] == pytest.approx(lim["window_m"], abs=1e-9)
    assert lim["window_m"] == pytest.approx([-0.05, 0.6])  # X_MAX inside the end stops less their margin
    assert bounds["sine-amp"][1] == lim["v_max"] == plans["SineTestPlan"]["properties"]["amplitude_v"]["maximum"]


def test_a_changed_input_makes_k_stale_and_run_uses_only_the_k_shown(page):
    ensure_session(page)
    tab(page, "part3")
    page.fill("#part3-tap", "1.571")
    page.fill("#part3-poles", "-1.8182 + 1.9067j, -10, -20")  # spaces around the sign
    page.click("#part3-compute")
    page.wait_for_function("document.getElementById('part3-K').innerText.startsWith('[')")
    assert page.evaluate("window.gantry.notebook.active") is None
    page.fill("#part3-poles", "-3+3j, -10, -20")
    assert "compute again" in page.inner_text("#part3-K")
    assert sent(page, lambda: page.click("#part3-run")) == []
    assert "compute the gains first" in page.inner_text("#part3-run-error")
    page.click("#part3-compute")  # a bad compute after a good one leaves no K behind
    page.wait_for_function("document.getElementById('part3-K').innerText.startsWith('[')")
    assert page.inner_text("#part3-run-error") == ""  # a success clears the old error
    page.fill("#part3-poles", "1, -2, -3, -4")
    page.click("#part3-compute")
    page.wait_for_function("document.getElementById('part3-poles-error').innerText.includes('right half-plane')")
    assert page.inner_text("#part3-K") == "—"
    assert sent(page, lambda: page.click("#part3-run")) == []


@pytest.mark.parametrize(("text", "poles"), [
    ("-1.8182 + 1.9067j, -10, -20", ["-1.8182+1.9067j", "-1.8182-1.9067j", "-10", "-20"]),
    ("-1.8182+1.9067i -10 -20", ["-1.8182+1.9067j", "-1.8182-1.9067j", "-10", "-20"]),
    ("-2+2j; -7 - 3 j, -10", ["-2+2j", "-2-2j", "-7-3j", "-7+3j", "-10"]),
    ("-1e1, -.5", ["-10", "-0.5"]),
    ("-2+2j, -2-2j", ["-2+2j", "-2-2j"]),
])
def test_the_pole_parser_reads_what_people_type(page, text, poles):
    got = page.evaluate("async (t) => (await import('/static/form.js')).polesFromText(t)", text)
    assert got == poles


def test_live_strip_decimation_is_numpys_min_and_max_per_pixel_column(page):
    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(0, 30, 7500))
    t[3000:3100] = np.linspace(t[2999], t[2999] + 1e-3, 100)  # a burst in one column
    y = np.sin(t) + 0.1 * rng.standard_normal(t.size)
    lo, hi = page.evaluate("""async ([t, y]) => { const { decimate } = await import('/static/strip.js');
        const d = decimate(t, y, 0, 30, 600); return [Array.from(d.lo), Array.from(d.hi)]; }""",
                           [t.tolist(), y.tolist()])
    col = np.minimum(599, np.floor(t / (30 / 600)).astype(int))
    exp_lo = np.full(600, np.nan)
    exp_hi = np.full(600, np.nan)
    np.fmin.at(exp_lo, col, y)
    np.fmax.at(exp_hi, col, y)
    lo_a = np.array([np.nan if v is None else v for v in lo])
    hi_a = np.array([np.nan if v is None else v for v in hi])
    np.testing.assert_array_equal(np.isnan(lo_a), np.isnan(exp_lo))
    np.testing.assert_allclose(lo_a, exp_lo, rtol=0, atol=0)
    np.testing.assert_allclose(hi_a, exp_hi, rtol=0, atol=0)


def test_the_live_view_draws_by_columns_and_the_rig_only_when_it_moves(page):
    ensure_session(page)
    view = "window.gantry.view"
    page.wait_for_timeout(1000)
    rig0 = page.evaluate(f"{view}.rig.draws")
    page.wait_for_timeout(1000)
    assert page.evaluate(f"{view}.rig.draws") - rig0 <= 2  # a still rig is not redrawn
    d0, t0 = page.evaluate(f"[{view}.strips[0][0].draws, window.gantry.live.latestT]")
    page.evaluate("() => window.gantry.live.command({type: 'release', alpha0_deg: 10})")  # answered
    # the α strip grows to show a 10 deg swing (however long a loaded machine takes to stream it)
    page.wait_for_function(f"{view}.strips[0][0].range[1] >= 10")
    f_swing, rig_swing = page.evaluate(f"[{view}.frames, {view}.rig.draws]")
    page.wait_for_timeout(1000)
    d1, f1, t1, rig1 = page.evaluate(f"[{view}.strips[0][0].draws, {view}.frames, window.gantry.live.latestT, {view}.rig.draws]")
    width = page.evaluate(f"{view}.strips[0][0].geometry().cols")
    # one shift per completed column at most: (stream seconds) x (columns per second), not one per message
    assert 0 < d1 - d0 <= (t1 - t0) * width / 30 + 3
    assert rig1 - rig_swing > 0.5 * (f1 - f_swing)  # a swinging pendulum is drawn at the frame rate
    page.evaluate("window.gantry.live.command({type: 'stop'})")


def test_the_live_view_draws_at_the_frame_rate_or_four_times_a_second_for_less_motion(page):
    ensure_session(page)
    view = "window.gantry.view"

    def rate(seconds: float = 1.0) -> float:
        """Frames a second of the page's own clock, counted from a frame drawn at the new preference (a loaded
        machine took over a second to draw the first one after the switch)."""
        f0 = page.evaluate(f"{view}.frames")
        page.wait_for_function(f"{view}.frames > {f0}")
        f1, t1 = page.evaluate(f"[{view}.frames, performance.now()]")
        page.wait_for_timeout(1000 * seconds)
        f2, t2 = page.evaluate(f"[{view}.frames, performance.now()]")
        return float((f2 - f1) / ((t2 - t1) / 1000))

    try:
        page.emulate_media(reduced_motion="no-preference")
        full = rate()
        page.emulate_media(reduced_motion="reduce")  # (the tests' contexts ask for less motion)
        less = rate()
    finally:
        page.emulate_media(reduced_motion="reduce")
    # headless Chromium draws 60 a second on a quiet machine (fewer on a loaded one); 4 for less motion (a second's
    # window may hold a fifth)
    assert full > 1.5 * less and 1 <= less <= 5, (full, less)


def test_the_bode_plots_share_one_frequency_axis_and_presets_carry_units(page):
    tab(page, "part2")
    page.wait_for_function("document.getElementById('chart-bode').layout")
    assert page.evaluate("document.getElementById('chart-bode').layout.xaxis.matches") == "x2"
    labels = page.evaluate("[...document.querySelectorAll('.preset')].map(b => b.innerText)")
    assert all(label.endswith("rad/s") for label in labels), labels
    buttons = page.locator("#chart-bode .modebar-btn").count()
    assert buttons > 0 and page.locator("#chart-bode .modebar-btn[tabindex='-1']").count() == buttons
    assert page.locator("[data-title*='Cloud'], [data-title*='cloud']").count() == 0
