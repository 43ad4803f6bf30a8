"""The whole lab in the browser: a real Chromium against a real server on this machine."""

from __future__ import annotations

import io
import math
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from .conftest import VIEW, doc_shot, ensure_session, tab

pytestmark = pytest.mark.browser


def chart_y(pg, chart_id, trace=0):
    return pg.evaluate(f"() => Array.from(document.getElementById('{chart_id}').data[{trace}].y || [])")


def gains_for(pg, part, poles):
    """Types the poles into a part's field, computes, and returns the K the page shows."""
    tab(pg, part)
    pg.fill(f"#{part}-poles", poles)
    pg.click(f"#{part}-compute")
    pg.wait_for_function(f"document.getElementById('{part}-K').innerText.startsWith('[')")
    return [float(v) for v in pg.inner_text(f"#{part}-K").strip("[]").split(",")]


def run_overlaid(pg, part, timeout_ms=60_000):
    """Until the part's run is overlaid on its prediction; else what the page said (its error, the run's step)."""
    try:
        pg.wait_for_function(f"document.getElementById('{part}-status').innerText.includes('overlaid')"
                             f" || document.getElementById('{part}-run-error').innerText !== ''", timeout=timeout_ms)
    except Exception as exc:
        raise AssertionError(f"no run overlaid in {timeout_ms / 1000:g} s: {pg.inner_text('#run-status')!r}") from exc
    assert "overlaid" in pg.inner_text(f"#{part}-status"), pg.inner_text(f"#{part}-run-error")


def test_page_loads_with_no_request_leaving_the_machine(page, base, shots):
    assert page.title().startswith("gantry-lab")
    assert "A =" in page.inner_text("#model-ab")
    hosts = {urlparse(u).hostname for u in page.requests if not u.startswith("data:")}
    assert hosts == {"127.0.0.1"}, hosts
    page.wait_for_function("window.Plotly !== undefined")  # loaded after the page is up, from this server
    assert any(u.endswith("/vendor/plotly.min.js") for u in page.requests)
    assert page.errors == []


def cells(pg, table, row):
    return pg.evaluate(f"Array.from(document.querySelector('#{table} tbody').rows[{row}].cells).map(c => c.innerText)")


def test_start_session_and_free_swing_run_fills_table1(page, shots):
    ensure_session(page)
    assert "operator" in page.inner_text("#role")
    tab(page, "part1")
    page.wait_for_function("window.gantry.notebook.id !== null")
    assert f"notebook={page.evaluate('window.gantry.notebook.id')}" in page.url
    page.fill("#alpha0", "15")
    page.fill("#swing-length", "10")
    page.click("#swing-run")  # "running…" at once; its result when the run is done (the table may hold an
    # earlier test's swing already: in a random order the page's notebook has seen one)
    page.wait_for_function("document.getElementById('swing-status').textContent.includes('ω_p =')"
                           " && document.querySelector('#table1 tbody').rows.length >= 2")
    row = cells(page, "table1", 1)
    assert row[0] == "omega_p (experimental)"
    assert float(row[1]) == pytest.approx(4.7544, rel=0.01)  # 15 deg swings a little slower than eq. (11)
    assert float(cells(page, "table1", 0)[1]) == pytest.approx(4.7543, abs=2e-4)
    doc_shot(page, "part1-model")  # the docs' picture


