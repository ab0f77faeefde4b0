"""Figure basics of nrtool (a new figure, saving, colours) and the ``compare-methods`` figures.

Figures are built with :class:`matplotlib.figure.Figure` directly (:func:`new_figure`), never
through pyplot: no global figure registry and no GUI backend, whatever ``MPLBACKEND`` says (PNG
goes through Agg). :func:`save_figure` writes one through a temporary name. The figure
functions live by report: the ``compare_*`` figures here are those of ``nrtool
compare-methods`` (:mod:`nrtool.experiments.compare`: agreement metrics per method, event
counts per interval, the pairwise agreement heatmaps and a grid of example event images);
:mod:`nrtool.reporting.run_plots` has those of ``nrtool report plot``,
:mod:`nrtool.reporting.paper_plots` those of ``nrtool report paper`` and
:mod:`nrtool.reporting.snn_plots` those of ``nrtool snn --plot``.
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

from nrtool.core.atomic import atomic_path

__all__ = [
    "AGREEMENT_KEYS",
    "FEEDBACK_COLORS",
    "PAPER_COLOR",
    "as_float",
    "bar_offset",
    "compare_agreement_bars",
    "compare_event_counts",
    "compare_example_images",
    "compare_pairwise_heatmap",
    "error_lengths",
    "feedback_color",
    "new_figure",
    "save_figure",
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

#: Colour of each feedback mode (others: the default cycle).
FEEDBACK_COLORS = {
    "snn": "#1b9e77",
    "raw-events": "#d95f02",
    "random-events": "#7570b3",
    "none": "#7f7f7f",
}

#: Colour of the paper's values (diamonds, bands).
PAPER_COLOR = "#222222"


def new_figure(figsize: tuple[float, float]) -> Figure:
    """An empty figure of ``figsize`` inches with the constrained layout (no pyplot)."""
    return Figure(figsize=figsize, layout="constrained")


def feedback_color(name: str, i: int) -> str:
    """The colour of feedback ``name``, else the ``i``-th of matplotlib's default cycle."""
    return FEEDBACK_COLORS.get(name, f"C{i % 10}")


def as_float(v: Any) -> float:
    """``float(v)``, NaN for None and for what is not a number."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def error_lengths(value: float, ci: Any) -> tuple[float, float]:
    """Error-bar lengths below/above ``value`` for the interval ``ci`` (0 where unknown; ≥ 0)."""
    if not ci or not math.isfinite(value):
        return 0.0, 0.0
    lo, hi = as_float(ci[0]), as_float(ci[1])
    return (
        max(0.0, value - lo) if math.isfinite(lo) else 0.0,
        max(0.0, hi - value) if math.isfinite(hi) else 0.0,
    )


def bar_offset(i: int, n: int, width: float) -> float:
    """X offset of the ``i``-th of ``n`` bars of ``width`` grouped around a category's centre."""
    return (i - (n - 1) / 2) * width


def save_figure(fig: Figure, path: str | Path, dpi: int = 110, fmt: str = "png") -> Path:
    """Write ``fig`` to ``path`` (``fmt``, PNG by default) through a temporary name.

    Raises:
        WriterError: the file cannot be written (names ``path``; an existing one is kept).
    """
    p = Path(path)
    with atomic_path(p, keep_suffix=True) as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt)
    return p


def compare_agreement_bars(summary: Mapping[str, Any]) -> Figure:
    """Grouped bars of the agreement metrics of every method against the reference.

    Without a reference the figure shows each method's event rate instead.

    Args:
        summary: the ``summary.json`` object of a comparison.
    """
    methods = summary["methods"]
    names = list(methods)
    fig = new_figure((max(5.0, 1.2 * len(names) + 2.5), 3.6))
    ax = fig.subplots()
    if all(methods[m].get("agreement") is None for m in names):
        rates = [as_float(methods[m]["totals"]["events_per_s"]) for m in names]
        ax.bar(names, rates, color="#4d4d4d")
        ax.set_ylabel("events / s")
        ax.set_title("emulated event rate (no reference)")
        return fig
    k = len(AGREEMENT_KEYS)
    width = 0.8 / k
    x = np.arange(len(names))
    for i, (key, label) in enumerate(AGREEMENT_KEYS):
        vals = [as_float(methods[m]["agreement"].get(key)) for m in names]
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
    fig = new_figure((6.4, 3.6))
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
    fig = new_figure((2.0 + 1.3 * k, 1.2 + 0.65 * k))
    axes = fig.subplots(1, 2)
    for ax, key, title, vmin in ((axes[0], "iou", "IoU", 0.0), (axes[1], "corr", "corr.", -1.0)):
        m = np.array([[as_float(v) for v in row] for row in pairwise[key]], dtype=np.float64)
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
    fig = new_figure((cols * w * scale + 0.4, rows * h * scale + 0.6))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, (name, img) in zip(axes.ravel(), panels, strict=False):
        ax.imshow(img, cmap=_LABEL_CMAP, vmin=-1, vmax=1, interpolation="nearest")
        ax.set_title(f"{name} ({int(np.count_nonzero(img))} px)", fontsize=8)
    fig.suptitle(f"interval {interval}: ON red, OFF blue", fontsize=9)
    return fig
