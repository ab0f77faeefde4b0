"""Finite-value helpers of the report tables: columns as float64, means and stds over the finite."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["as_floats", "finite_mean", "finite_std", "is_missing"]


def as_floats(series: Any) -> NDArray[np.float64]:
    """A column (or any sequence) as float64; what is not a number becomes NaN."""
    import pandas as pd  # only where a report is made (import nrtool.reporting stays light)

    return np.asarray(pd.to_numeric(series, errors="coerce"), dtype=np.float64)


def finite_mean(x: NDArray[np.float64]) -> float:
    """Mean of the finite values (NaN when there are none)."""
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def finite_std(x: NDArray[np.float64]) -> float:
    """Sample standard deviation (ddof 1) of the finite values (NaN for fewer than two)."""
    x = x[np.isfinite(x)]
    return float(x.std(ddof=1)) if x.size > 1 else math.nan


def is_missing(v: Any) -> bool:
    """None or a float NaN (a missing cell of a run table)."""
    return v is None or (isinstance(v, float) and math.isnan(v))
