"""The paper report's statistics: Wilson and bootstrap intervals, pooled moments, verdicts.

Each cell draws from its own generator (:func:`cell_rng`), so the report is deterministic and a
cell does not depend on which other cells exist.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from nrtool.core.seeding import stage_rng
from nrtool.metrics.stats import wilson_interval
from nrtool.reporting.paper_model import N_BOOT
from nrtool.reporting.paper_values import PaperValue

__all__ = ["bootstrap_mean_ci", "cell_rng", "pooled_mean_std", "verdict", "wilson_pct"]


def wilson_pct(k: int, n: int) -> tuple[float, float]:
    """Wilson 95 % interval of k/n in percent ((0, 100) when n = 0)."""
    lo, hi = wilson_interval(k, n)
    return 100.0 * lo, 100.0 * hi


def bootstrap_mean_ci(
    values: ArrayLike,
    rng: np.random.Generator,
    n_boot: int = N_BOOT,
    alpha: float = 0.05,
    weights: ArrayLike | None = None,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the (weighted) mean, vectorised.

    The draws are those of :func:`nrtool.metrics.stats.bootstrap_ci` with the mean as its
    statistic (one ``rng.integers(0, n, (n_boot, n))`` call), so both give the same interval
    up to float rounding.

    Args:
        values: float64 (n,) samples; non-finite ones are dropped.
        rng: the only source of randomness.
        n_boot: resamples.
        alpha: 1 − confidence level.
        weights: float64 (n,) non-negative weights (a resample's mean is
            Σ w·v / Σ w over its draws), or None for the plain mean.

    Returns:
        ``(lo, hi)``; NaN, NaN without finite values.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    w = None if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    ok = np.isfinite(v) if w is None else np.isfinite(v) & np.isfinite(w)
    v = v[ok]
    if v.size == 0:
        return math.nan, math.nan
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    if w is None:
        boots = v[idx].mean(axis=1)
    else:
        ww = w[ok][idx]
        den = ww.sum(axis=1)
        boots = np.where(den > 0, (ww * v[idx]).sum(axis=1) / np.where(den > 0, den, 1), np.nan)
        boots = boots[np.isfinite(boots)]
        if boots.size == 0:
            return math.nan, math.nan
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


def pooled_mean_std(
    calls: ArrayLike, means: ArrayLike, stds: ArrayLike
) -> tuple[int, float, float]:
    """Exact mean and standard deviation (ddof 1) of the union of several samples.

    Args:
        calls: int (k,) sample sizes n_i (those ≤ 0 or non-finite are skipped).
        means: float64 (k,) sample means.
        stds: float64 (k,) sample standard deviations with ddof 1 (0 where n_i = 1).

    Returns:
        ``(N, mean, std)``: N = Σ n_i, mean = Σ n_i m_i / N,
        std = sqrt((Σ (n_i − 1) s_i² + Σ n_i (m_i − mean)²) / (N − 1)) (NaN when N < 2).
    """
    n = np.asarray(calls, dtype=np.float64).reshape(-1)
    m = np.asarray(means, dtype=np.float64).reshape(-1)
    s = np.nan_to_num(np.asarray(stds, dtype=np.float64).reshape(-1))
    ok = np.isfinite(n) & (n > 0) & np.isfinite(m)
    n, m, s = n[ok], m[ok], s[ok]
    total = int(n.sum())
    if total == 0:
        return 0, math.nan, math.nan
    mean = float((n * m).sum() / total)
    if total < 2:
        return total, mean, math.nan
    ss = float(((n - 1) * s**2).sum() + (n * (m - mean) ** 2).sum())
    return total, mean, math.sqrt(max(ss, 0.0) / (total - 1))


def verdict(ci: Sequence[float] | None, paper: PaperValue | None) -> str:
    """Compare the paper's value with nrtool's 95 % interval (module docstring).

    Args:
        ci: ``(lo, hi)`` in the paper value's unit, or None.
        paper: the published value, or None.
    """
    if paper is None:
        return "no paper value"
    if ci is None or not all(math.isfinite(c) for c in ci):
        return "no nrtool value"
    lo, hi = float(ci[0]), float(ci[1])
    # the paper's rounding, plus a hair for float noise (Wilson's bound at k = 0 is ~1e-17)
    tol = paper.tolerance + 1e-9 * max(1.0, abs(paper.value))
    if lo - tol <= paper.value <= hi + tol:
        return "paper inside CI"
    return "nrtool higher" if lo > paper.value else "nrtool lower"


def cell_rng(*names: str | int) -> np.random.Generator:
    """The generator of one report cell: ``stage_rng(0, "report", "paper", *names)``."""
    return stage_rng(0, "report", "paper", *names)