def test_regulator_table5_prediction_and_tap_run(page, shots):
    ensure_session(page)
    page.reload()  # a page that has computed no gains yet (the notebook, the session and the operator come back)
    page.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.notebook.data !== null")
    tab(page, "part3")
    page.click("#part3-run")  # before any gains: a readable error, nothing sent
    assert "compute the gains first" in page.inner_text("#part3-run-error")
    K = gains_for(page, "part3", "-1.8182+1.9067j, -10, -20")
    np.testing.assert_allclose(K, [40.13, -63.95, 19.30, 2.16], rtol=0.005, atol=0.05)
    page.wait_for_function("(document.getElementById('part3-chart').data || []).length === 2")
    predicted = chart_y(page, "part3-chart")
    assert len(predicted) > 1000 and max(predicted) > 5  # the tap response, in degrees, before anything runs
    page.click("#part3-run")  # the run centres the cart, regulates, waits for rest and taps at an exact sample
    # the page says what the run is doing (the stream's run messages carry its step)
    page.wait_for_function("document.getElementById('run-status').innerText.includes('· recording the response')")
    run_overlaid(page, "part3")
    assert page.evaluate("document.getElementById('part3-chart').data.length") == 4  # measured overlaid
    row = page.evaluate("Array.from(document.querySelector('#part3-table').rows)"
                        ".find(r => r.cells[0].innerText.startsWith('α settling time')).innerText")
    predicted_s, measured_s = (float(v) for v in row.split("\t")[1:3])
    assert predicted_s == pytest.approx(1.92, abs=0.05)  # the report's tau_s, 5 % of the peak (7.2 s by stepinfo's rule)
    assert "the report's" in row and "stepinfo" not in row
    assert measured_s == pytest.approx(predicted_s, rel=0.02)  # the same start state: the same response
    peak = page.evaluate("Array.from(document.querySelector('#part3-table').rows)"
                         ".find(r => r.cells[0].innerText.startsWith('peak |α|')).innerText")
    assert float(peak.split("\t")[2]) == pytest.approx(10.79, abs=0.2)
    assert page.locator("#part3-notebook tbody tr td.muted").count() == 0  # Tables 5-6 of the notebook: a row
    doc_shot(page, "part3-regulator")  # the docs' picture


def test_sine_test_run_puts_a_point_near_the_bode_curve(page, shots):
    ensure_session(page)
    tab(page, "part2")
    page.wait_for_function("document.getElementById('chart-bode').data")
    page.click(".preset[data-omega='3']")
    page.fill("#sine-amp", "3")
    page.click("#run-sine")
    page.wait_for_function("document.querySelector('#table4 tbody').rows[0].cells.length > 1", timeout=60_000)
    row = cells(page, "table4", 0)
    model, measured = float(row[2]), float(row[3])
    assert model == pytest.approx(0.0635, rel=0.01)
    assert measured == pytest.approx(model, rel=0.05)
    assert len(chart_y(page, "chart-bode", 2)) == 1  # the measured point on the Bode plot
    # one phase branch for the table and the plot: the table's model phase is the plotted curve's at omega, and
    # the measured phase (in the table and as the plotted cross) lies beside it, not 360 deg away
    w = page.evaluate("document.getElementById('chart-bode').data[1].x")
    model_phase = float(np.interp(float(row[0]), w, chart_y(page, "chart-bode", 1)))
    assert float(row[7]) == pytest.approx(model_phase, abs=1.0)
    assert chart_y(page, "chart-bode", 3) == [pytest.approx(float(row[8]), rel=1e-4, abs=0.01)]  # 5 digits shown
    assert abs(float(row[8]) - model_phase) < 30
    doc_shot(page, "part2-frequency-response")  # the docs' picture


def test_integral_table8_moves_the_cart_to_half_a_metre(page, shots):
    ensure_session(page)
    K = gains_for(page, "part4", "-2+2j, -7+3j, -10")
    np.testing.assert_allclose(K, [112.4, -28.2, 31.3, 9.0, -134.1], rtol=0.005, atol=0.05)
    page.click("#part4-run")
    run_overlaid(page, "part4")
    row = page.evaluate("Array.from(document.querySelector('#part4-table').rows)"
                        ".find(r => r.cells[0].innerText.startsWith('final x_c')).innerText")
    assert float(row.split("\t")[2]) == pytest.approx(0.5, abs=0.005)
    doc_shot(page, "part4-integral")  # the docs' picture


@pytest.mark.parametrize(("poles", "message"), [("abc, -1, -2", 'could not read "abc" as a pole'),
                                                ("1, -2, -3, -4", "right half-plane"),
                                                ("-1+2j, -3, -4", None)], ids=["text", "rhp", "conjugate added"])
def test_bad_poles_show_a_readable_error(page, poles, message):
    tab(page, "part3")
    page.fill("#part3-poles", poles)
    page.click("#part3-compute")
    if message:
        page.wait_for_function(f"document.getElementById('part3-poles-error').innerText.includes('{message}')")
        # text the page cannot read is refused before anything is sent; the server names the field otherwise
        assert page.inner_text("#part3-poles-error").startswith("could not read" if poles.startswith("abc") else "poles")
    else:
        page.wait_for_function("document.getElementById('part3-cl').innerText.includes('-1.0000+2.0000j')")
        assert page.inner_text("#part3-poles-error") == ""


