"""nrtool: offline replay and analysis toolkit for neuromorphic obstacle avoidance on robot arms.

``import nrtool`` loads nothing beyond the standard library: the core names below
(:class:`EventArray`, :class:`FrameStream`…) are resolved on first access (PEP 562), so the CLI's
``nrtool --help`` does not pay for numpy and pydantic. Every stage with a heavy dependency is
imported on demand as well.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

# OpenCV and its FFmpeg back end print their own diagnostics to stderr ("moov atom not found",
# "[ WARN:0@0.018] global cap.cpp …", "ac-tex damaged at 9 6") while nrtool already reports a
# damaged video as one line. They read these variables once, when cv2 is first imported, so
# they are set here, before any nrtool module imports cv2; a user's own setting wins.
os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

from nrtool.errors import NrtoolError

if TYPE_CHECKING:
    from nrtool.core.events import EventArray
    from nrtool.core.frames import EventImageStack, FrameStream
    from nrtool.core.geometry import SensorGeometry

__version__ = "0.1.0"

__all__ = [
    "EventArray",
    "EventImageStack",
    "FrameStream",
    "NrtoolError",
    "SensorGeometry",
    "__version__",
]

if not TYPE_CHECKING:  # mypy sees the imports above, not a catch-all __getattr__
    from nrtool.core._lazy import lazy_exports

    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "EventArray": "nrtool.core.events",
            "EventImageStack": "nrtool.core.frames",
            "FrameStream": "nrtool.core.frames",
            "SensorGeometry": "nrtool.core.geometry",
        },
    )
    del lazy_exports
