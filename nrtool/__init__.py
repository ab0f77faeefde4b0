"""nrtool: offline replay and analysis toolkit for neuromorphic obstacle avoidance on robot arms.

The root package imports numpy (and pydantic, through the config base) only; every stage with a
heavy dependency is imported on demand.
"""

import os

# OpenCV and its FFmpeg back end print their own diagnostics to stderr ("moov atom not found",
# "[ WARN:0@0.018] global cap.cpp …", "ac-tex damaged at 9 6") while nrtool already reports a
# damaged video as one line. They read these variables once, when cv2 is first imported, so
# they are set here, before any nrtool module imports cv2; a user's own setting wins.
os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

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
