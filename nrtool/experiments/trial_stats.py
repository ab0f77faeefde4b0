"""Compute-time and perception statistics of one closed-loop trial (``metrics.json`` sections).

* :func:`compute_table` — per-stage totals, calls, means and shares (``compute_times``);
* :func:`perception_table` — the feedback's per-call ``info`` rows as ``/perception`` columns;
* :func:`perception_call_stats` — per-call mean/std per perception stage (``perception_times``);
* :func:`perception_means` — what reached the SNN and what the decoder called obstacle;
* :func:`baseline_ratios` — T/T_base and l_Y/l_base (``vs_baseline``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from nrtool.core.documents import JsonScalar

__all__ = [
    "PERCEPTION_FIELDS",
    "PERCEPTION_STAGES",
    "CallStatsRow",
    "StageTimeRow",
    "baseline_ratios",
    "compute_table",
    "perception_call_stats",
    "perception_means",
    "perception_table",
]

#: per-perception-iteration columns of ``/perception`` (float64 each)
PERCEPTION_FIELDS = (
    "t_s",
    "presented",
    "frame_t_us",
    "n_events",
    "n_input_pixels",
    "n_spikes",
    "n_spikes_all",
    "n_obstacle_points",
    "phi_u",
    "phi_v",
    "emulate_s",
    "snn_s",
    "decode_s",
)
#: stages of one perception iteration, timed per call (``<stage>_s`` columns above)
PERCEPTION_STAGES = ("emulate", "snn", "decode")


class StageTimeRow(TypedDict):
    """One stage of :func:`compute_table` (:class:`nrtool.core.documents.StageTime`)."""

    total_s: float
    calls: int
    mean_s: float
    share: float


class CallStatsRow(TypedDict):
    """One stage of :func:`perception_call_stats` (:class:`nrtool.core.documents.CallStats`)."""

    calls: int
    mean_s: float
    std_s: float


def perception_table(info: Sequence[Mapping[str, float]]) -> dict[str, NDArray[np.float64]]:
    """Stack the feedback's per-call ``info`` rows into float64 (n,) columns (missing → NaN)."""
    return {
        k: np.asarray([float(r.get(k, np.nan)) for r in info], dtype=np.float64)
        for k in PERCEPTION_FIELDS
    }


def perception_means(table: Mapping[str, NDArray[np.float64]]) -> dict[str, float]:
    """Per-presentation means of what reached the SNN and what the decoder called obstacle.

    Args:
        table: the ``/perception`` columns (:func:`perception_table` or
            :func:`nrtool.io.trajectory_h5.read_perception_h5`); calls that presented nothing
            are left out.

    Returns:
        ``{"input_pixels_mean", "obstacle_points_mean"}`` (0.0 without presentations).
    """
    shown = np.asarray(table.get("presented", ()), np.float64) > 0
    out = {}
    for key, col in (("input_pixels", "n_input_pixels"), ("obstacle_points", "n_obstacle_points")):
        vals = np.asarray(table.get(col, np.zeros(shown.shape)), np.float64)[shown]
        out[f"{key}_mean"] = float(vals.mean()) if vals.size else 0.0
    return out


def _mean_std(x: NDArray[np.float64]) -> CallStatsRow:
    n = int(x.size)
    return {
        "calls": n,
        "mean_s": float(x.mean()) if n else 0.0,
        "std_s": float(x.std(ddof=1)) if n > 1 else 0.0,
    }


def perception_call_stats(
    info: Sequence[Mapping[str, float]],
) -> dict[str, dict[str, CallStatsRow]]:
    """Per-call statistics of the perception stages (the paper's "Mean computation times").

    Args:
        info: the feedback's per-call rows (``presented``, ``n_input_pixels`` and the
            ``<stage>_s`` times of :data:`PERCEPTION_STAGES`).

    Returns:
        ``{"all": {stage: {calls, mean_s, std_s}}, "no_input": {...}}``: ``all`` over every
        call (emulation) or every presentation (SNN, decoding, and ``total`` = their sum per
        presentation); ``no_input`` over the presentations whose SNN input image was empty
        (no input spikes: the paper's "no stimuli" column). Times in seconds, std with ddof 1.
    """
    tab = perception_table(info)
    cols = {k: tab.get(f"{k}_s", np.full(len(info), np.nan)) for k in PERCEPTION_STAGES}
    presented = tab["presented"] > 0
    idle = presented & (tab["n_input_pixels"] == 0)
    out: dict[str, dict[str, CallStatsRow]] = {}
    for name, sel in (("all", presented), ("no_input", idle)):
        d: dict[str, CallStatsRow] = {}
        for k in PERCEPTION_STAGES:
            rows = np.isfinite(cols[k]) & (sel | (name == "all" and k == "emulate"))
            d[k] = _mean_std(cols[k][rows])
        tot = sum(np.nan_to_num(cols[k]) for k in PERCEPTION_STAGES)
        d["total"] = _mean_std(np.asarray(tot, np.float64)[sel])
        out[name] = d
    return out


def compute_table(
    timings_s: Mapping[str, float], calls: Mapping[str, int]
) -> dict[str, StageTimeRow | float]:
    """Per-stage compute times like the paper's table "Mean computation times".

    Returns:
        ``{stage: {total_s, calls, mean_s, share}}`` for every stage, plus ``perception``
        (emulate + snn + decode per perception iteration, the paper's total pipeline latency
        row) and ``total_s`` [s]. The per-call spread is :func:`perception_call_stats`.
    """
    total = float(sum(timings_s.values()))
    out: dict[str, StageTimeRow | float] = {}
    for k, v in timings_s.items():
        n = int(calls.get(k, 0))
        out[k] = {
            "total_s": float(v),
            "calls": n,
            "mean_s": float(v) / n if n else 0.0,
            "share": float(v) / total if total > 0 else 0.0,
        }
    n_it = max(int(calls.get(k, 0)) for k in PERCEPTION_STAGES)
    p_tot = sum(float(timings_s.get(k, 0.0)) for k in PERCEPTION_STAGES)
    out["perception"] = {
        "total_s": p_tot,
        "calls": n_it,
        "mean_s": p_tot / n_it if n_it else 0.0,
        "share": p_tot / total if total > 0 else 0.0,
    }
    out["total_s"] = total
    return out


def baseline_ratios(
    metrics: Mapping[str, JsonScalar], baseline: Mapping[str, JsonScalar]
) -> dict[str, float]:
    """``T_ratio`` and ``l_Y_ratio`` of a trial against its baseline (where the baseline's > 0)."""
    out = {}
    for k in ("T", "l_Y"):
        b, m = baseline.get(k), metrics.get(k)
        if isinstance(b, int | float) and isinstance(m, int | float) and float(b) > 0:
            out[f"{k}_ratio"] = float(m) / float(b)
    return out
