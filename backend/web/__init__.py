"""The HTTP tier, and the only package that imports FastAPI or Starlette: the app, its routers and their
auth, the guard, the static files, the design pool and the one table from domain errors to status codes."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .app import create_app
    from .serve import make_server

_WHERE = {  # each public name, and the module it comes from
    "create_app": ".app",
    "make_server": ".serve",
}
__all__ = ["create_app", "make_server"]


def __getattr__(name: str) -> Any:
    """The public names, imported when first asked for (importing the package stays light)."""
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
