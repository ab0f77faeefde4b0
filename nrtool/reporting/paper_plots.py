"""The figures of ``nrtool report paper`` (:mod:`nrtool.reporting.paper`), one per function.

They take the report's row dictionaries (:mod:`nrtool.reporting.paper_tables`): success rates
and metrics beside the paper's values, the weight-seed spread, the perception-time scatter and
the trajectory comparison (figure basics: :mod:`nrtool.reporting.plots`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.reporting.plots import (
    FEEDBACK_COLORS,
    PAPER_COLOR,
    as_float,
    bar_offset,
    error_lengths,
    feedback_color,
    new_figure,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from nrtool.core.trajectory import Trajectory

__all__ = [
    "paper_metric_panels",
    "paper_success_figure",
    "perception_time_scatter",
    "seed_spread_figure",
    "trajectory_comparison_figure",
]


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
    fig = new_figure((max(5.0, 0.34 * len(cats) * max(1, len(series)) + 2.5), 3.8))
    ax = fig.subplots()
    width = 0.8 / max(1, len(series))
    x = np.arange(len(cats))
    paper_x: list[float] = []
    paper_y: list[float] = []
    for i, sname in enumerate(series):
        vals, lo, hi = [], [], []
        for j, c in enumerate(cats):
            r = next((r for r in rows if str(r[x_key]) == c and str(r[series_key]) == sname), None)
            v = as_float(r["S"]) if r else math.nan
            e = error_lengths(v, r.get("S_ci") if r else None)
            vals.append(v)
            lo.append(e[0])
            hi.append(e[1])
            if r is not None and r.get("paper_S") is not None:
                paper_x.append(j + bar_offset(i, len(series), width))
                paper_y.append(as_float(r["paper_S"]))
        color = FEEDBACK_COLORS.get("none") if sname == "baseline" else feedback_color(sname, i + 1)
        ax.bar(
            x + bar_offset(i, len(series), width),
            vals,
            width,
            yerr=[lo, hi],
            capsize=2,
            label=f"nrtool {sname}",
            color=color,
            alpha=0.85,
        )
    if paper_x:
        ax.scatter(paper_x, paper_y, marker="D", s=22, color=PAPER_COLOR, zorder=3, label="paper")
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
    fig = new_figure((max(5.0, 0.45 * len(cats) * len(series) + 2.0), 2.6 * len(metrics)))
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
                off = j + bar_offset(i, len(series), width)
                v = as_float(r.get(m))
                e = error_lengths(v, r.get(f"{m}_ci"))
                xs.append(off)
                ys.append(v)
                lo.append(e[0])
                hi.append(e[1])
                if r.get(f"paper_{m}") is not None:
                    px.append(off)
                    py.append(as_float(r[f"paper_{m}"]))
            color = "#7f7f7f" if sname == "baseline" else feedback_color(sname or "snn", i + 1)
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
                ax.scatter(px, py, marker="D", s=22, color=PAPER_COLOR, zorder=3)
        if has_paper:
            ax.scatter([], [], marker="D", s=22, color=PAPER_COLOR, label="paper")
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
    fig = new_figure((max(5.0, 0.6 * len(seeds) + 2.5), 3.6))
    ax = fig.subplots()
    x = np.arange(len(seeds))
    vals = [as_float(r["S"]) for r in seeds]
    errs = np.array([error_lengths(v, r.get("S_ci")) for v, r in zip(vals, seeds, strict=True)]).T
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
            [as_float(seeds[i]["paper_S"]) for i in px],
            marker="D",
            s=24,
            color=PAPER_COLOR,
            zorder=3,
            label="paper",
        )
    if mean is not None:
        ax.axhline(
            as_float(mean["S"]),
            color="#1b9e77",
            linestyle="--",
            linewidth=1,
            label=f"nrtool mean {as_float(mean['S']):.1f} %",
        )
        if mean.get("paper_S") is not None:
            p, sd = as_float(mean["paper_S"]), as_float(mean.get("paper_S_std") or 0.0)
            ax.axhspan(
                p - sd,
                p + sd,
                color="#999999",
                alpha=0.25,
                label=f"paper mean ± std {p:.1f} ± {sd:.1f} %",
            )
    if base is not None:
        ax.axhline(
            as_float(base["S"]),
            color="#7f7f7f",
            linestyle=":",
            linewidth=1.2,
            label=f"nrtool baseline {as_float(base['S']):.1f} %",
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
    fig = new_figure((9.0, 3.6))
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


def trajectory_comparison_figure(
    panels: Sequence[tuple[str, Trajectory | None, Trajectory | None]],
) -> Figure:
    """End-effector paths, baseline vs module: per row a top view (x-y) and a side view (x-z).

    Args:
        panels: ``(title, baseline, module)`` per row; each a
            :class:`nrtool.core.trajectory.Trajectory` (``y`` float64 (n, 3) [m], ``obstacle``
            float64 (n, 3) [m] or NaN, ``start``, ``goal``) or None.
    """
    fig = new_figure((8.0, 2.6 * len(panels) + 0.4))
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
