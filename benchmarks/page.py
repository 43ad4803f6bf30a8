"""The dashboard at full frame rate: headless Chromium (Debian's) on a real server, 1440 x 900, a twin session
streaming while its cart and pendulum move (a 1 V sine at 3 rad/s), the live strips and the rig drawing on
screen. Prints frames per second, the main thread's busy share, long tasks (count, total, longest), the JS heap
after the first minute and at the end, and for a cold load DOMContentLoaded and the bytes transferred.

Goals (the dashboard issue), on a 2-core machine: >= 55 fps, main thread <= 15 % busy, no long task over 50 ms,
a flat heap after the first minute, DOMContentLoaded <= 1.5 s.

    .venv/bin/python benchmarks/page.py [seconds of streaming, default 60]
"""

from __future__ import annotations

import sys
import time

import httpx
from _server import server
from playwright.sync_api import sync_playwright

ARGS = ["--no-sandbox", "--headless=new", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync", "--disable-quic"]

# counts frames and long tasks in the page, from before its own scripts run
PROBE = """
window.__bench = { frames: 0, long: [] };
const tick = () => { window.__bench.frames++; requestAnimationFrame(tick); };
requestAnimationFrame(tick);
new PerformanceObserver((l) => { for (const e of l.getEntries()) window.__bench.long.push(e.duration); })
  .observe({ type: "longtask", buffered: true });
"""


def metrics(cdp: object) -> dict[str, float]:
    return {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}  # type: ignore[attr-defined]


def cold_load(browser: object, base: str) -> tuple[float, int]:
    """DOMContentLoaded (ms) and the bytes on the wire (compressed) of a first visit with an empty cache."""
    ctx = browser.new_context(viewport={"width": 1440, "height": 900})  # type: ignore[attr-defined]
    page = ctx.new_page()
    cdp = ctx.new_cdp_session(page)
    cdp.send("Network.enable")
    sizes: dict[str, float] = {}
    cdp.on("Network.loadingFinished", lambda e: sizes.__setitem__(e["requestId"], e["encodedDataLength"]))
    page.goto(base + "/")
    page.wait_for_function("window.gantry && window.gantry.state.model !== null && window.Plotly", timeout=60_000)
    page.wait_for_load_state("networkidle")
    page.wait_for_timeout(500)
    dcl = page.evaluate("performance.getEntriesByType('navigation')[0].domContentLoadedEventEnd")
    ctx.close()
    return float(dcl), int(sum(sizes.values()))


def main(seconds: float) -> None:
    with server() as (base, _pid), sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        dcl, nbytes = cold_load(browser, base)
        print(f"cold load: DOMContentLoaded {dcl:.0f} ms (goal <= 1500), {nbytes / 1e6:.2f} MB transferred")

        ctx = browser.new_context(viewport={"width": 1440, "height": 900})
        ctx.add_init_script(PROBE)
        page = ctx.new_page()
        page.goto(base + "/")
        page.wait_for_function("window.gantry && window.gantry.state.model !== null")
        page.click("#start-sim")
        page.wait_for_function("window.gantry.live.role === 'operator' && window.gantry.live.t.length > 100")
        sid, token = page.evaluate("[window.gantry.live.session.id, window.gantry.live.token]")
        r = httpx.post(f"{base}/api/sessions/{sid}/commands", json={"type": "sine", "amplitude_v": 1.0, "omega_rad_s": 3.0},
                       headers={"authorization": f"Bearer {token}"}, timeout=10)
        r.raise_for_status()
        cdp = ctx.new_cdp_session(page)
        cdp.send("Performance.enable")
        page.wait_for_timeout(3000)  # the strips fill their first window
        before = metrics(cdp)
        f0, n0 = page.evaluate("[window.__bench.frames, window.__bench.long.length]")
        t0 = time.monotonic()
        heap_minute = None
        while time.monotonic() - t0 < seconds:
            page.wait_for_timeout(1000)
            if heap_minute is None and time.monotonic() - t0 >= min(60.0, seconds / 2):
                heap_minute = metrics(cdp)["JSHeapUsedSize"]
        wall = time.monotonic() - t0
        after = metrics(cdp)
        f1, long = page.evaluate("[window.__bench.frames, window.__bench.long]")
        long = long[n0:]
        draws = page.evaluate("window.gantry.view ? [window.gantry.view.strips.map((s) => s[0].draws), "
                              "window.gantry.view.rig.draws] : ['n/a (no live view)', 'n/a']")
        busy = (after["TaskDuration"] - before["TaskDuration"]) / wall
        share = {k: 100 * (after[k] - before[k]) / wall for k in ("ScriptDuration", "LayoutDuration")}
        print(f"streaming {wall:.0f} s at 1440 x 900, the twin sine-driven:")
        print(f"  frames per second   {(f1 - f0) / wall:6.1f}  (goal >= 55)")
        print(f"  main thread busy    {100 * busy:6.1f} %  (goal <= 15 %; script {share['ScriptDuration']:.1f} %, "
              f"layout {share['LayoutDuration']:.1f} %)")
        print(f"  long tasks          {len(long):6d}  total {sum(long):.0f} ms, longest {max(long, default=0):.0f} ms "
              "(goal: none over 50 ms)")
        print(f"  JS heap             {heap_minute / 1e6 if heap_minute else float('nan'):6.1f} MB after the first half/minute, "
              f"{after['JSHeapUsedSize'] / 1e6:.1f} MB at the end (goal: flat)")
        print(f"  strip redraws       {draws[0]} (columns shifted in, per strip), rig drawn {draws[1]} times")
        browser.close()


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)