def test_second_context_watches_and_cannot_command(browser, page, base, shots):
    ensure_session(page)
    sid = page.evaluate("window.gantry.live.session.id")
    other = browser.new_context(viewport=VIEW)
    obs = other.new_page()
    try:
        obs.goto(f"{base}/#session={sid}")
        obs.wait_for_function("window.gantry.live.role === 'observer' && window.gantry.live.t.length > 20")
        n = obs.evaluate("window.gantry.live.t.length")
        obs.wait_for_function(f"window.gantry.live.t.length > {n + 50}")
        assert "observer" in obs.inner_text("#role")
        assert obs.is_disabled("#stop") and obs.is_disabled("#part3-run")
        status = obs.evaluate(f"""() => fetch('/api/sessions/{sid}/commands', {{method: 'POST',
            headers: {{'content-type': 'application/json'}}, body: '{{"type": "stop"}}'}}).then(r => r.status)""")
        assert status == 401
        obs.screenshot(path=str(shots / "observer.png"))
    finally:
        other.close()


def test_recording_downloads_as_csv(page, shots):
    ensure_session(page)
    tab(page, "recordings")
    page.fill("#rec-label", "browser <i>run</i>")  # markup in a label is shown, not run
    page.fill("#rec-length", "2")
    page.click("#record")
    page.wait_for_function("document.getElementById('rec-status').innerText.includes('stopped')")
    # the list the page loads as the recording stops has its end (the server waits for its writer, however
    # loaded: before, a list loaded a moment too early said "recording…" until the next reload)
    page.wait_for_function("(document.querySelector('#rec-table tbody tr td:nth-child(3)') || {}).textContent "
                           "=== '2.0'")
    assert page.inner_text("#rec-table tbody tr td:nth-child(2)") == "browser <i>run</i>"
    with page.expect_download() as dl:
        page.click("#rec-table a:has-text('CSV')")
    text = Path(dl.value.path()).read_text()
    rows = np.loadtxt(io.StringIO(text), delimiter=",", comments="#", skiprows=2)
    assert abs(len(rows) - 2000) <= 2 and math.isclose(rows[1, 0] - rows[0, 0], 1e-3, rel_tol=1e-6)
    doc_shot(page, "recordings")  # the docs' picture
    assert page.errors == []


def test_keyboard_only_and_escape_interrupts_a_sine_run_which_is_not_measured(page):
    ensure_session(page)
    page.focus("[data-tab=part2]")
    page.keyboard.press("Enter")
    assert page.is_visible("#part2") and not page.is_visible("#part3")
    rows = "document.querySelectorAll('#table4 tbody tr').length"
    # the notebook as the server has it now: an earlier test's sine test (done) may not have reached the table yet
    page.evaluate("() => window.gantry.notebook.refresh()")
    before = page.evaluate(rows)
    page.fill("#sine-amp", "0.5")
    page.fill("#sine-omega", "3")
    page.focus("#run-sine")
    page.keyboard.press("Enter")
    page.wait_for_function("window.gantry.live.session.mode === 'sine'")
    page.wait_for_timeout(500)
    page.keyboard.press("Escape")  # STOP, from anywhere on the page
    page.wait_for_function("document.getElementById('sine-error').innerText.includes('interrupted')")
    assert "the motor was stopped" in page.inner_text("#sine-error")
    assert page.evaluate("window.gantry.live.session.mode") == "off"
    page.wait_for_timeout(500)
    assert page.evaluate("window.gantry.live.v.slice(-50).every(v => v === 0)")  # 0 V on the stream
    assert page.evaluate(rows) == before  # an interrupted test adds no |G| to Table 4
    assert page.errors == []


