r"""Trial metrics over a sampled EE trajectory (``algorithms.md`` §10, flag A27; numpy only).

Samples ``(t_k, y_k)``, k = 0 … n−1, at the metrics rate (the control rate by default):

* ``T = t_{n−1} − t_0`` (trigger → termination; 60 s on timeout);
* ``l_Y = Σ_k ‖y_k − y_{k−1}‖₂``;
* ``N_collisions`` = number of rising edges of the per-sample overlap flag, summed over the
  (EE body, obstacle) pairs; a pair overlapping at the first sample counts as one onset. The
  number of overlapping samples and the overlap duration are reported too (A27);
* ``d_G = ‖y_{n−1} − g‖₂``; ``S = 1`` iff ``N_collisions = 0`` and ``d_G < δ_g``;
* ``d_obs_min = min_k ‖y_k − o_k‖₂``, the closest approach of the tool point to the (first)
  obstacle's centre [m]; None without an obstacle. Not in the paper: a margin for ranking
  trials that all succeed (``nrtool tune``'s clearance term), which the collision count
  cannot do. Centre distance, not surface distance: comparable across candidates on the same
  scenario, since the obstacle is the same;
* per-axis velocities ``ẏ`` and accelerations ``ÿ`` by finite differences (first and second),
  their magnitudes, mean/max speed and the time fraction above 0.25 m/s (ISO 10218 reduced
  speed);
* heading change :math:`\zeta_k = \arccos(\mathrm{clip}(v_1\cdot v_2/(\lVert v_1\rVert
  \lVert v_2\rVert), -1, 1))` in degrees with ``v₁ = y_k − y_{k−1}``, ``v₂ = y_{k+1} − y_k``,
  skipping k where either step is shorter than 1e-4 m;
* signed heading rate ``ζ̇_k = (ζ_{k+1} − ζ_k)/(t_{k+1} − t_k)`` [deg/s] over consecutive
  valid samples, and the fraction of ζ̇ in [−2, 2] deg/s.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nrtool.core.registry import Registry
from nrtool.core.trajectory import Trajectory

__all__ = [
    "ISO_REDUCED_SPEED",
    "METRICS",
    "accelerations",
    "closest_approach",
    "collision_onsets",
    "distance_to_goal",
    "execution_time",
    "fraction_above_speed",
    "heading_changes",
    "heading_rates",
    "overlap_duration",
    "overlap_samples",
    "path_length",
    "speeds",
    "success",
    "trial_metrics",
    "velocities",
]

ISO_REDUCED_SPEED = 0.25  # m/s, ISO 10218 "reduced speed" as cited by the paper
HEADING_MIN_STEP = 1e-4  # m; shorter steps have no meaningful direction


def _t(t: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(t, dtype=np.float64)
    if a.ndim != 1:
        msg = f"t must be 1-D seconds, got shape {a.shape}"
        raise ValueError(msg)
    return a


def _y(y: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(y, dtype=np.float64)
    if a.ndim != 2:
        msg = f"y must be (n, d) positions, got shape {a.shape}"
        raise ValueError(msg)
    return a


def execution_time(t: ArrayLike) -> float:
    """``T = t[-1] − t[0]`` [s]; t float64 (n,) seconds."""
    a = _t(t)
    return float(a[-1] - a[0]) if a.size else 0.0


def path_length(y: ArrayLike) -> float:
    """``l_Y`` [m]; y float64 (n, 3) metres."""
    a = _y(y)
    if a.shape[0] < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(a, axis=0), axis=1).sum())


def collision_onsets(overlap: ArrayLike) -> int:
    """Rising edges of the overlap flags, summed over pairs (A27 default).

    Args:
        overlap: bool (n,) or (n, k), per-sample overlap per pair.
    """
    a = np.asarray(overlap, dtype=bool)
    if a.ndim == 1:
        a = a[:, None]
    if a.size == 0:
        return 0
    prev = np.vstack([np.zeros((1, a.shape[1]), dtype=bool), a[:-1]])
    return int(np.count_nonzero(a & ~prev))


def overlap_samples(overlap: ArrayLike) -> int:
    """Number of (sample, pair) entries in contact (the A27 alternative); bool (n,[k])."""
    return int(np.count_nonzero(np.asarray(overlap, dtype=bool)))


def overlap_duration(t: ArrayLike, overlap: ArrayLike) -> float:
    """Time with any pair overlapping [s]: each overlapping sample counts until the next one.

    Args:
        t: float64 (n,) seconds.
        overlap: bool (n,) or (n, k).
    """
    ta = _t(t)
    a: NDArray[np.bool_] = np.asarray(overlap, dtype=bool)
    if a.ndim == 2:
        a = np.any(a, axis=1) if a.shape[1] else np.zeros(a.shape[0], dtype=bool)
    if ta.size < 2:
        return 0.0
    return float(np.diff(ta)[a[:-1]].sum())


def distance_to_goal(y: ArrayLike, goal: ArrayLike) -> float:
    """``d_G = ‖y[-1] − g‖`` [m]; y (n, 3), goal (3,) metres."""
    a = _y(y)
    return float(np.linalg.norm(a[-1] - np.asarray(goal, dtype=np.float64)))


def closest_approach(y: ArrayLike, obstacle: ArrayLike) -> float | None:
    """min_k ‖y_k − o_k‖₂ [m] over the samples with a finite obstacle centre; None if none.

    Args:
        y: float64 (n, 3), EE positions [m].
        obstacle: float64 (n, 3), obstacle centre per sample [m] (NaN rows: no obstacle).
    """
    d = np.linalg.norm(_y(y) - np.asarray(obstacle, dtype=np.float64).reshape(-1, 3), axis=1)
    d = d[np.isfinite(d)]
    return float(d.min()) if d.size else None


def success(n_collisions: int, d_g: float, delta_g: float = 0.03) -> bool:
    """``S``: no collisions and ``d_G < δ_g``."""
    return bool(n_collisions == 0 and d_g < delta_g)


def velocities(t: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """Per-axis finite-difference velocities, float64 (n−1, 3) [m/s]."""
    ta, ya = _t(t), _y(y)
    if ya.shape[0] < 2:
        return np.zeros((0, ya.shape[1]))
    return np.diff(ya, axis=0) / np.diff(ta)[:, None]


def accelerations(t: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """Per-axis second differences, float64 (n−2, 3) [m/s²] (velocity at interval midpoints)."""
    ta = _t(t)
    v = velocities(ta, y)
    if v.shape[0] < 2:
        return np.zeros((0, v.shape[1]))
    tm = 0.5 * (ta[1:] + ta[:-1])
    return np.diff(v, axis=0) / np.diff(tm)[:, None]


def speeds(t: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """Speed per interval, float64 (n−1,) [m/s]."""
    out: NDArray[np.float64] = np.linalg.norm(velocities(t, y), axis=1)
    return out


def fraction_above_speed(t: ArrayLike, y: ArrayLike, limit: float = ISO_REDUCED_SPEED) -> float:
    """Fraction of the trial time spent faster than ``limit`` [m/s] (time-weighted)."""
    ta = _t(t)
    s = speeds(ta, y)
    if s.size == 0:
        return 0.0
    dt = np.diff(ta)
    return float(dt[s > limit].sum() / dt.sum())


def heading_changes(
    t: ArrayLike, y: ArrayLike, min_step: float = HEADING_MIN_STEP
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Direction change ζ at interior samples with both adjacent steps ≥ ``min_step``.

    Args:
        t: float64 (n,) seconds.
        y: float64 (n, 3) metres.
        min_step: skip threshold [m].

    Returns:
        ``(t_k, ζ_k)``: float64 (m,) times [s] and angles [deg] of the valid samples.
    """
    ta, ya = _t(t), _y(y)
    if ya.shape[0] < 3:
        return np.zeros(0), np.zeros(0)
    v1 = ya[1:-1] - ya[:-2]
    v2 = ya[2:] - ya[1:-1]
    n1 = np.linalg.norm(v1, axis=1)
    n2 = np.linalg.norm(v2, axis=1)
    ok = (n1 >= min_step) & (n2 >= min_step)
    cos = np.einsum("ij,ij->i", v1[ok], v2[ok]) / (n1[ok] * n2[ok])
    zeta = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return ta[1:-1][ok], zeta


