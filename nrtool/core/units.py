"""Time base of nrtool: int64 microseconds everywhere inside.

ROS and MCAP nanoseconds and simulator seconds are converted only at the I/O and simulation
boundaries, with these helpers. Conversions from floating seconds **round** to the nearest µs
(never truncate: ``0.003811`` s must become 3811 µs, not 3810).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["US_PER_S", "ms_to_us", "ns_to_us", "s_to_us", "us_to_s"]

US_PER_S = 1_000_000


def s_to_us(t_s: ArrayLike) -> NDArray[np.int64]:
    """Convert seconds (float) to int64 µs, rounding half to even."""
    return np.rint(np.asarray(t_s, dtype=np.float64) * US_PER_S).astype(np.int64)


def ms_to_us(t_ms: ArrayLike) -> NDArray[np.int64]:
    """Convert milliseconds (float) to int64 µs, rounding."""
    return np.rint(np.asarray(t_ms, dtype=np.float64) * 1000.0).astype(np.int64)


def ns_to_us(t_ns: ArrayLike) -> NDArray[np.int64]:
    """Convert int nanoseconds to int64 µs by floor division (exact for integer input)."""
    return np.floor_divide(np.asarray(t_ns, dtype=np.int64), 1000)


def us_to_s(t_us: ArrayLike) -> NDArray[np.float64]:
    """Convert int64 µs to float64 seconds."""
    return np.asarray(t_us, dtype=np.float64) / US_PER_S
