"""Stage F: first-spike-time decoding (``algorithms.md`` §7, Flag A12).

For output neuron (i, j): ``k* = min{k : s_k(i, j) = 1}`` over the current presentation's steps,
``FST = (k* + 1)·dt`` in ms (``+∞`` when it never spikes), the activation
``a = (T_sim − FST + dt)/T_sim ∈ (0, 1]`` (0 when silent; earlier spikes give higher
activation), and the obstacle points ``O = {FST ≤ t_act · T_sim}``. With several output channels
the FST map is the minimum over channels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["ObstacleMap", "activation_map", "first_spike_times", "obstacle_points"]


@dataclass(frozen=True, slots=True)
class ObstacleMap:
    """A decoder's output on the output grid (H, W), 13×18 by default.

    Attributes:
        activation: float32 (H, W) activation in [0, 1].
        fst_ms: float32 (H, W) first-spike times in ms, ``inf`` for silent cells (and for the
            decoders that do not use spike times).
        mask: bool (H, W) obstacle points.
        weight: float32 (H, W) per-point multiplier of η (1 unless ``weight_by_activation``).
    """

    activation: NDArray[np.float32]
    fst_ms: NDArray[np.float32]
    mask: NDArray[np.bool_]
    weight: NDArray[np.float32]

    @property
    def n_points(self) -> int:
        """Number of obstacle points."""
        return int(np.count_nonzero(self.mask))


def first_spike_times(raster: NDArray[np.bool_], dt_ms: float) -> NDArray[np.float32]:
    """Return FSTs in ms from a raster.

    Args:
        raster: bool (T, C, H, W) or (T, H, W) output spikes of one presentation.
        dt_ms: step in ms.

    Returns:
        float32 (H, W): ``(k* + 1)·dt``, ``inf`` where the neuron is silent (min over channels).
    """
    r = np.asarray(raster, np.bool_)
    if r.ndim == 3:
        r = r[:, None]
    if r.ndim != 4:
        msg = f"raster must be (T, C, H, W) or (T, H, W), got shape {r.shape}"
        raise ValueError(msg)
    any_c = r.any(axis=1)  # (T, H, W): min over channels of the first spike = first of any
    fired = any_c.any(axis=0)
    k = np.argmax(any_c, axis=0)
    return np.where(fired, (k + 1) * dt_ms, np.inf).astype(np.float32)


def activation_map(
    fst_ms: NDArray[np.float32], t_sim_ms: float, dt_ms: float
) -> NDArray[np.float32]:
    """Return ``(T_sim − FST + dt)/T_sim`` for spiking cells and 0 for silent ones, float32."""
    f = np.asarray(fst_ms, np.float64)
    a = np.where(np.isfinite(f), (t_sim_ms - f + dt_ms) / t_sim_ms, 0.0)
    return a.astype(np.float32)


def obstacle_points(
    fst_ms: NDArray[np.float32], t_act: float, t_sim_ms: float
) -> NDArray[np.bool_]:
    """Return the bool obstacle mask ``FST ≤ t_act · T_sim`` (silent cells never qualify)."""
    return np.asarray(fst_ms) <= t_act * t_sim_ms
