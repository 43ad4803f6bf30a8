"""gantry-lab's server: the design API, live lab sessions and the dashboard."""

from importlib.metadata import PackageNotFoundError, version

try:  # from the installed metadata, not from gantry_core: `gantry-lab --help` must not import python-control
    __version__ = version("gantry-lab")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0.1.0"

__all__ = ["__version__"]