def heading_rates(
    t: ArrayLike, y: ArrayLike, min_step: float = HEADING_MIN_STEP
) -> NDArray[np.float64]:
    """Signed heading rate ζ̇ [deg/s] between consecutive valid ζ samples, float64 (m−1,)."""
    tk, zeta = heading_changes(t, y, min_step)
    if zeta.size < 2:
        return np.zeros(0)
    return np.diff(zeta) / np.diff(tk)


def _stats(a: NDArray[np.float64], prefix: str) -> dict[str, float]:
    if a.size == 0:
        return {f"{prefix}_mean": 0.0, f"{prefix}_max": 0.0}
    return {f"{prefix}_mean": float(a.mean()), f"{prefix}_max": float(a.max())}


def trial_metrics(
    traj: Trajectory,
    *,
    delta_g: float = 0.03,
    speed_limit: float = ISO_REDUCED_SPEED,
    heading_band: float = 2.0,
) -> dict[str, Any]:
    """All §10 metrics of one trial as a JSON-ready dict (scalars only).

    Args:
        traj: the trial.
        delta_g: goal tolerance for S [m].
        speed_limit: speed threshold of ``frac_above_speed`` [m/s].
        heading_band: half-width of the ζ̇ band [deg/s].
    """
    t, y = traj.t, traj.y
    n_col = collision_onsets(traj.overlap)
    d_g = distance_to_goal(y, traj.goal)
    v = velocities(t, y)
    a = accelerations(t, y)
    s = np.linalg.norm(v, axis=1)
    _, zeta = heading_changes(t, y)
    zdot = heading_rates(t, y)
    out: dict[str, Any] = {
        "T": execution_time(t),
        "l_Y": path_length(y),
        "N_collisions": n_col,
        "overlap_samples": overlap_samples(traj.overlap),
        "overlap_duration_s": overlap_duration(t, traj.overlap),
        "d_G": d_g,
        "d_obs_min": closest_approach(y, traj.obstacle),
        "S": int(success(n_col, d_g, delta_g)),
        "reason": traj.reason,
        "n_samples": len(traj),
        "speed_mean": float(s.mean()) if s.size else 0.0,
        "speed_max": float(s.max()) if s.size else 0.0,
        "frac_above_speed": fraction_above_speed(t, y, speed_limit),
        "speed_limit": speed_limit,
        "acc_mean": float(np.linalg.norm(a, axis=1).mean()) if a.size else 0.0,
        "acc_max": float(np.linalg.norm(a, axis=1).max()) if a.size else 0.0,
        "zeta_mean_deg": float(zeta.mean()) if zeta.size else 0.0,
        "zeta_max_deg": float(zeta.max()) if zeta.size else 0.0,
        "zeta_dot_abs_mean_deg_s": float(np.abs(zdot).mean()) if zdot.size else 0.0,
        "zeta_dot_frac_in_band": (
            float(np.mean(np.abs(zdot) <= heading_band)) if zdot.size else 1.0
        ),
        "safety_active_frac": float(np.mean(traj.safety_active)),
    }
    for i, ax in enumerate("xyz"):
        out.update(_stats(np.abs(v[:, i]), f"vel_{ax}_abs"))
        out.update(_stats(np.abs(a[:, i]), f"acc_{ax}_abs"))
    return out


