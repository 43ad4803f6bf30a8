"""The page, the instructor's console and /docs work in Chromium under the server's Content-Security-Policy
(issue #31): nothing they need is blocked, and the browser reports no violation."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.browser
TWIN_SPEED = 1.0  # nothing here runs on the twin: its session idles at the wall's pace (conftest.base)


@pytest.mark.parametrize(("path", "ready"), [
    ("/", "() => window.gantry && window.gantry.state.model !== null"),
    ("/instructor", "() => document.querySelector('#key') !== null && document.querySelector('#rigs') !== null"),
    ("/docs", "() => document.querySelectorAll('.opblock').length > 20"),
    ("/redoc", "() => document.querySelectorAll('[data-section-id]').length > 20"),
], ids=["page", "console", "docs", "redoc"])
def test_no_content_security_policy_violation(browser, base, path, ready):
    context = browser.new_context(bypass_csp=False)  # the policy as a user's browser keeps it
    pg = context.new_page()
    blocked: list[str] = []
    # redoc's own logo comes from its CDN (blocked: img-src 'self'); the lab PC has no internet anyway
    pg.on("console", lambda m: blocked.append(m.text) if "Content Security Policy" in m.text
          and "cdn.redoc.ly" not in m.text else None)
    pg.on("pageerror", lambda e: blocked.append(str(e)))
    response = pg.goto(base + path)
    assert response is not None and "frame-ancestors 'none'" in response.headers["content-security-policy"]
    pg.wait_for_function(ready, timeout=60_000)
    if path == "/":
        pg.click("[data-tab=part2]")  # Plotly (its bundle from this server) draws the Bode plot
        pg.wait_for_function("() => document.getElementById('chart-bode').data && "
                             "document.querySelector('#chart-bode .main-svg') !== null", timeout=60_000)
        pg.click("#start-sim")  # the stream (a websocket to this server) and the live strips under the policy
        pg.wait_for_function("() => window.gantry.live.role === 'operator' && window.gantry.live.t.length > 50",
                             timeout=60_000)
        pg.click("#stop")
    context.close()
    assert blocked == [], blocked
