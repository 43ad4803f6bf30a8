"""Who may read a session's runs and recordings (issue #31): a signed-in student's are theirs and the
instructor's, like their notebooks; anonymous practice on the twin stays open to whoever holds its ids.

The rule is data, not HTTP: ``Viewer`` is who asks (a person, and the sessions whose operator token they
hold), ``may_read`` says yes or no for one owner; the routers map a no to 401 (not signed in) or 403.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .people import Principal


def private(owner: str | None) -> bool:
    """A signed-in person's (a student's or the instructor's); anonymous practice records the client's address,
    and data from before owners were recorded has none: both stay open."""
    return bool(owner) and str(owner).startswith(("student:", "instructor:"))


@dataclass(frozen=True)
class Viewer:
    who: Principal
    sessions: frozenset[str] = field(default_factory=frozenset)  # sessions whose operator token came as the bearer

    def may_read(self, session_id: str, owner: str | None) -> bool:
        return (self.who.kind == "instructor" or not private(owner) or self.who.owner == owner
                or session_id in self.sessions)

    def lists(self, session_id: str, owner: str | None) -> bool:
        """In a list asked for without a session or notebook: only one's own (everything, for the instructor)."""
        return self.who.kind == "instructor" or session_id in self.sessions or (
            private(owner) and self.who.owner == owner)
