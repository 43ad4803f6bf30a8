"""A class period in one browser, on the board double (``--backend quanser-emulated``) in lockstep: an instructor
and three students, each in a Chromium context of their own. The first takes the board, the others queue and watch
it; End my turn hands it over; a closed tab passes it on after the grace; a reload within the grace keeps it; a
booking takes it; the instructor stops one session from the room; at the end the board is free, never flagged."""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
import pytest

from backend.clock import JumpClock

from ..backend.conftest import commissioned
from ..backend.lab_procs import until as lab_until
from ..backend.test_lab_access import asks_again, ticket, until
from ..conftest import INSTRUCTOR, INSTRUCTOR_KEY, WAIT_MS, running_server
from .conftest import VIEW

GRACE_S = 60.0  # a class's: the lab's clock jumps past it where the test wants it over (a reload takes 2-4 s)
MARGIN_S = 10.0  # a jump stops this short of the grace's end ('not yet'), then goes this and a second past it
SLOT_S = 1200.0  # the default, longer than any turn here lasts and its jumps: only what the test does ends a turn
BOARD = "q2_usb:0 (emulated)"
SERIOUS = ("end_stop", "watchdog", "plant_error", "stall", "rig_lost")


def board(c: httpx.Client) -> dict[str, Any]:
    return next(r for r in c.get("/api/rigs").json() if r["kind"] == "quanser")


def text(pg: Any, sel: str, part: str, timeout_ms: float = WAIT_MS) -> None:
    pg.wait_for_function("([s, p]) => (document.querySelector(s) || {textContent: ''}).textContent.includes(p)",
                         arg=[sel, part], timeout=timeout_ms)


@pytest.fixture
def period(tmp_path, monkeypatch):
    commissioned(tmp_path, BOARD)  # the emulated board passed commissioning: the hand-over centres the cart
    # the board's clock in lockstep: no stall of this VM can expire its watchdog, so a trip or a flag is the
    # queue's own; the lab's clock is one the test jumps past a grace instead of waiting for it
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_LOCKSTEP", "1")
    monkeypatch.setenv("GANTRY_HIL_DOUBLE_SPEED", "8")
    clock = JumpClock()
    with running_server(tmp_path, clock, backend="quanser", quanser_sdk="emulated", slot_s=SLOT_S,
                        turn_timeout_s=30.0, turn_grace_s=GRACE_S) as base, httpx.Client(base_url=base, timeout=60) as c:
        yield c, base, c.post("/api/classes", headers=INSTRUCTOR).json()["code"], clock