MetricFn = Callable[[Trajectory], float]

METRICS: Registry[MetricFn] = Registry("metric", group="nrtool.metrics")
METRICS.add("T", lambda tr: execution_time(tr.t))
METRICS.add("l_Y", lambda tr: path_length(tr.y))
METRICS.add("N_collisions", lambda tr: float(collision_onsets(tr.overlap)))
METRICS.add("overlap_samples", lambda tr: float(overlap_samples(tr.overlap)))
METRICS.add("overlap_duration", lambda tr: overlap_duration(tr.t, tr.overlap))
METRICS.add("d_G", lambda tr: distance_to_goal(tr.y, tr.goal))
METRICS.add(
    "S",
    lambda tr: float(success(collision_onsets(tr.overlap), distance_to_goal(tr.y, tr.goal))),
)
METRICS.add("speed_mean", lambda tr: float(np.mean(speeds(tr.t, tr.y))) if len(tr) > 1 else 0.0)
METRICS.add("speed_max", lambda tr: float(np.max(speeds(tr.t, tr.y))) if len(tr) > 1 else 0.0)
METRICS.add("frac_above_speed", lambda tr: fraction_above_speed(tr.t, tr.y))
METRICS.add(
    "zeta_dot_frac_in_band",
    lambda tr: float(np.mean(np.abs(z) <= 2.0)) if (z := heading_rates(tr.t, tr.y)).size else 1.0,
)
