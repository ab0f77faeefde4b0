"""Import pybullet once, without its "pybullet build time" banner; silence its C-level prints.

The banner is printed to stderr by the C extension at import time, where it would precede every
CLI error message. File descriptor 2 is pointed at ``/dev/null`` during the import only (C
stdio buffers are flushed before it is restored); Python exceptions still propagate normally.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def quiet_stdio(fds: tuple[int, ...] = (1, 2)) -> Iterator[None]:
    """Point file descriptors ``fds`` at ``/dev/null`` while the block runs (C-level output).

    Python-level ``sys.stdout``/``sys.stderr`` are flushed first and C stdio buffers before the
    descriptors are restored, so nothing printed before or after is lost or reordered.
    """
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved: list[tuple[int, int]] = []
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # no such descriptor (embedded interpreters): leave it alone
                continue
            os.dup2(devnull, fd)
        yield
    finally:
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).fflush(None)
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


def _quiet_import() -> Any:
    with quiet_stdio((2,)):
        import pybullet
    return pybullet


pb = _quiet_import()

__all__ = ["pb", "quiet_stdio"]
