"""The broker between web replicas and rig agents on other machines, through Redis: the replica's side
(``replica.Broker``), the agent's (``agent.serve_rig``) and what they say to each other (``wire``)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .agent import serve_rig
    from .replica import Broker

_WHERE = {  # each public name, and the module it comes from
    "Broker": ".replica",
    "serve_rig": ".agent",
}
__all__ = ["Broker", "serve_rig"]


def __getattr__(name: str) -> Any:
    """The public names, imported when first asked for (importing the package stays light)."""
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
