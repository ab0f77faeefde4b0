"""Figures, one function per figure, each returning a matplotlib ``Figure`` (Agg backend).

Figures are built with :class:`matplotlib.figure.Figure` directly, never through pyplot: no
global figure registry and no GUI backend, whatever ``MPLBACKEND`` says (PNG goes through
Agg). The run-report figures of ``nrtool report plot`` take the tables of
:mod:`nrtool.reporting.tables` or the tidy run table of :mod:`nrtool.reporting.collect`:
:func:`success_rate_figure`, :func:`metric_distributions_figure`, :func:`compute_time_figure`
and :func:`metric_vs_parameter_figure`. The ``paper_*`` figures and
:func:`seed_spread_figure`, :func:`perception_time_scatter` and
:func:`trajectory_comparison_figure` are those of ``nrtool report paper``
(:mod:`nrtool.reporting.paper`; they take its row dictionaries). The ``compare_*`` figures
are those of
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
    "paper_metric_panels",
    "paper_success_figure",
    "perception_time_scatter",
    "save_figure",
    "seed_spread_figure",
    "success_rate_figure",
    "trajectory_comparison_figure",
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


# --------------------------------------------------------------------------- paper report

_PAPER_COLOR = "#222222"


def _f(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x


def _err(value: float, ci: Any) -> tuple[float, float]:
    """Error-bar lengths below/above ``value`` (0 where unknown; clipped at 0)."""
    if not ci or not math.isfinite(value):
        return 0.0, 0.0
    lo, hi = _f(ci[0]), _f(ci[1])
    return (
        max(0.0, value - lo) if math.isfinite(lo) else 0.0,
        max(0.0, hi - value) if math.isfinite(hi) else 0.0,
    )


def _ordered(rows: Sequence[Mapping[str, Any]], key: str) -> list[str]:
    return list(dict.fromkeys(str(r[key]) for r in rows))


def paper_success_figure(
    rows: Sequence[Mapping[str, Any]],
    *,
    x_key: str = "scenario",
    series_key: str = "variant",
    xlabel: str | None = None,
    rotate: bool = False,
) -> Figure:
    """Success rate per category with Wilson 95 % bars, one bar per series, paper as diamonds.

    Args:
        rows: trial rows of :mod:`nrtool.reporting.paper` (``S`` [%], ``S_ci`` [lo, hi] %,
            ``paper_S`` [%] or None, and the ``x_key`` / ``series_key`` columns).
        x_key: the category axis (``scenario``).
        series_key: one bar colour per value (``variant``).
        xlabel: x-axis label (default ``x_key``).
        rotate: slant the category labels (long scenario ids).
    """
    cats = _ordered(rows, x_key)
    series = _ordered(rows, series_key)
    fig = Figure(
        figsize=(max(5.0, 0.34 * len(cats) * max(1, len(series)) + 2.5), 3.8), layout="constrained"
    )
    ax = fig.subplots()
    width = 0.8 / max(1, len(series))
    x = np.arange(len(cats))
    paper_x: list[float] = []
    paper_y: list[float] = []
    for i, sname in enumerate(series):
        vals, lo, hi = [], [], []
        for j, c in enumerate(cats):
            r = next((r for r in rows if str(r[x_key]) == c and str(r[series_key]) == sname), None)
            v = _f(r["S"]) if r else math.nan
            e = _err(v, r.get("S_ci") if r else None)
            vals.append(v)
            lo.append(e[0])
            hi.append(e[1])
            if r is not None and r.get("paper_S") is not None:
                paper_x.append(j + (i - (len(series) - 1) / 2) * width)
                paper_y.append(_f(r["paper_S"]))
        color = _FB_COLORS.get("none") if sname == "baseline" else _fb_color(sname, i + 1)
        ax.bar(
            x + (i - (len(series) - 1) / 2) * width,
            vals,
            width,
            yerr=[lo, hi],
            capsize=2,
            label=f"nrtool {sname}",
            color=color,
            alpha=0.85,
        )
    if paper_x:
        ax.scatter(paper_x, paper_y, marker="D", s=22, color=_PAPER_COLOR, zorder=3, label="paper")
    ax.set_xticks(
        x,
        cats,
        rotation=40 if rotate else 0,
        ha="right" if rotate else "center",
        fontsize=7 if rotate else 9,
    )
    ax.set_xlabel(xlabel or x_key)
    ax.set_ylabel("success rate S [%] (Wilson 95 % CI)")
    ax.set_ylim(-3, 108)
    # above the axes: long, slanted category labels below never collide with it
    fig.legend(fontsize=7, ncols=len(series) + 1, loc="outside upper center")
    return fig


def paper_metric_panels(
    rows: Sequence[Mapping[str, Any]],
    metrics: Sequence[tuple[str, str]],
    *,
    x_key: str = "variant",
    series_key: str | None = None,
) -> Figure:
    """One panel per metric: nrtool's value with its 95 % CI per category, paper as diamonds.

    Args:
        rows: rows of :mod:`nrtool.reporting.paper` (``<m>``, ``<m>_ci``, ``paper_<m>``).
        metrics: ``(metric, axis label)`` pairs.
        x_key: the category axis.
        series_key: offset markers per value of this column (baseline vs module), or None.
    """
    cats = _ordered(rows, x_key)
    series = _ordered(rows, series_key) if series_key else [""]
    fig = Figure(
        figsize=(max(5.0, 0.45 * len(cats) * len(series) + 2.0), 2.6 * len(metrics)),
        layout="constrained",
    )
    axes = fig.subplots(len(metrics), 1, squeeze=False)[:, 0]
    width = 0.7 / max(1, len(series))
    for ax, (m, label) in zip(axes, metrics, strict=True):
        has_paper = False
        for i, sname in enumerate(series):
            xs, ys, lo, hi, px, py = [], [], [], [], [], []
            for j, c in enumerate(cats):
                r = next(
                    (
                        r
                        for r in rows
                        if str(r[x_key]) == c and (not series_key or str(r[series_key]) == sname)
                    ),
                    None,
                )
                if r is None:
                    continue
                off = j + (i - (len(series) - 1) / 2) * width
                v = _f(r.get(m))
                e = _err(v, r.get(f"{m}_ci"))
                xs.append(off)
                ys.append(v)
                lo.append(e[0])
                hi.append(e[1])
                if r.get(f"paper_{m}") is not None:
                    px.append(off)
                    py.append(_f(r[f"paper_{m}"]))
            color = "#7f7f7f" if sname == "baseline" else _fb_color(sname or "snn", i + 1)
            ax.errorbar(
                xs,
                ys,
                yerr=[lo, hi],
                fmt="o",
                markersize=4,
                capsize=2,
                color=color,
                label=f"nrtool {sname}".strip(),
            )
            if px:
                has_paper = True
                ax.scatter(px, py, marker="D", s=22, color=_PAPER_COLOR, zorder=3)
        if has_paper:
            ax.scatter([], [], marker="D", s=22, color=_PAPER_COLOR, label="paper")
        ax.set_xticks(range(len(cats)), cats, fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7, ncols=len(series) + 1)
    axes[-1].set_xlabel(x_key)
    return fig


def seed_spread_figure(rows: Sequence[Mapping[str, Any]]) -> Figure:
    """Success per SNN weight seed (Wilson 95 % CI), nrtool's mean and the paper's mean ± std.

    Args:
        rows: the ``seeds_s31`` rows of :mod:`nrtool.reporting.paper` (variants ``seed-<k>``,
            ``baseline`` and ``seeds mean`` with ``S_std`` / ``paper_S_std``).
    """
    seeds = [r for r in rows if str(r["variant"]).startswith("seed-")]
    mean = next((r for r in rows if r["variant"] == "seeds mean"), None)
    base = next((r for r in rows if r["variant"] == "baseline"), None)
    fig = Figure(figsize=(max(5.0, 0.6 * len(seeds) + 2.5), 3.6), layout="constrained")
    ax = fig.subplots()
    x = np.arange(len(seeds))
    vals = [_f(r["S"]) for r in seeds]
    errs = np.array([_err(v, r.get("S_ci")) for v, r in zip(vals, seeds, strict=True)]).T
    ax.errorbar(
        x,
        vals,
        yerr=errs if errs.size else None,
        fmt="o",
        capsize=3,
        color="#1b9e77",
        label="nrtool per seed",
    )
    px = [i for i, r in enumerate(seeds) if r.get("paper_S") is not None]
    if px:
        ax.scatter(
            px,
            [_f(seeds[i]["paper_S"]) for i in px],
            marker="D",
            s=24,
            color=_PAPER_COLOR,
            zorder=3,
            label="paper",
        )
    if mean is not None:
        ax.axhline(
            _f(mean["S"]),
            color="#1b9e77",
            linestyle="--",
            linewidth=1,
            label=f"nrtool mean {_f(mean['S']):.1f} %",
        )
        if mean.get("paper_S") is not None:
            p, sd = _f(mean["paper_S"]), _f(mean.get("paper_S_std") or 0.0)
            ax.axhspan(
                p - sd,
                p + sd,
                color="#999999",
                alpha=0.25,
                label=f"paper mean ± std {p:.1f} ± {sd:.1f} %",
            )
    if base is not None:
        ax.axhline(
            _f(base["S"]),
            color="#7f7f7f",
            linestyle=":",
            linewidth=1.2,
            label=f"nrtool baseline {_f(base['S']):.1f} %",
        )
    ax.set_xticks(x, [str(r["variant"]) for r in seeds], fontsize=8)
    ax.set_xlabel("SNN weight seed")
    ax.set_ylabel("success rate S [%]")
    ax.set_ylim(-3, 108)
    ax.legend(fontsize=7, loc="lower left")
    return fig


def perception_time_scatter(
    n_events: NDArray[np.float64],
    n_input_pixels: NDArray[np.float64],
    snn_ms: NDArray[np.float64],
    n_total: int | None = None,
) -> Figure:
    """SNN time per presentation against the emulated events and the SNN input pixels.

    Args:
        n_events: float64 (n,) emulated events of the presented image.
        n_input_pixels: float64 (n,) non-zero pixels of the SNN input image.
        snn_ms: float64 (n,) SNN simulation time of the presentation [ms].
        n_total: presentations before subsampling (shown in the title), or None.
    """
    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    y = np.asarray(snn_ms, np.float64)
    for ax, xv, label in (
        (axes[0], n_events, "emulated events per image"),
        (axes[1], n_input_pixels, "SNN input pixels per image"),
    ):
        xa = np.asarray(xv, np.float64)
        ok = np.isfinite(xa) & np.isfinite(y)
        ax.scatter(xa[ok], y[ok], s=4, alpha=0.35, color="#1b9e77", edgecolors="none")
        # median per quantile bin of x: the trend the cloud hides
        if ok.sum() >= 20:
            edges = np.unique(np.quantile(xa[ok], np.linspace(0, 1, 11)))
            if edges.size > 2:
                b = np.clip(np.searchsorted(edges, xa[ok], side="right") - 1, 0, edges.size - 2)
                mids = [
                    float(np.median(xa[ok][b == i]))
                    for i in range(edges.size - 1)
                    if (b == i).any()
                ]
                meds = [
                    float(np.median(y[ok][b == i])) for i in range(edges.size - 1) if (b == i).any()
                ]
                ax.plot(
                    mids,
                    meds,
                    color="black",
                    marker="s",
                    markersize=3,
                    linewidth=1.2,
                    label="median per decile bin",
                )
                ax.legend(fontsize=7)
        # counts span orders of magnitude and many images are empty: linear up to 10
        ax.set_xscale("symlog", linthresh=10)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("SNN time per presentation [ms]")
    shown = y.size
    total = f" of {n_total}" if n_total is not None and n_total != shown else ""
    fig.suptitle(f"{shown}{total} presentations", fontsize=9)
    return fig


def trajectory_comparison_figure(panels: Sequence[tuple[str, Any, Any]]) -> Figure:
    """End-effector paths, baseline vs module: per row a top view (x-y) and a side view (x-z).

    Args:
        panels: ``(title, baseline, module)`` per row; each a
            :class:`nrtool.core.trajectory.Trajectory` (``y`` float64 (n, 3) [m], ``obstacle``
            float64 (n, 3) [m] or NaN, ``start``, ``goal``) or None.
    """
    fig = Figure(figsize=(8.0, 2.6 * len(panels) + 0.4), layout="constrained")
    axes = fig.subplots(len(panels), 2, squeeze=False)
    for (title, base, mod), row in zip(panels, axes, strict=True):
        for ax, (i, j, name) in zip(row, ((0, 1, "y"), (0, 2, "z")), strict=True):
            for traj, color, label in ((base, "#7f7f7f", "baseline"), (mod, "#1b9e77", "module")):
                if traj is None:
                    continue
                yv = np.asarray(traj.y, np.float64)
                ax.plot(yv[:, i], yv[:, j], color=color, linewidth=1.4, label=label)
                obs = np.asarray(traj.obstacle, np.float64)
                ok = np.isfinite(obs).all(axis=1)
                if ok.any() and traj is mod:
                    ax.plot(
                        obs[ok, i],
                        obs[ok, j],
                        color="#d62728",
                        linewidth=1.0,
                        linestyle="--",
                        label="obstacle",
                    )
                    ax.scatter(obs[ok, i][-1:], obs[ok, j][-1:], color="#d62728", s=14)
            ref = mod if mod is not None else base
            if ref is not None:
                st, gl = np.asarray(ref.start, np.float64), np.asarray(ref.goal, np.float64)
                ax.scatter(
                    [st[i]], [st[j]], marker="o", color="black", s=18, zorder=3, label="start"
                )
                ax.scatter(
                    [gl[i]], [gl[j]], marker="*", color="black", s=50, zorder=3, label="goal"
                )
            ax.set_xlabel("x [m]")
            ax.set_ylabel(f"{name} [m]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            ax.set_title(f"{title}: {'top' if name == 'y' else 'side'} view", fontsize=8)
        row[0].legend(fontsize=6, loc="best")
    return fig
