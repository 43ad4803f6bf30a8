"""How the rig sorts what its web servers send it, whichever way it comes (a pipe, or the broker's lists)."""

from __future__ import annotations

from typing import Any


def urgent(msg: dict[str, Any]) -> bool:
    """A message that goes ahead of every request on its way to the rig: a heartbeat (the server's or an
    operator's), an operator gone, a STOP."""
    op = msg.get("op")
    if op in ("hb", "operator", "operator_gone"):
        return True
    cmd = msg.get("cmd")
    return op == "command" and isinstance(cmd, dict) and cmd.get("type") == "stop"