def test_a_reload_brings_back_the_notebook_and_the_operator(page, base, shots):
    """Mid-run, the page reloads: the twin holds for its lost operator (backend.rig.hold) and goes on when the
    page is back, the run included; everything comes back, and nothing tripped."""
    ensure_session(page)
    if page.locator("#part3-notebook tbody tr td.muted").count():  # alone: a tap run for part (iii) first
        page.evaluate("window.gantry.notebook.run({plan: 'tap_response', K: [40.13, -63.95, 19.30, 2.16]})")
        page.wait_for_function("document.querySelectorAll('#part3-notebook tbody tr td.muted').length === 0",
                               timeout=60_000)
    sid, nid = page.evaluate("[window.gantry.live.session.id, window.gantry.notebook.id]")
    tab(page, "part2")
    rows = page.evaluate("window.gantry.notebook.table('table4').rows.length")
    page.fill("#sine-amp", "0.5")
    page.fill("#sine-omega", "3")
    page.click("#run-sine")
    page.wait_for_function("window.gantry.live.session.mode === 'sine'")
    page.reload()
    page.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.notebook.data !== null")
    assert page.evaluate("[window.gantry.live.session.id, window.gantry.notebook.id]") == [sid, nid]
    # the run goes on where the twin held, and ends done: a new row in Table 4
    page.wait_for_function(f"window.gantry.notebook.table('table4').rows.length === {rows + 1}", timeout=60_000)
    events = page.evaluate("fetch(`/api/sessions/${window.gantry.live.session.id}`).then(r => r.json())"
                           ".then(s => s.events.map(e => e.kind))")
    assert "held" in events and "resumed" in events and "operator_lost" not in events, events
    assert page.evaluate("window.gantry.live.session.state") != "tripped"
    tab(page, "part3")
    assert page.locator("#part3-notebook tbody tr").count() >= 1  # Tables 5-6 are back
    assert page.locator("#part3-notebook tbody tr td.muted").count() == 0
    assert page.locator("#part3-table tbody tr").count() >= 5  # and the last tap run's figures
    page.wait_for_function("(document.getElementById('part3-chart').data || []).length === 4")  # once Plotly is in
    assert page.locator("#table1 tbody tr").count() >= 1
    notice = page.inner_text("#session-notice")  # (a loaded machine may say it skipped frames)
    assert "holds" not in notice and "Reset" not in notice, notice
    page.screenshot(path=str(shots / "reloaded.png"), full_page=True)
    assert page.errors == []


# what calms a pendulum that an earlier test (in a random order) left swinging: the rig check's first check is that
# it hangs still, and the twin's own damping takes minutes (run 5 of stop 34: FAILED, a swing left by a tap)
CALM = """async () => {
  const live = window.gantry.live, wait = (ms) => new Promise((r) => setTimeout(r, ms));
  // the centre plan: the run's own move waits for a swing the rig will not move the cart under, and for rest
  await window.gantry.notebook.run({plan: 'centre'});  // rejects unless the run is done
  await live.command({type: 'regulate', K: [40.13189, -63.95054, 19.30092, 2.16577]});
  const still = () => { const a = live.alpha.slice(-1000); return a.length === 1000 &&
    Math.max(...a) - Math.min(...a) < 0.005; };  // rad: under the rest check's 0.4 deg (0.007 rad)
  for (let i = 0; i < 300 && !still(); i++) await wait(100);
  await live.command({type: 'stop'});
  return still();
}"""


def test_the_rig_check_runs_on_the_twin_and_shows_each_check(page, shots):
    ensure_session(page)
    assert page.evaluate(CALM), "the regulator did not calm the pendulum within 30 s"
    tab(page, "commission")
    page.wait_for_function("document.getElementById('rc-status').innerText.includes('digital twin')")
    page.fill("#rc-volts", "2")  # over the 1.5 V a pulse may have: refused next to the field, nothing sent
    page.click("#rc-run")
    assert "between 0.3 and 1.5" in page.inner_text("#rc-volts-error")
    page.fill("#rc-volts", "1")
    page.click("#rc-run")
    page.wait_for_function("document.querySelectorAll('#rc-table tbody tr').length === 7", timeout=90_000)
    results = page.evaluate("Array.from(document.querySelectorAll('#rc-table tbody tr')).map(r => r.cells[1].innerText)")
    # the twin has no board watchdog, and its physics waits for its loop: the loop's timing is shown, not judged
    assert results == ["passed"] * 5 + ["n/a", "n/a"], page.inner_text("#rc-table")
    assert "positive volts move the cart towards +x" in page.inner_text("#rc-table")
    doc_shot(page, "rig-check")  # the docs' picture


