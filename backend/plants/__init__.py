"""The one hardware boundary: a Plant reads a sample, applies a voltage, closes."""

from .base import Plant, PlantError, Sample

__all__ = ["Plant", "PlantError", "Sample"]
