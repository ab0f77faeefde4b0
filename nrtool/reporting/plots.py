"""Figures, one function per figure, each returning a matplotlib ``Figure`` (Agg backend).

Figures are built with :class:`matplotlib.figure.Figure` directly, never through pyplot: no
global figure registry and no GUI backend, whatever ``MPLBACKEND`` says (PNG goes through
Agg). The run-report figures of ``nrtool report plot`` take the tables of
:mod:`nrtool.reporting.tables` or the tidy run table of :mod:`nrtool.reporting.collect`:
:func:`success_rate_figure`, :func:`metric_distributions_figure`, :func:`compute_time_figure`
and :func:`metric_vs_parameter_figure`. The ``compare_*`` figures are those of
``nrtool compare-methods``
(:mod:`nrtool.experiments.compare`): agreement metrics per method, event counts per interval,
the pairwise agreement heatmaps and a grid of example event images. :func:`save_figure` writes
a figure to a path and closes it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from numpy.typing import NDArray

__all__ = [
    "AGREEMENT_KEYS",
    "compare_agreement_bars",
    "compare_event_counts",
    "compare_example_images",
    "compare_pairwise_heatmap",
    "compute_time_figure",
    "metric_distributions_figure",
    "metric_vs_parameter_figure",
    "save_figure",
    "success_rate_figure",
]

#: Agreement metrics drawn per method, with their axis labels.
AGREEMENT_KEYS: tuple[tuple[str, str], ...] = (
    ("corr", "polarity corr."),
    ("iou", "IoU"),
    ("precision", "precision"),
    ("recall", "recall"),
    ("polarity_agreement", "polarity agr."),
)

#: Event-image colours: OFF blue, none white, ON red.
_LABEL_CMAP = ListedColormap(["#2166ac", "#ffffff", "#b2182b"])


def _num(x: Any) -> float:
    return float("nan") if x is None else float(x)


def save_figure(fig: Figure, path: str | Path, dpi: int = 110) -> None:
    """Write ``fig`` as PNG to ``path``."""
    fig.savefig(str(path), dpi=dpi, format="png")


def compare_agreement_bars(summary: Mapping[str, Any]) -> Figure:
    """Grouped bars of the agreement metrics of every method against the reference.

    Without a reference the figure shows each method's event rate instead.

    Args:
        summary: the ``summary.json`` object of a comparison.
    """
    methods = summary["methods"]
    names = list(methods)
    fig = Figure(figsize=(max(5.0, 1.2 * len(names) + 2.5), 3.6), layout="constrained")
    ax = fig.subplots()
    if all(methods[m].get("agreement") is None for m in names):
        rates = [_num(methods[m]["totals"]["events_per_s"]) for m in names]
        ax.bar(names, rates, color="#4d4d4d")
        ax.set_ylabel("events / s")
        ax.set_title("emulated event rate (no reference)")
        return fig
    k = len(AGREEMENT_KEYS)
    width = 0.8 / k
    x = np.arange(len(names))
    for i, (key, label) in enumerate(AGREEMENT_KEYS):
        vals = [_num(methods[m]["agreement"].get(key)) for m in names]
        ax.bar(x + (i - (k - 1) / 2) * width, vals, width, label=label)
    ax.set_xticks(x, names)
    ax.axhline(0.0, color="black", linewidth=0.6)
    ax.set_ylim(min(-0.1, ax.get_ylim()[0]), 1.05)
    ax.set_ylabel("agreement with real events")
    ax.legend(fontsize=7, ncols=k, loc="upper center", bbox_to_anchor=(0.5, -0.12))
    return fig


def compare_event_counts(
    edges_us: NDArray[np.int64],
    counts: Mapping[str, NDArray[np.int64]],
    reference: NDArray[np.int64] | None,
) -> Figure:
    """Event count per interval over time, one line per method and the real events.

    Args:
        edges_us: int64 µs, shape (n + 1,), interval bounds.
        counts: int64 (n,) event counts per method.
        reference: int64 (n,) real event counts, or None.
    """
    edges = np.asarray(edges_us, np.int64)
    mid = (edges[:-1] + edges[1:]) / 2.0
    t = (mid - edges[0]) / 1e6
    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.subplots()
    for name, c in counts.items():
        ax.plot(t, np.asarray(c), marker="o", markersize=3, linewidth=1.2, label=name)
    if reference is not None:
        ax.plot(t, np.asarray(reference), color="black", linewidth=2.2, label="real")
    ax.set_xlabel("time from the first frame, s")
    ax.set_ylabel("events per interval")
    ax.set_yscale("symlog", linthresh=10)
    ax.legend(fontsize=7, ncols=2)
    return fig


def compare_pairwise_heatmap(pairwise: Mapping[str, Any]) -> Figure:
    """Two heatmaps: IoU of the active masks and polarity correlation between every pair.

    Args:
        pairwise: ``{"names": [...], "iou": k×k, "corr": k×k}`` (None for undefined entries).
    """
    names: Sequence[str] = pairwise["names"]
    k = len(names)
    fig = Figure(figsize=(2.0 + 1.3 * k, 1.2 + 0.65 * k), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, key, title, vmin in ((axes[0], "iou", "IoU", 0.0), (axes[1], "corr", "corr.", -1.0)):
        m = np.array([[_num(v) for v in row] for row in pairwise[key]], dtype=np.float64)
        im = ax.imshow(m, vmin=vmin, vmax=1.0, cmap="viridis")
        ax.set_xticks(range(k), names, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(k), names, fontsize=8)
        ax.set_title(title)
        for i in range(k):
            for j in range(k):
                if not math.isnan(m[i, j]):
                    ax.text(
                        j,
                        i,
                        f"{m[i, j]:.2f}",
                        ha="center",
                        va="center",
                        fontsize=6,
                        color="white" if m[i, j] < 0.5 * (1 + vmin) + vmin * 0.5 else "black",
                    )
        fig.colorbar(im, ax=ax, shrink=0.8)
    return fig


def compare_example_images(
    images: Mapping[str, NDArray[np.int8]],
    reference: NDArray[np.int8] | None,
    interval: int,
) -> Figure:
    """Grid of the event images of one interval: the real events, then each method.

    Args:
        images: int8 (n, H, W) label stacks per method.
        reference: int8 (n, H, W) real labels, or None.
        interval: index of the interval shown.
    """
    panels: list[tuple[str, NDArray[np.int8]]] = []
    if reference is not None:
        panels.append(("real", reference[interval]))
    panels += [(m, st[interval]) for m, st in images.items()]
    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    h, w = panels[0][1].shape
    scale = 2.6 / max(h, w)
    fig = Figure(figsize=(cols * w * scale + 0.4, rows * h * scale + 0.6), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, (name, img) in zip(axes.ravel(), panels, strict=False):
        ax.imshow(img, cmap=_LABEL_CMAP, vmin=-1, vmax=1, interpolation="nearest")
        ax.set_title(f"{name} ({int(np.count_nonzero(img))} px)", fontsize=8)
    fig.suptitle(f"interval {interval}: ON red, OFF blue", fontsize=9)
    return fig


# --------------------------------------------------------------------------- run reports

_FB_COLORS = {
    "snn": "#1b9e77",
    "raw-events": "#d95f02",
    "random-events": "#7570b3",
    "none": "#7f7f7f",
}


def _fb_color(name: str, i: int) -> str:
    return _FB_COLORS.get(name, f"C{i % 10}")


def success_rate_figure(trials: Any) -> Figure:
    """Success rate per scenario and feedback mode with Wilson 95 % interval bars.

    Args:
        trials: the numeric frame of :func:`nrtool.reporting.tables.trial_table` (columns
            ``scenario``, ``feedback``, ``S_pct``, ``S_ci95_lo_pct``, ``S_ci95_hi_pct``, ``n``).
    """
    scen = list(dict.fromkeys(str(s) for s in trials["scenario"]))
    fbs = list(dict.fromkeys(str(f) for f in trials["feedback"]))
    fig = Figure(figsize=(max(4.5, 0.9 * len(scen) * max(1, len(fbs)) / 2 + 2.5), 3.6),
                 layout="constrained")  # fmt: skip
    ax = fig.subplots()
    width = 0.8 / max(1, len(fbs))
    x = np.arange(len(scen))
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
        ax.bar(x + (i - (len(fbs) - 1) / 2) * width, vals, width, yerr=[lo, hi], capsize=3,
               label=fb, color=_fb_color(fb, i))  # fmt: skip
    ax.set_xticks(x, scen)
    ax.set_xlabel("scenario")
    ax.set_ylabel("success rate [%] (Wilson 95 % CI)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=7, ncols=max(1, len(fbs)))
    return fig


def fidelity_figure(
    summary: Mapping[str, Any], paper: Mapping[str, float], title: str = ""
) -> Figure:
    """Success per scenario of a fidelity protocol run against the paper's published rates.

    Args:
        summary: ``{scenario: {"snn": {"success", "success_ci95", "n"}, ...}}``, the
            ``summary`` of :func:`nrtool.experiments.fidelity.run_protocol` (several merged).
        paper: the paper's success rate per scenario [%] (testing table).
        title: figure title.
    """
    scen = sorted((k for k in summary if "snn" in summary[k]), key=int)
    fig = Figure(figsize=(max(5.0, 0.42 * len(scen) + 2.0), 3.4), layout="constrained")
    ax = fig.subplots()
    x = np.arange(len(scen))
    vals = [100 * summary[k]["snn"]["success"] for k in scen]
    ci = [[100 * c for c in summary[k]["snn"]["success_ci95"]] for k in scen]
    # clipped: at k = 0 or k = n the bound equals the rate up to rounding
    lo = [max(0.0, v - c[0]) for v, c in zip(vals, ci, strict=True)]
    hi = [max(0.0, c[1] - v) for v, c in zip(vals, ci, strict=True)]
    ax.bar(x, vals, 0.6, yerr=[lo, hi], capsize=3, color="#4c72b0",
           label="nrtool (Wilson 95 % CI)")  # fmt: skip
    px = [i for i, k in enumerate(scen) if k in paper]
    ax.scatter(px, [paper[scen[i]] for i in px], marker="D", color="#dd8452", zorder=3,
               label="paper")  # fmt: skip
    base = [i for i, k in enumerate(scen) if "none" in summary[k]]
    if base:
        ax.scatter(base, [100 * summary[scen[i]]["none"]["success"] for i in base], marker="x",
                   color="#555555", zorder=3, label="nrtool baseline")  # fmt: skip
    ax.set_xticks(x, scen)
    ax.set_xlabel("scenario")
    ax.set_ylabel("success rate S [%]")
    ax.set_ylim(-3, 105)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if title:
        ax.set_title(title, fontsize=9)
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
    order = list(_FB_COLORS)
    fbs = sorted(
        {str(f) for f in runs["feedback"]}, key=lambda f: (order.index(f) if f in order else 9, f)
    )
    fig = Figure(figsize=(max(5.0, 1.1 * len(scen) * len(fbs) / 2 + 2.5), 2.8 * len(metrics)),
                 layout="constrained")  # fmt: skip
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
                    pos.append(j + (i - (len(fbs) - 1) / 2) * width)
            if not data:
                continue
            bp = ax.boxplot(data, positions=pos, widths=width * 0.85, patch_artist=True,
                            manage_ticks=False)  # fmt: skip
            for patch in bp["boxes"]:
                patch.set_facecolor(_fb_color(fb, i))
                patch.set_alpha(0.75)
            ax.plot([], [], color=_fb_color(fb, i), linewidth=6, label=fb)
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
    fig = Figure(figsize=(max(5.0, 0.8 * len(stages) * max(1, len(groups)) / 2 + 2.5), 3.6),
                 layout="constrained")  # fmt: skip
    ax = fig.subplots()
    width = 0.8 / max(1, len(groups))
    x = np.arange(len(stages))
    for i, g in enumerate(groups):
        sub = compute[compute[group_col].astype(str) == g]
        vals = [float(sub.loc[sub["stage"] == st, "mean_ms"].iloc[0]) if (sub["stage"] == st).any()
                else np.nan for st in stages]  # fmt: skip
        err = [float(sub.loc[sub["stage"] == st, "std_ms"].iloc[0]) if (sub["stage"] == st).any()
               else 0.0 for st in stages]  # fmt: skip
        err = [0.0 if not math.isfinite(e) else e for e in err]
        ax.bar(x + (i - (len(groups) - 1) / 2) * width, vals, width, yerr=err, capsize=2,
               label=g, color=_fb_color(g, i))  # fmt: skip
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
    fig = Figure(figsize=(5.0, 3.4), layout="constrained")
    ax = fig.subplots()
    ax.errorbar(xs[order], m, yerr=s, marker="o", capsize=3, color="#1b9e77")
    if not numeric_x:
        ax.set_xticks(xs, [str(v) for v in x[order]])
    ax.set_xlabel(parameter)
    ax.set_ylabel(label or metric)
    return fig
