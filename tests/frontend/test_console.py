"""The instructor's console on a board's server: every rig, its holder and queue, a live thumbnail, STOP, end."""

from __future__ import annotations

import time
from pathlib import Path

import httpx

from ..backend.conftest import fake_quanser  # noqa: F401 (the board double, a fixture)
from ..backend.streams import Stream
from ..conftest import INSTRUCTOR, INSTRUCTOR_KEY, running_server
from .conftest import VIEW
from .test_layout import axe_violations


def test_the_instructor_sees_every_rig_and_stops_and_ends_a_students_session(browser, fake_quanser, tmp_path):  # noqa: F811
    # the operator's liveness at 3 s, not 0.5: this test's operator beats from a thread of the process that also
    # runs the server and drives Chromium through axe, whose stalls are not a frozen operator (CI saw the board
    # trip there once); the 0.5 s promise is the realtime tier's (test_safety, on real processes)
    with running_server(tmp_path, backend="quanser", slot_s=600.0, liveness_timeout_s=3.0) as base, \
            httpx.Client(base_url=base, timeout=60) as c:
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        ada, bob = ({"Authorization": "Bearer " + c.post("/api/auth/join", json={"code": code, "name": n}).json()["token"]}
                    for n in ("Ada", "Bob"))
        context = browser.new_context(viewport=VIEW)
        pg = context.new_page()
        errors: list[str] = []
        op = None
        pg.on("pageerror", lambda e: errors.append(str(e)))
        try:
            pg.goto(base + "/instructor")
            pg.fill("#key", "not-the-key-at-all")
            pg.click("#signin button[type=submit]")
            pg.wait_for_function("document.getElementById('signin-error').textContent.length > 0")
            said = pg.inner_text("#signin-error")  # an instructor's message, not a student's "join the class"
            assert "not the instructor's key" in said and "join" not in said, said
            pg.fill("#key", INSTRUCTOR_KEY)
            pg.click("#signin button[type=submit]")
            pg.wait_for_selector("#console:not([hidden])")
            # the board's session after the page has loaded: Chromium's start beside a board loop saturates both
            # vCPUs, and this VM's host then stalls it past the board's watchdog (benchmarks/README)
            s = c.post("/api/sessions", json={"backend": "quanser"}, headers=ada).json()
            op = Stream(base, s["id"], s["operator_token"])
            bob_t = c.post("/api/rigs/board/queue", headers=bob).json()
            sine = c.post(f"/api/sessions/{s['id']}/commands", json={"type": "sine", "amplitude_v": 1.0,
                                                                     "omega_rad_s": 5},
                          headers={"Authorization": f"Bearer {s['operator_token']}"})
            assert sine.status_code == 200, sine.text
            row = "#rigs tr[data-rig=board]"
            pg.wait_for_function(f"document.querySelector('{row}') && document.querySelector('{row}').innerText.includes('Ada')")
            assert "in_use" in pg.inner_text(row + " .rig-state"), op.of("event")  # a trip says which
            # waited for, not read once: a refresh that asked while Ada's own ticket still waited for the board to
            # open (take_now queues, then opens) showed "1. Ada" (seen once on this VM)
            pg.wait_for_function("document.getElementById('queue').textContent === 'waiting for board: 1. Bob'")
            pg.wait_for_function(f"document.querySelector('{row} canvas').getAttribute('aria-label').includes('α')")
            mine = f"#sessions tr[data-session='{s['id']}']"  # the room: each session by its student's name
            pg.wait_for_function(f"(document.querySelector(\"{mine}\") || {{innerText: ''}}).innerText.includes('Ada')")
            assert "board" in pg.inner_text(mine) and "under a minute" in pg.inner_text(mine)
            assert axe_violations(pg) == []
            pg.click(f"{mine} button[data-stop-session]")  # this session's own STOP
            deadline = time.monotonic() + 10
            while c.get(f"/api/sessions/{s['id']}").json()["mode"] != "off":
                assert time.monotonic() < deadline, "the instructor's STOP of one session did not turn the motor off"
                time.sleep(0.1)
            op.wait(lambda st: any(m.get("detail", "").startswith("the instructor stopped") for m in st.of("notice")),
                    10, "the student told who stopped the session")
            pg.click(f"{row} button[data-stop]")  # STOP for the whole rig: one button, Ada's session kept
            op.wait(lambda st: any("every session on this rig" in m.get("detail", "") for m in st.of("notice")),
                    10, "the student told the instructor stopped the rig")
            assert c.get(f"/api/sessions/{s['id']}").json()["mode"] == "off"
            pg.click(f"#sessions tr[data-session='{s['id']}'] button[data-end]")  # end it: Bob is called
            deadline = time.monotonic() + 40
            while c.get(f"/api/tickets/{bob_t['ticket']}", headers=bob).json()["state"] != "granted":
                assert time.monotonic() < deadline, "Bob was not called after the instructor ended Ada's session"
                time.sleep(0.2)
            pg.wait_for_function(f"document.querySelector('{row}').innerText.includes('Bob')")
            assert any("the instructor ended this session" in m.get("detail", "") for m in op.of("notice"))
            assert c.get(f"/api/tickets/{s['ticket']['ticket']}", headers=ada).json()["reason"] == \
                "the instructor ended your turn"
            pg.click("#new-class")
            pg.wait_for_function("document.querySelectorAll('#classes li').length === 2")
            assert errors == []
        finally:
            if op is not None:
                op.close()
            context.close()


