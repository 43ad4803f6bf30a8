"""Liveness of the server."""

from fastapi import APIRouter, Request

from ... import __version__
from ..deps import SettingsDep

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health")
def health(settings: SettingsDep, request: Request) -> dict[str, object]:
    """Server status, version, which rig backend it drives, whether it is warm (the design workers and the rig
    processes have compiled or loaded the twin's kernels: until then a first design request waits for them,
    and a board's loop would share the cores with their imports) and how many of them have (``warm_up``: ready
    of total), and how steadily it has spoken to its rigs."""
    lab = getattr(request.app.state, "lab", None)
    links = [lab.twin_link, *lab.board_links.values()] if lab is not None and lab.twin_link else []
    gap = max((link.max_beat_gap_s for link in links), default=0.0)
    pool = getattr(request.app.state, "pool", None)
    # the warm-up's progress, part by part (each design worker, each rig process): the page shows it
    parts = [*(link.ready for link in links), *((i < pool.warmed for i in range(pool.workers)) if pool else ())]
    return {"status": "ok", "version": __version__, "backend": settings.backend,
            "quanser_sdk": settings.quanser_sdk if settings.backend == "quanser" else None,
            "warm": bool(pool is not None and links and all(parts)),
            "warm_up": {"ready": sum(parts), "total": len(parts)},
            "rig_heartbeat_max_gap_ms": round(1e3 * gap, 1),
            # with --broker: "ok", or why Redis does not answer (the rigs on other machines are out of reach)
            "broker": None if lab is None or lab.broker is None else (lab.broker.trouble or "ok")}


@router.get("/limits")
def limits(settings: SettingsDep) -> dict[str, object]:
    """The rig's limits, the one source the page's inputs are checked against before anything is sent (a
    session's own state carries the same window): the voltage limit, the travel window (X_MAX within the end
    stops less their margin), the end stops, and the largest tap a run may ask for (a regulator's own tap
    limit, in its session's state, may be smaller)."""
    from ...rig.envelope import TAP_STEPS_RAD_S

    rig = settings.rig()
    lo, hi = rig.window_m
    return {"v_max": rig.v_max, "x_max_m": rig.x_max_m, "window_m": [lo, hi], "stops_m": list(rig.stops_m),
            "tap_max_rad_s": TAP_STEPS_RAD_S[0]}
