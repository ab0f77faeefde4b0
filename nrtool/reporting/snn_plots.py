"""Figures of ``nrtool snn --plot`` (no pyplot global state; basics: :mod:`nrtool.reporting.plots`).

* :func:`raster_figure`: output spike raster with the t_act line and spike counts per output
  neuron, neurons indexed row-major on a shared y axis (the paper's Appendix F panels);
* :func:`potential_field_figure`: activation map, obstacle points, −∇U arrows and the mean vector
  (the paper's potential-field figure);
* :func:`compute_time_figure`: compute time per presentation against input events;
* :func:`phi_figure`: φ̃ (u, v) per presentation.

Every function returns a :class:`matplotlib.figure.Figure` (:func:`nrtool.reporting.plots
.new_figure`), so it works headless; :func:`save` writes it through a temporary name.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from nrtool.reporting.plots import new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "compute_time_figure",
    "phi_figure",
    "potential_field_figure",
    "raster_figure",
    "save",
]


def save(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` (format from the suffix, PNG without one), atomically.

    Raises:
        WriterError: the file cannot be written (names ``path``; an existing one is kept).
    """
    p = Path(path)
    return save_figure(fig, p, dpi=dpi, fmt=p.suffix.lstrip(".") or "png")


def raster_figure(
    raster: NDArray[np.bool_],
    dt_ms: float,
    t_act_ms: float | None = None,
    title: str = "",
) -> Figure:
    """Spike trains (left) and spike counts (right) of every output neuron.

    Args:
        raster: bool (T, C, H, W) or (T, H, W) output spikes of one presentation.
        dt_ms: step in ms.
        t_act_ms: the obstacle-point threshold time ``t_act·T_sim`` (drawn as a yellow line).
        title: figure title.
    """
    r = np.asarray(raster, np.bool_)
    if r.ndim == 3:
        r = r[:, None]
    t_, c, h, w = r.shape
    flat = r.transpose(0, 2, 3, 1).reshape(t_, h * w * c)  # row-major neuron index
    fig = new_figure((8.0, 6.0))
    ax, axc = fig.subplots(1, 2, sharey=True, width_ratios=[3, 1])
    steps, neurons = np.nonzero(flat)
    ax.scatter((steps + 1) * dt_ms, neurons, s=30, marker="|", color="black", linewidths=1.2)
    if t_act_ms is not None:
        ax.axvline(t_act_ms, color="gold", lw=2, label=f"t_act = {t_act_ms:g} ms")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlim(0, t_ * dt_ms + dt_ms)
    ax.set_ylim(h * w * c - 0.5, -0.5)
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("output neuron (row-major index)")
    counts = flat.sum(axis=0)
    axc.barh(np.arange(h * w * c), counts, height=1.0, color="tab:blue")
    axc.set_xlabel("spike count")
    if title:
        fig.suptitle(title)
    return fig


def potential_field_figure(
    activation: NDArray[np.float32],
    mask: NDArray[np.bool_],
    grad_r: NDArray[np.float64],
    grad_c: NDArray[np.float64],
    phi_img: NDArray[np.float64],
    title: str = "",
) -> Figure:
    """Activation map with obstacle points (red), −∇U arrows (black) and φ̃ (blue).

    Args:
        activation: float (H, W) activation map.
        mask: bool (H, W) obstacle points.
        grad_r: float (H, W) ∂U/∂r.
        grad_c: float (H, W) ∂U/∂c.
        phi_img: (2,) the mean vector (u, v), drawn from the grid centre.
        title: figure title.
    """
    a = np.asarray(activation, np.float64)
    h, w = a.shape
    fig = new_figure((7.0, 5.5))
    ax = fig.subplots()
    im = ax.imshow(a, cmap="gray", vmin=0.0, vmax=1.0, origin="upper")
    fig.colorbar(im, ax=ax, label="activation", shrink=0.8)
    rr, cc = np.nonzero(np.asarray(mask))
    ax.scatter(cc, rr, s=60, facecolors="none", edgecolors="red", lw=1.5, label="obstacle points")
    gy, gx = -np.asarray(grad_r), -np.asarray(grad_c)
    mag = np.hypot(gx, gy)
    scale = float(mag.max()) if mag.size and float(mag.max()) > 0 else 1.0
    yy, xx = np.mgrid[0:h, 0:w]
    # Image axes: +row points down, so v (= +row) is drawn as is with an inverted y axis.
    ax.quiver(xx, yy, gx / scale, gy / scale, color="black", angles="xy", scale_units="xy",
              scale=1.5, width=0.003)  # fmt: skip
    phi = np.asarray(phi_img, np.float64)
    n = float(np.linalg.norm(phi))
    if n > 0:
        d = phi / n * min(w, h) * 0.4
        ax.annotate(
            "", xy=((w - 1) / 2 + d[0], (h - 1) / 2 + d[1]), xytext=((w - 1) / 2, (h - 1) / 2),
            arrowprops={"color": "tab:blue", "width": 3, "headwidth": 10},
        )  # fmt: skip
    ax.set_title(title or f"φ̃ = ({phi[0]:.3g}, {phi[1]:.3g})")
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    if rr.size:
        ax.legend(loc="lower right", fontsize=8)
    return fig


def compute_time_figure(
    n_events: NDArray[np.int64], compute_ms: NDArray[np.float64], title: str = ""
) -> Figure:
    """Compute time per presentation against the number of input events (scatter)."""
    fig = new_figure((6.0, 4.0))
    ax = fig.subplots()
    ax.scatter(np.asarray(n_events), np.asarray(compute_ms), s=12)
    ax.set_xlabel("input events per presentation (event pixels of the SNN input image)")
    ax.set_ylabel("compute time [ms]")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.set_title(title or "SNN compute time vs input events")
    return fig


def phi_figure(t_s: NDArray[np.float64], phi_img: NDArray[np.float64], title: str = "") -> Figure:
    """φ̃ components u (right) and v (down) per presentation."""
    fig = new_figure((7.0, 3.5))
    ax = fig.subplots()
    p = np.asarray(phi_img, np.float64).reshape(-1, 2)
    ax.plot(t_s, p[:, 0], ".-", label="u (image right)")
    ax.plot(t_s, p[:, 1], ".-", label="v (image down)")
    ax.axhline(0, color="gray", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("φ̃ (clipped, averaged)")
    ax.legend(fontsize=8)
    ax.set_title(title or "avoidance vector per SNN output")
    return fig
