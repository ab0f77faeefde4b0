"""Summaries over trials and scenarios: success rates with Wilson intervals, bootstrap CIs."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["bootstrap_ci", "median_success", "success_rate", "wilson_interval"]


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion k/n (default 95 %).

    Returns:
        ``(lo, hi)`` in [0, 1]; ``(0, 1)`` when n = 0.
    """
    if n < 0 or k < 0 or k > n:
        msg = f"need 0 <= k <= n, got k={k}, n={n}"
        raise ValueError(msg)
    if n == 0:
        return 0.0, 1.0
    p = k / n
    z2 = z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def success_rate(successes: ArrayLike, z: float = 1.959963984540054) -> dict[str, float]:
    """Success rate of a batch with its Wilson interval.

    Args:
        successes: bool or 0/1, shape (n_trials,).
        z: normal quantile of the interval.

    Returns:
        ``{"rate", "lo", "hi", "k", "n"}``.
    """
    s = np.asarray(successes).astype(bool).reshape(-1)
    k, n = int(s.sum()), int(s.size)
    lo, hi = wilson_interval(k, n, z)
    return {"rate": (k / n) if n else math.nan, "lo": lo, "hi": hi, "k": k, "n": n}


def bootstrap_ci(
    values: ArrayLike,
    rng: np.random.Generator,
    statistic: Callable[[NDArray[np.float64]], float] = lambda a: float(np.mean(a)),
    n_boot: int = 2000,
    alpha: float = 0.05,
) -> tuple[float, float, float]:
    """Percentile bootstrap confidence interval.

    Args:
        values: float64 (n,) samples.
        rng: random generator (the resampling is its only randomness).
        statistic: maps a float64 (n,) sample to a scalar.
        n_boot: resamples.
        alpha: 1 − confidence level.

    Returns:
        ``(estimate, lo, hi)``.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size == 0:
        msg = "bootstrap_ci needs at least one value"
        raise ValueError(msg)
    est = statistic(v)
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    boots = np.array([statistic(v[i]) for i in idx])
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2])
    return float(est), float(lo), float(hi)


def median_success(rates: ArrayLike) -> float:
    """Median of per-scenario success rates (the paper's "median across scenarios")."""
    r = np.asarray(rates, dtype=np.float64).reshape(-1)
    return float(np.median(r)) if r.size else math.nan
