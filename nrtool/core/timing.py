"""Wall-clock timing: one median timer for the benchmarks, one stopwatch for stage splits.

These machines are noisy (±40 % between minutes), so every benchmark reports medians of
repeated runs next to a baseline measured in the same run; :func:`median_seconds` is the one
place that repeats and takes the median.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TypeVar

__all__ = ["Stopwatch", "median_seconds", "timed"]

T = TypeVar("T")


def timed(fn: Callable[[], T]) -> tuple[float, T]:
    """Run ``fn`` once; return (seconds of wall-clock time, its result)."""
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def median_seconds(fn: Callable[[], T], repeats: int, *, warmup: int = 0) -> tuple[float, T]:
    """The median wall-clock time of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones.

    Args:
        fn: the work to time (no arguments).
        repeats: timed calls (≥ 1).
        warmup: untimed calls first (JIT compilation, caches).

    Returns:
        (median seconds, the last call's result).
    """
    if repeats < 1:
        msg = f"repeats: expected >= 1, got {repeats}"
        raise ValueError(msg)
    for _ in range(warmup):
        fn()
    times: list[float] = []
    out: T
    for _ in range(repeats):
        dt, out = timed(fn)
        times.append(dt)
    return statistics.median(times), out


@dataclass
class Stopwatch:
    """Seconds accumulated per named section (a stage split), separate from the work it times.

    Example::

        sw = Stopwatch()
        with sw("render"):
            ...
        sw.seconds["render"]
    """

    seconds: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        """Time the ``with`` block into section ``name``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - t0)

    def add(self, name: str, dt: float) -> None:
        """Add ``dt`` seconds to section ``name``."""
        self.seconds[name] = self.seconds.get(name, 0.0) + dt

    def total(self) -> float:
        """The sum over all sections (seconds)."""
        return sum(self.seconds.values())