def test_a_class_period_queue_hand_over_closed_tab_reload_booking_and_the_instructors_stop(browser, period):
    c, base, code, clock = period
    errors: list[str] = []
    contexts: list[Any] = []

    def page(path: str = "/") -> Any:
        ctx = browser.new_context(viewport=VIEW)
        contexts.append(ctx)
        pg = ctx.new_page()
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(base + path)
        return pg

    def joined(name: str) -> tuple[Any, dict[str, str]]:
        """A student's page, joined by the form (the page's cookie and its token), and their Bearer for the API."""
        pg = page()
        pg.wait_for_function("window.gantry && window.gantry.turn && window.gantry.state.model !== null")
        pg.wait_for_selector("#join:not([hidden])")
        pg.fill("#class-code", code)
        pg.fill("#your-name", name)
        pg.click("#join button[type=submit]")
        pg.wait_for_selector("#join", state="hidden")
        pg.wait_for_selector("#start-hw:not([hidden])")
        return pg, {"Authorization": "Bearer " + pg.evaluate("localStorage.getItem('gantry-person')")}

    def ready(pg: Any) -> None:
        pg.wait_for_function("window.gantry && window.gantry.turn && window.gantry.state.model !== null")
        pg.wait_for_selector("#start-hw:not([hidden])")

    def operating(pg: Any, sid: str | None = None) -> str:
        pg.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.session "
                             "&& window.gantry.live.session.backend === 'quanser' "
                             "&& window.gantry.live.session.state !== 'closed'")
        got = pg.evaluate("window.gantry.live.session.id")
        assert sid is None or got == sid
        return str(got)

    try:
        room = page("/instructor")
        room.fill("#key", INSTRUCTOR_KEY)
        room.click("#signin button[type=submit]")
        room.wait_for_selector("#console:not([hidden])")
        who: dict[str, dict[str, str]] = {}
        (ada, who["Ada"]), (bob, who["Bob"]), (cy, who["Cy"]) = (joined(n) for n in ("Ada", "Bob", "Cy"))

        # Ada takes the free board at once: her turn has a ticket, End my turn and the time left
        ada.click("#start-hw")
        a_sid = operating(ada)
        text(ada, "#turn-info", "your turn")
        assert ada.inner_text("#leave-turn") == "End my turn"
        a_ticket = ada.evaluate("window.gantry.turn.ticket.ticket")
        assert ticket(c, a_ticket, who["Ada"])["state"] == "granted"
        # Bob and Cy queue, each shown their place, and watch the rig as observers
        bob.click("#start-hw")
        text(bob, "#turn-info", "place 1")
        cy.click("#start-hw")
        text(cy, "#turn-info", "place 2")
        for pg in (bob, cy):
            pg.wait_for_function(f"window.gantry.live.session && window.gantry.live.session.id === '{a_sid}' "
                                 "&& window.gantry.live.t.length > 20")
            assert pg.evaluate("window.gantry.live.role") == "observer" and "watching the rig" in pg.inner_text("#turn-info")
            assert pg.inner_text("#leave-turn") == "Leave the queue"
        b_ticket, c_ticket = (pg.evaluate("window.gantry.turn.ticket.ticket") for pg in (bob, cy))
        row = "#rigs tr[data-rig=board]"
        text(room, row, "Ada")
        text(room, "#queue", "2. Cy")  # the room refreshes every 2 s: the queue once it has both
        assert "waiting for board: 1. Bob, 2. Cy" in room.inner_text("#queue")

        # End my turn: the hand-over, and Bob's page is called over his ticket's stream
        ada.click("#leave-turn")
        text(ada, "#turn-info", "the student ended the turn")
        b_sid = operating(bob)
        assert b_sid != a_sid
        text(bob, "#turn-info", "your turn")
        assert bob.evaluate("window.gantry.turn.pushed") is True
        text(cy, "#turn-info", "place 1")
        text(room, row, "Bob")

        # Bob closes his tab: after the grace (not before), the turn passes to Cy
        contexts.remove(bob.context)
        bob.context.close()
        lab_until(lambda: not c.get(f"/api/sessions/{b_sid}").json()["operator_connected"], 20)
        gone = time.monotonic()  # he was gone before this: his grace ends no later than GRACE_S from now
        asks_again(c, "board", who["Cy"], c_ticket)  # the queue's looks find him gone
        # MARGIN_S short of the grace's end (a loaded machine takes seconds between the jump and the look)
        clock.jump(GRACE_S - MARGIN_S - (time.monotonic() - gone))
        asks_again(c, "board", who["Cy"], c_ticket)  # gone for all but the margin of the grace: still his turn
        assert ticket(c, b_ticket, who["Bob"])["state"] == "granted" and board(c)["holder"]["name"] == "Bob"
        clock.jump(MARGIN_S + 1.0)
        c_sid = operating(cy)
        assert c_sid not in (a_sid, b_sid)
        over = ticket(c, b_ticket, who["Bob"])
        assert over["state"] == "expired" and f"gone for {GRACE_S:g} s" in over["reason"], over
        assert c.get(f"/api/sessions/{b_sid}").json()["state"] == "closed"
        text(cy, "#turn-info", "your turn")

        # Cy reloads her page within the grace: the page finds her turn again, and it outlasts a whole grace
        cy.reload()
        ready(cy)
        operating(cy, c_sid)
        text(cy, "#turn-info", "your turn")
        assert cy.evaluate("window.gantry.turn.ticket.ticket") == c_ticket

        # meanwhile Ada asks again (the queue: place 1, watching Cy's session) and books the board from now
        ada.click("#start-hw")
        text(ada, "#turn-info", "place 1")
        ada.wait_for_function(f"window.gantry.live.session && window.gantry.live.session.id === '{c_sid}'")
        clock.jump(GRACE_S + 1.0)  # past a grace since the reload's close: still Cy's, her page there again
        asks_again(c, "board", who["Ada"], ada.evaluate("window.gantry.turn.ticket.ticket"))
        assert ticket(c, c_ticket, who["Cy"])["state"] == "granted"
        assert board(c)["holder"]["name"] == "Cy"
        now = datetime.fromtimestamp(clock.wall(), UTC)
        booked = c.post("/api/bookings", json={"rig_id": "board", "start": now.isoformat(),
                                               "end": (now + timedelta(minutes=10)).isoformat()}, headers=who["Ada"])
        assert booked.status_code == 201, booked.text
        text(cy, "#turn-info", "the rig is booked from now by Ada")
        a2_sid = operating(ada)
        assert a2_sid not in (a_sid, b_sid, c_sid)
        text(ada, "#turn-info", "your turn")
        left = ticket(c, ada.evaluate("window.gantry.turn.ticket.ticket"), who["Ada"])["slot_left_s"]
        assert 540.0 <= left <= 600.0, left  # to the booking's end, not a slot's

        # the instructor stops Ada's session from the room: her page says who stopped it
        mine = f"#sessions tr[data-session='{a2_sid}']"
        text(room, mine, "Ada")
        room.click(f"{mine} button[data-stop-session]")
        text(ada, "#session-notice", "the instructor stopped")
        assert c.get(f"/api/sessions/{a2_sid}").json()["mode"] == "off"

        # Ada ends her turn: the board is free, and no session of the period tripped it or flagged it
        ada.click("#leave-turn")
        text(ada, "#turn-info", "the student ended the turn")
        text(room, row + " .rig-state", "free")
        rig = board(c)
        assert (rig["state"], rig["flag"], rig["holder"], rig["queue_length"]) == ("free", None, None, 0), rig
        for sid in (a_sid, b_sid, c_sid, a2_sid):
            s = c.get(f"/api/sessions/{sid}").json()
            assert s["state"] == "closed", (sid, s["state"])
            assert [e for e in s["events"] if e["kind"] in SERIOUS or e["kind"] == "tripped"] == [], (sid, s["events"])
        assert until(c, c_ticket, who["Cy"], "done", 1)["state"] == "done"
        assert errors == []
    finally:
        for ctx in contexts:
            ctx.close()
