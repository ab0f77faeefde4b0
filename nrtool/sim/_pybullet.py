"""Import pybullet once, without its "pybullet build time" banner.

The banner is printed to stderr by the C extension at import time, where it would precede every
CLI error message. File descriptor 2 is pointed at ``/dev/null`` during the import only (C
stdio buffers are flushed before it is restored); Python exceptions still propagate normally.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from typing import Any


def _quiet_import() -> Any:
    with contextlib.suppress(Exception):
        sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 (embedded interpreters): import normally
        import pybullet

        return pybullet
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet

        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


pb = _quiet_import()

__all__ = ["pb"]
