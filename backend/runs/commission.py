"""The commissioning run: is the rig wired and scaled as the model assumes? (gantry_core.commission judges)

With the motor off, the pendulum must hang at 0 deg; then a small open-loop pulse (1 V for 0.15 s by default:
the cart moves about 2 cm, so even a motor wired backwards stays inside the travel window) and its coast,
compared with the twin driven by the very volts the rig applied; a pulse back; the loop's timing over all of
it (at least 10 s); last, on a board, the watchdog (the loop stops reloading it for 0.3 s). The rig ends its
pulses itself and takes no law, no centring and no sine until this passes (backend/rig/vetting.py); the
result is stored with the run, and the server tells the rig at every new session (Lab.create).
"""

from __future__ import annotations

import contextlib
from typing import Any

from gantry_core.commission import late_check, pulse_checks, replay, rest_check, watchdog_check
from gantry_core.twin import runs as measure

from ..schemas.runs import CommissionPlan
from .context import RunContext, RunFailedError

REST_S, COAST_S, BACK_S = 1.0, 6.0, 4.0
COMMISSION_LENGTH_S = REST_S + COAST_S + BACK_S + 5.0  # the recording's length, with room


async def commission(ctx: RunContext, plan: CommissionPlan, run: dict[str, Any]) -> None:
    s = ctx.s
    await ctx.motor_off()
    with contextlib.suppress(RunFailedError):  # a pendulum still swinging after 15 s is what the rest check reports
        await ctx.at_rest(within_s=15.0)
    ctx.step = "checking that the pendulum hangs still (motor off)"
    # the loop's counters come fresh with a command's reply (the session's own copy changes with its state only)
    before, t0 = (await ctx.command(type="stop"))["session"], ctx.t_s
    await ctx.until(t0 + REST_S)
    rest = ctx.window(t0, REST_S)
    checks = [rest_check(rest[:, 2])]
    ctx.progress(0.1)
    reply = await ctx.command(type="pulse", voltage_v=plan.voltage_v, duration_s=plan.pulse_s)
    _, x0, w = await ctx.response(reply, COAST_S, run, 0.1, 0.6)
    # the twin's pendulum starts hanging still: what the encoder read at rest is its zero error, not an angle
    x0 = [x0[0], x0[1] - float(rest[:, 2].mean()), *x0[2:]]
    pred = await ctx.compute("replaying the pulse on the twin", replay, w[:, 3], x0, s.params, s.rig)
    checks += pulse_checks(w[:, 0], w[:, 1], w[:, 2], pred, plan.pulse_s, k_ec=s.rig.K_EC or 22.75e-6)
    reply = await ctx.command(type="pulse", voltage_v=-plan.voltage_v, duration_s=plan.pulse_s)
    await ctx.response(reply, BACK_S, run, 0.6, 0.9)
    after = (await ctx.command(type="stop"))["session"]
    n = int(after["samples"] - before["samples"])
    checks.append(late_check(int(after["samples_late"] - before["samples_late"]), n, n / ctx.rate, ctx.twin,
                             bool(after.get("lockstep"))))
    found = None
    if not ctx.twin:
        ctx.step = "testing the board's watchdog (the loop stops reloading it for 0.3 s)"
        found = (await ctx.command(type="watchdog_test")).get("watchdog")
    checks.append(watchdog_check(found))
    passed = all(c.passed is not False for c in checks)  # a check that could not be made is one that failed
    await ctx.command(type="commissioned", passed=passed)
    series = {"t_s": w[::10, 0].tolist(), "x_m": pred[::10, 0].tolist(), "alpha_rad": pred[::10, 1].tolist()}
    run["prediction"] = {"start_state": x0, "series": series}
    run["result"] = {"passed": passed, "checks": [c.as_dict() for c in checks], "rig_time_s": ctx.t_s - t0,
                     "series": measure.window_series(w)}
