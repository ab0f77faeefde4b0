"""Sensor geometry and pose conventions.

Image coordinates: origin top-left, ``x`` = column grows right, ``y`` = row grows down (OpenCV).
Robot frame: base-aligned, REP-103-like — ``x`` forward, ``y`` left, ``z`` up. Quaternions are
stored ``(qx, qy, qz, qw)`` (ROS / pybullet order).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["MAX_OUTPUT_SIDE", "SensorGeometry", "parse_size"]

#: Largest side (px) of a sensor nrtool resizes *to* (``--size``, a recipe's ``size``): an
#: 8192×8192 BGR frame is 192 MiB, already more than any event camera; far above, OpenCV's
#: resize fails (``cv2.error``) or memory runs out.
MAX_OUTPUT_SIDE = 8192


@dataclass(frozen=True, slots=True)
class SensorGeometry:
    """Pixel array size of a sensor or image.

    Attributes:
        width: number of columns (x range is ``0 … width-1``).
        height: number of rows (y range is ``0 … height-1``).
    """

    width: int
    height: int

    def __post_init__(self) -> None:
        w: object = self.width
        h: object = self.height
        if not (isinstance(w, int) and isinstance(h, int)):
            msg = f"SensorGeometry width/height must be int, got {self.width!r}×{self.height!r}"
            raise TypeError(msg)
        if self.width <= 0 or self.height <= 0 or self.width > 65536 or self.height > 65536:
            msg = f"SensorGeometry must be 1..65536 pixels a side, got {self.width}×{self.height}"
            raise ValueError(msg)

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the numpy image shape."""
        return (self.height, self.width)

    def __str__(self) -> str:
        return f"{self.width}x{self.height}"


_SIZE_RE = re.compile(r"^\s*(\d+)\s*[xX×]\s*(\d+)\s*$")


def parse_size(text: str) -> SensorGeometry:
    """Parse ``"WIDTHxHEIGHT"`` (e.g. ``"160x120"``) into a :class:`SensorGeometry`.

    Raises:
        ValueError: when the text is not of that form.
    """
    m = _SIZE_RE.match(text)
    if not m:
        msg = f"expected WIDTHxHEIGHT such as 160x120, got {text!r}"
        raise ValueError(msg)
    return SensorGeometry(int(m.group(1)), int(m.group(2)))
