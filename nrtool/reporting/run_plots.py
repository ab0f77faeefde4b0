"""The figures of ``nrtool report plot``, one function per figure, each returning a ``Figure``.

They take the tables of :mod:`nrtool.reporting.tables` or the tidy run table of
:mod:`nrtool.reporting.collect` (figure basics: :mod:`nrtool.reporting.plots`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from nrtool.reporting.plots import FEEDBACK_COLORS, bar_offset, feedback_color, new_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from numpy.typing import NDArray

__all__ = [
    "compute_time_figure",
    "metric_distributions_figure",
    "metric_vs_parameter_figure",
    "success_rate_figure",
]


def _grouped_bars(
    n_cats: int, n_groups: int, inch_per_bar: float, min_width: float
) -> tuple[Figure, Axes, float, NDArray[np.float64]]:
    """A one-axes figure for ``n_groups`` bars per category: (figure, axes, bar width, x)."""
    fig = new_figure((max(min_width, inch_per_bar * n_cats * max(1, n_groups) / 2 + 2.5), 3.6))
    return fig, fig.subplots(), 0.8 / max(1, n_groups), np.arange(n_cats, dtype=np.float64)


def success_rate_figure(trials: Any) -> Figure:
    """Success rate per scenario and feedback mode with Wilson 95 % interval bars.

    Args:
        trials: the numeric frame of :func:`nrtool.reporting.tables.trial_table` (columns
            ``scenario``, ``feedback``, ``S_pct``, ``S_ci95_lo_pct``, ``S_ci95_hi_pct``, ``n``).
    """
    scen = list(dict.fromkeys(str(s) for s in trials["scenario"]))
    fbs = list(dict.fromkeys(str(f) for f in trials["feedback"]))
    fig, ax, width, x = _grouped_bars(len(scen), len(fbs), 0.9, 4.5)
    for i, fb in enumerate(fbs):
        sub = trials[trials["feedback"].astype(str) == fb]
        # one bar per scenario: the first row (further swept keys are pooled in other figures)
        vals, lo, hi = [], [], []
        for sc in scen:
            r = sub[sub["scenario"].astype(str) == sc]
            if r.empty:
                vals.append(np.nan)
                lo.append(0.0)
                hi.append(0.0)
                continue
            v = float(r["S_pct"].iloc[0])
            vals.append(v)
            # clipped: at k = 0 or k = n the bound equals the rate up to rounding
            lo.append(max(0.0, v - float(r["S_ci95_lo_pct"].iloc[0])))
            hi.append(max(0.0, float(r["S_ci95_hi_pct"].iloc[0]) - v))
        ax.bar(x + bar_offset(i, len(fbs), width), vals, width, yerr=[lo, hi], capsize=3,
               label=fb, color=feedback_color(fb, i))  # fmt: skip
    ax.set_xticks(x, scen)
    ax.set_xlabel("scenario")
    ax.set_ylabel("success rate [%] (Wilson 95 % CI)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, ncols=max(1, len(fbs)))
    return fig


def metric_distributions_figure(
    runs: Any, metrics: Sequence[tuple[str, str]] = (("T", "T [s]"), ("l_Y", "l_Y [m]"))
) -> Figure:
    """Box plots of trial metrics per scenario: the baseline beside each feedback mode.

    Args:
        runs: the tidy run table of :func:`nrtool.reporting.collect.collect_runs` (kind
            ``trials``: columns ``scenario``, ``feedback`` and the metrics).
        metrics: ``(column, axis label)`` pairs, one panel each.
    """
    scen = sorted({str(s) for s in runs["scenario"]}, key=lambda s: (not s.isdigit(), s.zfill(8)))
    order = list(FEEDBACK_COLORS)
    fbs = sorted(
        {str(f) for f in runs["feedback"]}, key=lambda f: (order.index(f) if f in order else 9, f)
    )
    fig = new_figure((max(5.0, 1.1 * len(scen) * len(fbs) / 2 + 2.5), 2.8 * len(metrics)))
    axes = fig.subplots(len(metrics), 1, squeeze=False)[:, 0]
    width = 0.8 / max(1, len(fbs))
    for ax, (col, label) in zip(axes, metrics, strict=True):
        for i, fb in enumerate(fbs):
            data, pos = [], []
            for j, sc in enumerate(scen):
                sel = (runs["scenario"].astype(str) == sc) & (runs["feedback"].astype(str) == fb)
                v = np.asarray(runs.loc[sel, col], dtype=np.float64)
                v = v[np.isfinite(v)]
                if v.size:
                    data.append(v)
                    pos.append(j + bar_offset(i, len(fbs), width))
            if not data:
                continue
            bp = ax.boxplot(data, positions=pos, widths=width * 0.85, patch_artist=True,
                            manage_ticks=False)  # fmt: skip
            for patch in bp["boxes"]:
                patch.set_facecolor(feedback_color(fb, i))
                patch.set_alpha(0.75)
            ax.plot([], [], color=feedback_color(fb, i), linewidth=6, label=fb)
        ax.set_xticks(range(len(scen)), scen)
        ax.set_ylabel(label)
        ax.legend(fontsize=7, ncols=max(1, len(fbs)))
    axes[-1].set_xlabel("scenario")
    return fig


def compute_time_figure(compute: Any) -> Figure:
    """Mean wall time per call of each stage (± std over runs), grouped by feedback or kind.

    Args:
        compute: the numeric frame of :func:`nrtool.reporting.tables.compute_table` (columns
            ``stage``, ``mean_ms``, ``std_ms`` and a grouping column first).
    """
    group_col = str(compute.columns[0])
    groups = list(dict.fromkeys(str(g) for g in compute[group_col]))
    stages = list(dict.fromkeys(str(s) for s in compute["stage"]))
    fig, ax, width, x = _grouped_bars(len(stages), len(groups), 0.8, 5.0)
    for i, g in enumerate(groups):
        sub = compute[compute[group_col].astype(str) == g]
        vals = [float(sub.loc[sub["stage"] == st, "mean_ms"].iloc[0]) if (sub["stage"] == st).any()
                else np.nan for st in stages]  # fmt: skip
        err = [float(sub.loc[sub["stage"] == st, "std_ms"].iloc[0]) if (sub["stage"] == st).any()
               else 0.0 for st in stages]  # fmt: skip
        err = [0.0 if not math.isfinite(e) else e for e in err]
        ax.bar(x + bar_offset(i, len(groups), width), vals, width, yerr=err, capsize=2,
               label=g, color=feedback_color(g, i))  # fmt: skip
    ax.set_xticks(x, stages)
    ax.set_yscale("log")
    ax.set_ylabel("mean time per call [ms]")
    ax.legend(fontsize=7, title=group_col, title_fontsize=7)
    return fig


def metric_vs_parameter_figure(
    summary: Any, parameter: str, metric: str, label: str | None = None
) -> Figure:
    """One metric (mean ± std over seeds) against a swept parameter.

    Args:
        summary: the numeric frame of :func:`nrtool.reporting.tables.summary_table` (columns
            ``parameter``, ``<metric>_mean``, ``<metric>_std``).
        parameter: the swept column on the x axis.
        metric: the metric name (without ``_mean``).
        label: y-axis label (default: the metric name).
    """
    x = np.asarray(summary[parameter])
    try:
        xs = x.astype(np.float64)
        order = np.argsort(xs, kind="stable")
        numeric_x = True
    except (TypeError, ValueError):
        xs = np.arange(len(x), dtype=np.float64)
        order = np.arange(len(x))
        numeric_x = False
    m = np.asarray(summary[f"{metric}_mean"], dtype=np.float64)[order]
    s = np.nan_to_num(np.asarray(summary[f"{metric}_std"], dtype=np.float64)[order])
    fig = new_figure((5.0, 3.4))
    ax = fig.subplots()
    ax.errorbar(xs[order], m, yerr=s, marker="o", capsize=3, color="#1b9e77")
    if not numeric_x:
        ax.set_xticks(xs, [str(v) for v in x[order]])
    ax.set_xlabel(parameter)
    ax.set_ylabel(label or metric)
    return fig
