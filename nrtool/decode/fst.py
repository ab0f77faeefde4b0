"""Stage F: first-spike-time decoding (``algorithms.md`` §7, Flag A12).

For output neuron (i, j): ``k* = min{k : s_k(i, j) = 1}`` over the current presentation's steps,
``FST = (k* + 1)·dt`` in ms (``+∞`` when it never spikes), the activation
``a = (T_sim − FST + dt)/T_sim ∈ (0, 1]`` (0 when silent; earlier spikes give higher
activation), and the obstacle points ``O = {FST ≤ t_act · T_sim}``. With several output channels
the FST map is the minimum over channels.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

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
    t_, c_, h, w = (int(x) for x in r.shape)
    out = np.empty((h, w), np.float32)
    if t_ > 0 and h * w > 0:
        # One compiled pass (the decoder runs once per presentation; at 13×18 cells a
        # numpy formulation costs more in call overhead than in arithmetic).
        _kernels().first_spike(
            np.ascontiguousarray(r).reshape(t_, c_, h * w), float(dt_ms), out.reshape(-1)
        )
        return out
    any_c = r.any(axis=1)  # empty: keep numpy's behaviour (argmax of no steps raises)
    k = np.argmax(any_c, axis=0)
    return np.where(any_c.any(axis=0), (k + 1) * dt_ms, np.inf).astype(np.float32)


def activation_map(
    fst_ms: NDArray[np.float32], t_sim_ms: float, dt_ms: float
) -> NDArray[np.float32]:
    """Return ``(T_sim − FST + dt)/T_sim`` for spiking cells and 0 for silent ones, float32.

    The arithmetic is float64 (the FST converted exactly), rounded once to float32.
    """
    f = np.asarray(fst_ms)
    if f.dtype in (np.float32, np.float64) and f.size > 0:
        out = np.empty(f.shape, np.float32)
        _kernels().activation(
            np.ascontiguousarray(f).reshape(-1), float(t_sim_ms), float(dt_ms), out.reshape(-1)
        )
        return out
    f = np.asarray(f, np.float64)
    a = np.where(np.isfinite(f), (t_sim_ms - f + dt_ms) / t_sim_ms, 0.0)
    return a.astype(np.float32)


def _first_spike_py(r: NDArray[np.bool_], dt_ms: float, out: NDArray[np.float32]) -> None:
    """Kernel of :func:`first_spike_times`: r bool (T, C, N) C-contiguous, out float32 (N,)."""
    t_, c_, n = r.shape
    first = np.full(n, t_, np.int32)
    for t in range(t_ - 1, -1, -1):  # backwards: the last write is the earliest step
        for c in range(c_):
            rt = r[t, c]
            for j in range(n):  # a select, not a branch: it vectorises
                first[j] = np.int32(t) if rt[j] else first[j]
    for j in range(n):
        k = first[j]
        # (k + 1)·dt in float64, rounded once: what numpy's int64 · float then astype gives
        out[j] = np.float32((k + 1) * dt_ms) if k < t_ else np.float32(np.inf)


def _activation_py(
    f: NDArray[np.floating], t_sim_ms: float, dt_ms: float, out: NDArray[np.float32]
) -> None:
    """Kernel of :func:`activation_map`: f float (N,), out float32 (N,)."""
    for i in range(f.shape[0]):
        x = np.float64(f[i])
        out[i] = np.float32((t_sim_ms - x + dt_ms) / t_sim_ms) if np.isfinite(x) else 0.0


@functools.cache
def _kernels() -> Any:
    """Compile (or load from numba's cache) the two kernels on first use.

    numba is imported here, not with the module: ``nrtool.decode`` stays light to import
    (design.md §2.3); the decoders run after the SNN, which has loaded numba already.
    """
    import numba

    jit = numba.njit(cache=True, nogil=True)
    return SimpleNamespace(first_spike=jit(_first_spike_py), activation=jit(_activation_py))


def obstacle_points(
    fst_ms: NDArray[np.float32], t_act: float, t_sim_ms: float
) -> NDArray[np.bool_]:
    """Return the bool obstacle mask ``FST ≤ t_act · T_sim`` (silent cells never qualify)."""
    return np.asarray(fst_ms) <= t_act * t_sim_ms