def test_calibration_fits_the_notebooks_runs_and_shows_the_error_before_and_after(page, shots):
    ensure_session(page)
    if not page.evaluate("window.gantry.notebook.data.runs.some(r => r.state === 'done' && r.plan === 'free_swing')"):
        page.evaluate("window.gantry.notebook.run({plan: 'free_swing', alpha0_deg: 10, duration_s: 10})")
        page.wait_for_function("window.gantry.notebook.data.runs.some(r => r.state === 'done' && r.plan === 'free_swing')",
                               timeout=60_000)
    tab(page, "commission")
    page.wait_for_selector("#cal-runs input[type=checkbox]")
    page.click("#cal-fit")
    page.wait_for_function("document.querySelectorAll('#cal-table tbody tr').length === 3", timeout=60_000)
    rows = page.evaluate("Array.from(document.querySelectorAll('#cal-table tbody tr')).map(r => "
                         "Array.from(r.cells).map(c => c.innerText))")
    assert [r[0] for r in rows] == ["B_eq", "B_p", "gain"]
    for name, model, fitted, _ in rows:  # the twin is the model: the fit finds the model's own values
        assert float(fitted) == pytest.approx(float(model), rel=0.05), name
    assert page.locator("#cal-runs-table tbody tr").count() >= 1
    assert page.is_hidden("#cal-accept")  # nothing to accept on the twin
    doc_shot(page, "calibration")  # the docs' picture


def test_the_crane_tab_previews_a_zv_shaper_on_the_twin_and_runs_the_move(page, shots):
    """Crane anti-sway from the page: the preview's numbers are gantry_core's own (computed here apart), and a
    ZV move on the session leaves under a tenth of a step's sway, beside the twin's prediction."""
    from gantry_core import LinearModel
    from gantry_core.shaping import zv
    from gantry_core.twin.moves import crane_mode, simulate_move

    ensure_session(page)
    tab(page, "crane")
    page.fill("#cr-distance", "0.7")  # past the travel window: refused next to the field, nothing sent
    page.click("#cr-preview")
    assert "between 0.05 and 0.55" in page.inner_text("#cr-distance-error")
    page.fill("#cr-distance", "0.5")
    page.click("#cr-preview")
    page.wait_for_function("document.querySelectorAll('#cr-preview-table tbody tr').length === 2")
    rows = page.evaluate("Array.from(document.querySelectorAll('#cr-preview-table tbody tr')).map(r => "
                         "Array.from(r.cells).map(c => c.innerText))")
    s = zv(*crane_mode(LinearModel.from_params()))
    shaped, step = simulate_move(0.5, s), simulate_move(0.5)
    assert rows[0][:2] == ["ZV", f"0.000, {s.times_s[1]:.3f}"] and rows[1][:2] == ["a step", "0"]
    assert float(rows[0][2]) == pytest.approx(math.degrees(shaped.residual_sway_rad), abs=0.006)
    assert float(rows[1][2]) == pytest.approx(math.degrees(step.residual_sway_rad), abs=0.006)
    assert float(rows[0][3]) == pytest.approx(shaped.move_time_s, abs=0.006)
    page.wait_for_function("document.getElementById('cr-chart').data && document.getElementById('cr-chart').data.length === 3")
    page.wait_for_function("document.getElementById('cr-robust').data && document.getElementById('cr-robust').data.length === 3")
    zv_curve = page.evaluate("document.getElementById('cr-robust').data[0]")
    assert zv_curve["name"] == "ZV" and zv_curve["x"] == [-30, -20, -10, 0, 10, 20, 30]
    assert zv_curve["y"][3] == pytest.approx(100 * shaped.residual_sway_rad / step.residual_sway_rad, abs=1e-6)
    page.click("#cr-run")
    page.wait_for_function("document.querySelectorAll('#cr-runs tbody tr td').length >= 6", timeout=90_000)
    run = page.evaluate("Array.from(document.querySelectorAll('#cr-runs tbody tr')).map(r => "
                        "Array.from(r.cells).map(c => c.innerText))")[-1]
    assert run[1] == "ZV, 0.50 m", run
    measured, predicted = float(run[2]), float(run[3])
    assert measured <= math.degrees(step.residual_sway_rad) / 10
    assert measured == pytest.approx(predicted, abs=0.1), run  # a perfect twin, both as its encoders read (0.088 deg)
    assert "of sway left (the twin predicted" in page.inner_text("#cr-status")
    page.click("#cr-tune")  # shaper kinds by cart loop: the fastest move within 1 deg of sway, ready to run
    page.wait_for_function("document.getElementById('cr-status').textContent.startsWith('auto-tuned')", timeout=60_000)
    assert page.input_value("#cr-kind") == "zv" and "of sway" in page.inner_text("#cr-status")
    doc_shot(page, "crane")  # the docs' picture


