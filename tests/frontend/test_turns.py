"""The page on a board's server: a student joins the class, asks for the board, waits, and gets the turn."""

from __future__ import annotations

import httpx

from ..backend.conftest import fake_quanser  # noqa: F401 (the board double, a fixture)
from ..conftest import INSTRUCTOR, running_server
from .conftest import VIEW


def test_a_student_joins_queues_behind_another_and_gets_the_board_when_it_is_handed_over(browser, fake_quanser,  # noqa: F811
                                                                                        tmp_path):
    with running_server(tmp_path, backend="quanser", slot_s=120.0) as base, \
            httpx.Client(base_url=base, timeout=60) as c:
        code = c.post("/api/classes", headers=INSTRUCTOR).json()["code"]
        ada = {"Authorization": "Bearer " + c.post("/api/auth/join", json={"code": code, "name": "Ada"}).json()["token"]}
        context = browser.new_context(viewport=VIEW)
        pg = context.new_page()
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(base + "/")
        pg.wait_for_selector("#join:not([hidden])")
        pg.fill("#class-code", "WRONG123")
        pg.fill("#your-name", "Bob")
        pg.click("#join button[type=submit]")
        pg.wait_for_function("document.getElementById('join-error').textContent.includes('check it with your instructor')")
        pg.fill("#class-code", code)
        pg.click("#join button[type=submit]")
        pg.wait_for_selector("#join", state="hidden")
        # Ada's session once the page has loaded (Chromium's start beside a board loop: see test_console.py)
        held = c.post("/api/sessions", json={"backend": "quanser"}, headers=ada)
        assert held.status_code == 201, held.text
        pg.click("#start-hw")  # Ada holds the board: Bob is queued
        pg.wait_for_function("document.getElementById('turn-info').textContent.includes('place 1')")
        assert pg.is_visible("#leave-turn") and pg.inner_text("#leave-turn") == "Leave the queue"
        # while he waits, Bob's page shows the rig he waits for, live, as an observer
        pg.wait_for_function(f"window.gantry.live.session && window.gantry.live.session.id === '{held.json()['id']}'")
        assert pg.evaluate("window.gantry.live.role") == "observer" and "watching the rig" in pg.inner_text("#turn-info")
        assert c.delete(f"/api/sessions/{held.json()['id']}", headers=ada).status_code == 200  # Ada is done
        pg.wait_for_function("document.getElementById('turn-info').textContent.includes('your turn')")
        pg.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.session.backend === 'quanser'")
        assert pg.evaluate("window.gantry.turn.pushed") is True  # the turn came over the ticket's stream
        board = next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")
        assert board["holder"]["name"] == "Bob" and board["state"] == "in_use"
        pg.click("#leave-turn")  # End my turn
        pg.wait_for_function("document.getElementById('turn-info').textContent.includes('the student ended the turn')")
        assert next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")["state"] == "free"
        # a session Bob opened elsewhere (another tab, a script) is listed on his page, with End
        bob = {"Authorization": "Bearer " + pg.evaluate("localStorage.getItem('gantry-person')")}
        twin = c.post("/api/sessions", json={"backend": "sim"}, headers=bob).json()
        mine = f"#my-sessions [data-session='{twin['id']}'] button[data-end]"
        pg.wait_for_selector(mine)
        pg.click(mine)
        pg.wait_for_function(f"!document.querySelector(\"{mine}\")")
        assert c.get(f"/api/sessions/{twin['id']}").json()["state"] == "closed"
        assert errors == []
        context.close()
