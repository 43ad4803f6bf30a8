"""gantry-lab's server: the design API, live lab sessions and the dashboard."""

from gantry_core import __version__

__all__ = ["__version__"]
