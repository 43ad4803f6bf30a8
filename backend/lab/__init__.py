"""The lab's domain: live sessions as the web side sees them, the hub that fans their samples out, people,
bookings, and queue/ (one set of rules, kept in memory for the board and in Redis for an agent's rig). No HTTP
here: refusals are backend.errors' domain errors, which backend/web maps to status codes."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .bookings import Booking, Bookings
    from .hub import Hub
    from .lab import Lab
    from .people import People, Principal
    from .queue.agent import RigQueue
    from .queue.board import Turns
    from .session import Session

_WHERE = {  # each public name, and the module it comes from
    "Booking": ".bookings",
    "Bookings": ".bookings",
    "Hub": ".hub",
    "Lab": ".lab",
    "People": ".people",
    "Principal": ".people",
    "RigQueue": ".queue.agent",
    "Session": ".session",
    "Turns": ".queue.board",
}
__all__ = ["Booking", "Bookings", "Hub", "Lab", "People", "Principal", "RigQueue", "Session", "Turns"]


def __getattr__(name: str) -> Any:
    """The public names, imported when first asked for (importing the package stays light)."""
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
