"""Refusals that the rig process sends back over its channel (no web framework in the rig process)."""

from __future__ import annotations


class Refused(Exception):  # noqa: N818 - a refusal is the rig doing its job, not an error
    """A command the rig will not run: ``status`` 409 (state) or 422 (input), and the field to name."""

    def __init__(self, status: int, message: str, field: str = "") -> None:
        super().__init__(message)
        self.status, self.field, self.message = status, field, message

    def wire(self) -> dict[str, object]:
        return {"ok": False, "status": self.status, "field": self.field, "msg": self.message}


def state_error(message: str) -> Refused:
    return Refused(409, message)


def unprocessable(field: str, message: str) -> Refused:
    return Refused(422, message, field)
