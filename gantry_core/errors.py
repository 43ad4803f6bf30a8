"""The one small hierarchy of errors that ``gantry_core`` raises.

Every error says what was expected, so that the API can hand the message to
the user unchanged (HTTP 422 for the ``ValueError`` family).
"""

from __future__ import annotations


class GantryError(Exception):
    """Base class of every error raised on purpose by gantry_core."""


class ParameterError(GantryError, ValueError):
    """A physical parameter is missing, non-finite or out of its range."""


class DimensionError(GantryError, ValueError):
    """An array has the wrong shape or length."""


class InvalidPolesError(GantryError, ValueError):
    """A pole set cannot be placed: wrong count, unpaired, unstable, not finite."""


class NotControllableError(GantryError, ValueError):
    """The model is not controllable, so no gain can place its poles."""


class AnalysisError(GantryError, ValueError):
    """A recording does not hold what an analysis needs (too short, no swing...)."""