def test_the_inverted_pendulum_tab_designs_balances_and_runs_the_tap_test(page, shots):
    """The inverted pendulum from the page, in a twin session of its own (kind ip02_sip): the lab's text from
    GET /api/labs, the courseware's LQR (gantry_core's own, computed here apart), a balance that holds, and the
    balance test's row in Table S beside the twin's prediction."""
    from gantry_core.sip import balance_gains

    tab(page, "inverted")
    page.wait_for_function("document.getElementById('inv-title').textContent.startsWith('Balance: the inverted')")
    assert "Quanser's single inverted pendulum" in page.inner_text("#inv-text")
    page.fill("#inv-start", "25")
    page.click("#inv-open")
    page.wait_for_function("window.gantry.inverted.live.session && window.gantry.inverted.live.t.length > 50")
    page.wait_for_function("document.getElementById('inv-gains').textContent.startsWith('K = [')")
    K = [float(k) for k in balance_gains()]
    assert page.evaluate("window.gantry.inverted.K") == pytest.approx(K, rel=1e-9)
    assert f"{K[1]:.2f}" in page.inner_text("#inv-gains")
    page.click("#inv-balance")  # 25 deg from upright: refused, next to the buttons, before a volt
    page.wait_for_function("document.getElementById('inv-error').textContent.includes('deg from upright')")
    assert "+25.0 deg from upright" in page.inner_text("#inv-error")
    page.fill("#inv-start", "5")
    page.click("#inv-raise")
    page.wait_for_function("window.gantry.inverted.live.session.held_up === true && "
                           "Math.abs(window.gantry.inverted.live.session.alpha_up_deg - 5) < 0.2")
    page.click("#inv-balance")
    page.wait_for_function("window.gantry.inverted.live.session.mode === 'balance'")
    assert page.inner_text("#inv-error") == ""
    page.wait_for_function("document.getElementById('inv-chart').data && document.getElementById('inv-chart').data.length === 2")
    page.click("#inv-run")
    page.wait_for_function("document.getElementById('inv-status').textContent.startsWith('recovered')", timeout=90_000)
    rows = page.evaluate("Array.from(document.querySelectorAll('#inv-table tbody tr')).map(r => "
                         "Array.from(r.cells).map(c => c.innerText))")
    tap, peak_p, peak_m = float(rows[-1][0]), float(rows[-1][2]), float(rows[-1][3])  # Table S's columns
    assert tap == pytest.approx(math.pi / 2, abs=0.1) and peak_m == pytest.approx(peak_p, abs=0.3), rows[-1]
    assert 8.0 < peak_m < 14.0  # the twin's 10.9 deg (tests/core/test_sip.py)
    page.click("#inv-tune")  # the map of Q and R: its best fills the inputs and designs K with them
    page.wait_for_function("document.getElementById('inv-status').textContent.startsWith('auto-tuned')", timeout=60_000)
    q_alpha, r = float(page.input_value("#inv-q").split(",")[1]), float(page.input_value("#inv-r"))
    assert page.evaluate("window.gantry.inverted.K") == pytest.approx(
        [float(k) for k in balance_gains(Q=(35.0, q_alpha, 0.1, 0.1), R=r)], rel=1e-6)
    doc_shot(page, "inverted")  # the docs' picture
    page.click("#inv-close")
    page.wait_for_function("document.getElementById('inv-open').hidden === false")


def test_each_parts_heading_and_text_on_the_page_are_the_labs_own(page):
    """The labs as data (GET /api/labs) give every part on the page its heading and its text, as they give the
    report its parts: the course's four, the crane's and the inverted pendulum's."""
    labs = page.evaluate("fetch('/api/labs').then(r => r.json())")
    page.wait_for_function("window.gantry.labs !== undefined")
    sections = {"i": "part1", "ii": "part2", "iii": "part3", "iv": "part4", "crane": "crane", "balance": "inverted"}
    seen = []
    for lab in labs:
        for part in lab["parts"]:
            sid = sections[part["key"]]
            shown = page.evaluate(f"[document.querySelector('#{sid} h2').textContent, "
                                  f"document.querySelector('#{sid} p.lab-text').textContent]")
            assert shown == [part["title"], part["text"]], (sid, shown)
            seen.append(part["key"])
    assert seen == ["i", "ii", "iii", "iv", "crane", "balance"]
