"""The one hardware boundary: a Plant reads a sample, applies a voltage, closes."""

from .base import (
    Capabilities,
    HasEndStops,
    HasWatchdog,
    HoldsCart,
    KnowsState,
    Plant,
    PlantError,
    Raisable,
    Releasable,
    Sample,
    Tappable,
)

__all__ = ["Capabilities", "HasEndStops", "HasWatchdog", "HoldsCart", "KnowsState", "Plant", "PlantError", "Raisable",
           "Releasable", "Sample", "Tappable"]
