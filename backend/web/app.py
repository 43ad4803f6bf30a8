"""The FastAPI application: routers, error mapping, the dashboard, start-up and shutdown."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from .. import __version__
from ..clock import REAL, Clock
from ..schemas.common import ErrorOut
from ..settings import Settings
from . import errors, static
from .guard import Guard, implied_hosts
from .routers import analysis, design, health, labs, model, shaping, simulate

# what any request may meet before it reaches its route (bad JSON, the guard, the body limit, shedding)
COMMON_ERRORS: dict[int | str, dict[str, object]] = {
    400: {"model": ErrorOut, "description": "the body is not JSON"},
    403: {"model": ErrorOut, "description": "a foreign Host or Origin, or not the operator"},
    413: {"model": ErrorOut, "description": "the body is over the size limit"},
    503: {"model": ErrorOut, "description": "busy: try again after Retry-After seconds"},
}


def create_app(settings: Settings | None = None, clock: Clock = REAL) -> FastAPI:
    """The app; ``clock``: its lab's time (``backend.clock``: tests pass one they can move on)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        from ..lab.lab import Lab
        from .pool import DesignPool

        settings.data_dir.mkdir(parents=True, exist_ok=True)
        lab = Lab(settings, clock)
        app.state.lab = lab
        app.state.pool = DesignPool(settings.design_workers, settings.design_queue, settings.start_method)
        app.state.pool.warm()
        await lab.start()
        loop = asyncio.get_running_loop()

        def stopping() -> None:  # from uvicorn's signal handler: into the loop
            loop.call_soon_threadsafe(lab.stopping)
            loop.call_soon_threadsafe(app.state.pool.stopping)

        app.state.stopping = stopping
        try:
            yield
        finally:
            try:
                await lab.shutdown()  # motor off on every rig before the process goes
            finally:
                await asyncio.to_thread(app.state.pool.close)

    app = FastAPI(title="gantry-lab", version=__version__, lifespan=lifespan, responses=COMMON_ERRORS,
                  docs_url=None, redoc_url=None,  # served by static.mount from local assets, not a CDN
                  description="The Quanser IP02 cart-and-pendulum lab: model, design, twin and live sessions.")
    app.state.settings = settings
    errors.install(app)
    app.add_middleware(Guard, allowed_hosts=implied_hosts(settings.host) | set(settings.allowed_hosts),
                       allowed_origins=set(settings.allowed_origins), max_body_bytes=settings.max_body_bytes,
                       max_inflight=settings.max_inflight)
    for r in (health.router, labs.router, model.router, design.router, shaping.router, simulate.router,
              analysis.router):
        app.include_router(r)
    from .routers import calibrate, explore, lab_maps, notebooks, people, recordings, rigs, runs, sessions

    app.include_router(lab_maps.router)  # before explore's: /api/explore/crane and /balance are their own
    app.include_router(explore.router)
    app.include_router(sessions.router)
    app.include_router(runs.router)
    app.include_router(notebooks.router)
    app.include_router(recordings.router)
    app.include_router(calibrate.router)
    app.include_router(people.router)
    app.include_router(rigs.router)
    static.mount(app)
    return app
