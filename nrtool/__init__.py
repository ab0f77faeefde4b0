"""nrtool: offline replay and analysis toolkit for neuromorphic obstacle avoidance on robot arms.

The root package imports numpy (and pydantic, through the config base) only; every stage with a
heavy dependency is imported on demand.
"""

from nrtool.core import EventArray, EventImageStack, FrameStream, SensorGeometry
from nrtool.errors import NrtoolError

__version__ = "0.1.0"

__all__ = [
    "EventArray",
    "EventImageStack",
    "FrameStream",
    "NrtoolError",
    "SensorGeometry",
    "__version__",
]
