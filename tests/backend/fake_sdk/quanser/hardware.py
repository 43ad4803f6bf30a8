"""``import quanser.hardware`` for the tests: the double of Quanser's published API that the package ships for
``gantry-lab serve --backend quanser-emulated`` (backend/plants/hil_double.py), under the SDK's own name."""

from backend.plants.hil_double import *  # noqa: F403
from backend.plants.hil_double import __all__  # noqa: F401
