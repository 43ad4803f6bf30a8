"""Liveness of the server."""

from fastapi import APIRouter

from .. import __version__
from ..deps import SettingsDep

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health")
def health(settings: SettingsDep) -> dict[str, str]:
    """Server status, version and which rig backend it drives."""
    return {"status": "ok", "version": __version__, "backend": settings.backend}
