"""A student's recordings, listed by notebook whichever session made them: a run of an earlier session (closed
since) beside this session's own (a page that only watches another's session: tests/frontend/test_period.py)."""

from __future__ import annotations

import httpx

from ..backend.test_runs import Op, auth
from ..conftest import INSTRUCTOR, browser_page, running_server
from .conftest import VIEW, tab

SWING = {"plan": "free_swing", "alpha0_deg": 8, "duration_s": 10, "unattended": True}


def test_the_recordings_tab_lists_the_notebooks_recordings_from_every_session_that_made_them(browser, tmp_path):
    with running_server(tmp_path, twin_speed=16.0) as base, httpx.Client(base_url=base, timeout=60) as c:
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        with browser_page(browser, viewport=VIEW) as (pg, errors):
            pg.goto(base + "/")
            pg.wait_for_function("window.gantry && window.gantry.notebook.id !== null")
            token = pg.evaluate("""async (code) => {  // joined on this computer: the page's cookie and its token
                const r = await fetch('/api/auth/join', {method: 'POST', headers: {'Content-Type': 'application/json'},
                                                         body: JSON.stringify({code, name: 'Ada'})});
                const t = (await r.json()).token; localStorage.setItem('gantry-person', t); return t; }""", code)
            with httpx.Client(base_url=base, timeout=60, headers=auth(token)) as a:
                nid = a.post("/api/notebooks", json={"title": "group 7"}).json()["id"]
                first = Op(a, base, unattended=True)  # Monday's session, in her notebook, closed since
                first.token = token
                r1 = first.finish(first.run(SWING | {"notebook_id": nid}).json()["id"])
                assert r1["state"] == "done" and r1["recording_id"], r1
                first.close()
                pg.goto(base + f"/#notebook={nid}")
                pg.reload()
                pg.wait_for_function(f"window.gantry.notebook.id === '{nid}'")
                pg.uncheck("#imperfect")
                pg.click("#start-sim")  # today's session, on the page
                pg.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.t.length > 20")
                sid = pg.evaluate("window.gantry.live.session.id")
                assert sid != first.id
                go = a.post(f"/api/sessions/{sid}/runs", json=SWING | {"notebook_id": nid})
                assert go.status_code == 202, go.text
                r2 = first.finish(go.json()["id"])
                assert r2["state"] == "done" and r2["recording_id"], r2
                pg.evaluate("window.gantry.notebook.refresh()")
                tab(pg, "recordings")
                rows = "#rec-table tbody tr"
                pg.wait_for_function(f"document.querySelectorAll('{rows}').length === 2")
                got = {pg.get_attribute(f"{rows}:nth-child({i})", "data-recording"):
                       pg.inner_text(f"{rows}:nth-child({i})") for i in (1, 2)}
                assert set(got) == {str(r1["recording_id"]), str(r2["recording_id"])}, got
                assert "this session" in got[str(r2["recording_id"])]  # the newest first
                assert first.id in got[str(r1["recording_id"])] and "run: free_swing" in got[str(r1["recording_id"])]
                assert next(iter(got)) == str(r2["recording_id"])
                assert errors == []
