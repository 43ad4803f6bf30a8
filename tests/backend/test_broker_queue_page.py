"""The page in the queue of a rig agent's rig, on the replica that is not the one that calls it: it watches the
rig while it waits, hears its call, and operates the next session (a real ``gantry-lab rig`` agent, two real
replicas (lab_procs.queue_lab), one real Redis, one real PostgreSQL, a real Chromium).

The lab is its own, not test_broker_queue's: there the clock jumps past a call nobody answers. Here nothing
jumps: the call waits 30 s of the wall, as a class's would wait a minute, for a browser on a loaded 2-core
machine to answer it (CI's failure of stop 33, with a 3 s call: the page was still not operating 20 s after
it), and the slot lasts long enough to end the turn from the page.
"""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from tests.backend.lab_procs import join, listed, queue_lab, until
from tests.conftest import INSTRUCTOR, browser_page

# what the page heard of its ticket, in order: its state, its reason and the sessions it names
LOG_TURN = """() => { const turn = window.gantry.turn, update = turn.update.bind(turn); turn.heard = [];
  turn.update = (t) => { turn.heard.push([Math.round(performance.now()), t.state, t.reason || '', t.session_id || '',
    t.watch_session_id || '']); update(t); }; }"""


@pytest.fixture(scope="module")
def plab(broker: str, postgres: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    with queue_lab(broker, postgres, tmp_path_factory.mktemp("plab"), slot_s=120.0, call_s=30.0) as lab:
        yield lab


@pytest.mark.browser
def test_the_page_queues_a_student_for_a_lab_rig_in_use_and_hands_it_over(plab, browser):
    a, b, code = str(plab["A"]), str(plab["B"]), str(plab["code"])
    fay = join(a, code, "Fay")
    r = httpx.post(a + "/api/sessions", json={"rig": "q1"}, headers=fay, timeout=20)
    assert r.status_code == 201, r.text
    with browser_page(browser, viewport={"width": 1280, "height": 900}) as (pg, errors):
        pg.goto(b + "/")
        pg.wait_for_selector("#lab-rigs:not([hidden])")
        assert "Twin rig q1 (twin, in use)" in pg.inner_text("#lab-rig")
        pg.fill("#class-code", code)
        pg.fill("#your-name", "Gil")
        pg.click("#join button[type=submit]")
        pg.wait_for_selector("#join", state="hidden")
        pg.evaluate(LOG_TURN)
        pg.select_option("#lab-rig", "q1")
        pg.click("#start-rig")
        pg.wait_for_function("document.getElementById('turn-info').textContent.includes('place 1')")
        assert listed(a)["queue_length"] == 1
        # waiting, the page watches the rig it waits for: Fay's session, live, as an observer
        pg.wait_for_function("window.gantry.live.role === 'observer' && window.gantry.live.t.length > 20")
        assert pg.evaluate("window.gantry.live.session.id") == r.json()["id"]
        # Fay ends her turn (on A): the page hears its call and becomes the operator of the next session
        fay_t = str(httpx.get(a + "/api/rigs/q1/queue", headers=INSTRUCTOR).json()["holder"]["ticket"])
        assert httpx.delete(a + f"/api/tickets/{fay_t}", headers=fay, timeout=70).status_code == 200
        try:
            pg.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.t.length > 100")
        except Exception as exc:
            heard = pg.evaluate("window.gantry.turn.heard")
            live = pg.evaluate("[window.gantry.live.role, window.gantry.live.t.length, "
                               "window.gantry.live.session && window.gantry.live.session.id]")
            raise AssertionError(f"not operating 30 s after the call: heard {heard}; live {live}; "
                                 f"queue {httpx.get(a + '/api/rigs/q1/queue', headers=INSTRUCTOR).json()}") from exc
        assert pg.evaluate("window.gantry.turn.pushed") is True
        assert "your turn" in pg.inner_text("#turn-info")
        assert listed(a)["holder"]["name"] == "Gil"  # type: ignore[index]
        pg.click("#leave-turn")
        until(lambda: listed(a)["state"] == "free", 70, step_s=0.2)
        assert errors == []
