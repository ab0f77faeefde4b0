"""Read-only array views: how the frozen containers make immutability real."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["readonly"]


def readonly(values: ArrayLike, *, contiguous: bool = False) -> NDArray[Any]:
    """Return ``values`` as an array that cannot be written through.

    A writable input is wrapped in a read-only *view* (no copy), so the caller's own array stays
    writable for the caller while the container's reference cannot mutate it.

    Args:
        values: any array-like.
        contiguous: make it C-contiguous first (copies only when it is not).
    """
    arr = np.ascontiguousarray(values) if contiguous else np.asarray(values)
    if arr.flags.writeable:
        arr = arr.view()
        arr.flags.writeable = False
    return arr