def test_a_students_notebooks_are_one_click_away_from_their_session_in_the_room_read_only(browser, tmp_path):
    from ..backend.test_runs import Op, auth

    with running_server(tmp_path, twin_speed=16.0) as base, httpx.Client(base_url=base, timeout=60) as c:
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        ada, bob = (c.post("/api/auth/join", json={"code": code, "name": n}).json()["token"] for n in ("Ada", "Bob"))
        c.cookies.clear()  # each student by their Bearer, not the last one's cookie
        with httpx.Client(base_url=base, timeout=60, headers=auth(ada)) as a:
            nid = a.post("/api/notebooks", json={"title": "group 7, Tuesday"}).json()["id"]
            op = Op(a, base, unattended=True)  # Ada's own session, open while the instructor looks
            op.token = ada
            run = op.finish(op.run({"plan": "free_swing", "alpha0_deg": 8, "duration_s": 10, "notebook_id": nid})
                            .json()["id"])
            assert run["state"] == "done", run["reason"]
            other = c.post("/api/notebooks", json={"title": "Bob's own"}, headers=auth(bob))
            assert other.status_code == 201, other.text
            context = browser.new_context(viewport=VIEW, accept_downloads=True)
            pg = context.new_page()
            errors: list[str] = []
            pg.on("pageerror", lambda e: errors.append(str(e)))
            try:
                pg.goto(base + "/instructor")
                pg.fill("#key", INSTRUCTOR_KEY)
                pg.click("#signin button[type=submit]")
                mine = f"#sessions tr[data-session='{op.id}']"
                pg.wait_for_selector(f"{mine} button[data-notebooks]")
                assert "Ada" in pg.inner_text(mine)
                pg.click(f"{mine} button[data-notebooks]")  # one click: her notebooks, each with its runs
                pg.wait_for_function("document.getElementById('notebooks-list').textContent.includes('group 7')")
                shown = pg.inner_text("#notebooks")
                assert "Ada's notebooks (read-only)" in shown and "free swing: done" in shown, shown
                assert f"session {op.id}" in shown and "1 run(s)" in shown, shown
                assert "Bob's own" not in shown  # only hers
                assert pg.locator("#notebooks input, #notebooks textarea, #notebooks [contenteditable]").count() == 0
                with pg.expect_download() as got:  # the report as she would hand it in, fetched with the key
                    pg.click(f"#notebooks [data-report='{nid}']")
                html = Path(got.value.path()).read_text()
                assert "group 7, Tuesday" in html and "<html" in html.lower()
                assert axe_violations(pg) == []
                assert errors == []
            finally:
                context.close()
                op.close()
