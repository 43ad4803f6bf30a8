"""The page while its server warms up (a first start compiles the twin's kernels): it says so, with its progress
from /api/health, and stops saying so once the server is warm."""

from __future__ import annotations

import httpx
import pytest

from ..conftest import browser_page, warm
from .test_layout import axe_violations

pytestmark = pytest.mark.browser


def test_the_page_says_it_is_warming_up_with_its_progress_until_warm(browser, base):
    warm(base)  # the server itself warm (its kernels compiled or loaded): only its first two answers say otherwise
    total = httpx.get(base + "/api/health", timeout=10).json()["warm_up"]["total"]
    assert total == 2  # the design worker and the twin's rig process
    cold = [2]  # the server's first two answers as they are while one of its processes still warms up

    def health(route):
        r = route.fetch()
        body = r.json()
        if cold[0] > 0:
            cold[0] -= 1
            body.update(warm=False, warm_up={"ready": total - 1, "total": total})
        route.fulfill(response=r, json=body)

    with browser_page(browser, viewport={"width": 1280, "height": 800}) as (pg, errors):
        pg.route("**/api/health", health)
        pg.goto(base + "/")
        note = pg.locator("#warm-up")
        note.wait_for(state="visible")
        assert note.text_content() == f"warming up (first start only): kernels ready {total - 1} of {total}"
        assert note.get_attribute("role") == "status"  # a screen reader hears it too
        assert axe_violations(pg) == []
        note.wait_for(state="hidden")  # warm: the page polls /api/health each second until then
        assert cold == [0] and errors == []
