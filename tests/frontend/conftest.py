"""A real headless Chromium (Debian's package) driven by Playwright."""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from ..conftest import running_server

VIEW = {"width": 1280, "height": 800}
SHOTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"
# the docs' pictures (docs/img, committed): the browser tests take them where the guide shows them, and write them
# into docs/img when GANTRY_DOCS_SCREENSHOTS=1 (the maintainer's guide), else beside the other screenshots
DOC_IMG = Path(__file__).resolve().parents[2] / "docs" / "img"
DOC_SHOTS = ("overview", "part1-model", "part2-frequency-response", "part3-regulator", "part4-integral", "recordings",
             "crane", "inverted", "explorer-map", "rig-check", "calibration")


def doc_shot(pg: Any, name: str, full_page: bool = True) -> Path:
    """One of the docs' pictures, taken now: a real PNG of the page at the test's viewport width."""
    assert name in DOC_SHOTS, f"{name} is not one of the docs' pictures (DOC_SHOTS)"
    where = DOC_IMG if os.environ.get("GANTRY_DOCS_SCREENSHOTS") == "1" else SHOTS / "docs"
    where.mkdir(parents=True, exist_ok=True)
    path = where / f"{name}.png"
    pg.evaluate("window.scrollTo(0, 0)")
    pg.screenshot(path=str(path), full_page=full_page)
    png = path.read_bytes()
    width, height = struct.unpack(">II", png[16:24])
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and width == pg.viewport_size["width"] and height >= 600, (width, height)
    if where == DOC_IMG:  # committed: 256 colours (a page is flat colours; a third of the bytes, the same to see)
        from PIL import Image

        with Image.open(path) as im:
            im.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
                path, optimize=True)
    return path


@pytest.fixture(scope="module")
def shots() -> Path:
    SHOTS.mkdir(parents=True, exist_ok=True)
    return SHOTS


@pytest.fixture(scope="module")
def base(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    # the twin at 8 times real time: the runs' 24 s transients take 3 s, the page is the same at any speed. A
    # module whose tests run nothing on the twin says TWIN_SPEED = 1.0: an idle twin at 8x is a rig process at
    # nice -10 using half a core, and a page and a server moving 8x its data (the layout walk beside two CPU
    # hogs took a minute a tab so)
    speed = float(getattr(request.module, "TWIN_SPEED", 8.0))
    with running_server(tmp_path_factory.mktemp("browser"), twin_speed=speed) as url:
        yield url


@pytest.fixture(scope="module")
def page(browser, base):
    context = browser.new_context(viewport=VIEW, accept_downloads=True)
    pg = context.new_page()
    pg.requests, pg.errors = [], []
    pg.on("request", lambda r: pg.requests.append(r.url))
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.goto(base + "/")
    pg.wait_for_function("window.gantry && window.gantry.state.model !== null")
    yield pg
    context.close()


def ensure_session(pg):
    """Each test can run alone: start a twin session unless this page already operates one."""
    if not pg.evaluate("window.gantry.live.isOperator && window.gantry.live.session !== null "
                       "&& window.gantry.live.session.state !== 'closed'"):
        pg.uncheck("#imperfect")  # a perfect twin: the tests compare measured with predicted to 2 %
        pg.click("#start-sim")
        pg.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.t.length > 50")
    if pg.evaluate("window.gantry.live.session.state") == "tripped":
        pg.click("#reset")
        pg.wait_for_function("window.gantry.live.session.state === 'idle'")
    no_run_going(pg)


# the runs of the page's session still queued or running (an earlier test's, in a random order, may still be ending:
# its page saw the result it waited for a moment before the server let the session go)
GOING = """async () => {
  const s = window.gantry.live.session;
  if (!s) return 0;
  const r = await fetch(`/api/runs?session_id=${s.id}`);
  return r.ok ? (await r.json()).filter(x => x.state === "running" || x.state === "queued").length : 0;
}"""


def no_run_going(pg, timeout_s: float = 60.0) -> None:
    """Each test starts on a session with no run going (runs are not queued: a second is refused)."""
    deadline = time.monotonic() + timeout_s
    while pg.evaluate(GOING):
        assert time.monotonic() < deadline, "a run is still going on the page's session"
        time.sleep(0.2)


def tab(pg, name):
    pg.click(f"[data-tab={name}]")


DIAGNOSIS = """async () => {
  const s = window.gantry && window.gantry.live.session;
  if (!s) return null;
  const got = async (url) => {
    try {  // never a hang of its own: 5 s a request
      const r = await fetch(url, {signal: AbortSignal.timeout(5000)});
      return r.ok ? await r.json() : r.status;
    } catch (e) { return String(e); }
  };
  const d = await got(`/api/sessions/${s.id}`);
  const runs = await got(`/api/runs?session_id=${s.id}`);
  const keep = ["state", "mode", "t_s", "hold", "loop", "samples_late", "lag_s", "events", "operator_connected"];
  return {session: typeof d === "object" ? Object.fromEntries(keep.map(k => [k, d[k]])) : d,
          runs: Array.isArray(runs) ? runs.map(r => ({id: r.id, plan: r.plan, state: r.state, progress: r.progress,
                                                     step: r.step, reason: r.reason, t_start_s: r.t_start_s})) : runs};
}"""


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[Any]:
    """A failed browser test says where its page's session was: its state, hold, loop, events and runs (what
    a run was doing when the test gave up is what tells a slow machine from a run that hangs)."""
    outcome: Any = yield
    report = outcome.get_result()
    pg = getattr(item, "funcargs", {}).get("page")
    if report.failed and call.when == "call" and pg is not None:
        import json
        try:
            got = pg.evaluate(DIAGNOSIS)
        except Exception as exc:  # the page itself may be what failed
            got = f"(the page could not say: {exc})"
        report.sections.append(("the page's session when the test failed", json.dumps(got, indent=1)))
