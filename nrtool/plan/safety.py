r"""The two safety-strategy variants (``algorithms.md`` §9.5, flags A24, A25).

A reference point :math:`\hat y_{ref}(t)` is chosen per variant:

* ``"path"`` (variant 1, Tasks 1–3): the closest point of the pre-planned polyline ``Y_ref``
  to y(t) (point-to-segment projection);
* ``"start"`` (variant 2, Task 4): the initial position.

With :math:`d_t = \lVert y(t) - \hat y_{ref}(t)\rVert`, the strategy is *active* when both

* C1: :math:`d_t > \delta_{safety}` — the paper's boxed equation prints "<" but its text says
  "exceeds"; nrtool uses ">" (A24);
* C2: :math:`d_t > d_{t-1}` (moving away; each distance to the nearest point at its own time).

While active, the velocity command is scaled, :math:`v \leftarrow \gamma_v v` (before the speed
saturation), and the φ used for the DMP step is the previously applied φ scaled,
:math:`\varphi_t = \gamma_a \varphi_{t-1}` — the literal reading, which compounds geometrically
and ignores newly decoded vectors while the conditions persist (``phi_mode = "compound"``, A25).
``phi_mode = "scale_decoded"`` applies :math:`\gamma_a` to the fresh decoded φ instead. When
the conditions lapse the freshly decoded φ is used again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from nrtool.core.config import StageConfig

__all__ = [
    "SafetyConfig",
    "SafetyDecision",
    "SafetyState",
    "closest_point_on_polyline",
    "safety_step",
]

Variant = Literal["path", "start"]


class SafetyConfig(StageConfig):
    """Safety-strategy parameters (all unstated in the paper; ``algorithms.md`` §9.5)."""

    enabled: bool = Field(True, description="apply the strategy at all")
    variant: Variant | None = Field(
        None, description="'path' (Tasks 1-3) or 'start' (Task 4); None: chosen by the task"
    )
    delta_path: float = Field(0.20, gt=0, description="δ_safety,1 [m] (variant 1)")
    delta_start: float = Field(0.15, gt=0, description="δ_safety,2 [m] (variant 2)")
    gamma_v_path: float = Field(0.5, ge=0, le=1, description="γ_v,1")
    gamma_a_path: float = Field(0.5, ge=0, le=1, description="γ_a,1")
    gamma_v_start: float = Field(0.5, ge=0, le=1, description="γ_v,2")
    gamma_a_start: float = Field(0.5, ge=0, le=1, description="γ_a,2")
    phi_mode: Literal["compound", "scale_decoded"] = Field(
        "compound", description="A25: scale the previous applied φ or the decoded φ"
    )


@dataclass(frozen=True, slots=True)
class SafetyState:
    """Memory of the strategy.

    Attributes:
        prev_distance: d_{t−1} [m], or None before the first tick.
        prev_phi: float64 (3,), the φ applied at the previous tick.
    """

    prev_distance: float | None
    prev_phi: NDArray[np.float64]

    @staticmethod
    def initial() -> SafetyState:
        """The state before the first tick."""
        return SafetyState(None, np.zeros(3))


@dataclass(frozen=True, slots=True)
class SafetyDecision:
    """Outcome of one tick.

    Attributes:
        active: C1 ∧ C2 held.
        distance: d_t [m].
        phi: float64 (3,), φ to apply this tick.
        v_scale: factor for the velocity command (γ_v or 1).
    """

    active: bool
    distance: float
    phi: NDArray[np.float64]
    v_scale: float


def closest_point_on_polyline(p: ArrayLike, poly: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Project a point onto a polyline (vectorised over segments).

    Args:
        p: float64 (3,), the point [m].
        poly: float64 (n, 3), polyline vertices [m], n ≥ 1.

    Returns:
        ``(closest point float64 (3,), distance [m])``.
    """
    pt = np.asarray(p, dtype=np.float64)
    pts = np.asarray(poly, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] == 0:
        msg = f"polyline must be (n, d) with n >= 1, got {pts.shape}"
        raise ValueError(msg)
    if pts.shape[0] == 1:
        q = pts[0].copy()
        return q, float(np.linalg.norm(pt - q))
    a = pts[:-1]
    ab = pts[1:] - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(len2 > 0, np.einsum("ij,ij->i", pt - a, ab) / len2, 0.0)
    s = np.clip(s, 0.0, 1.0)
    proj = a + s[:, None] * ab
    d = np.linalg.norm(proj - pt, axis=1)
    i = int(np.argmin(d))
    return proj[i].copy(), float(d[i])


def safety_step(
    y: NDArray[np.float64],
    phi_decoded: NDArray[np.float64],
    state: SafetyState,
    cfg: SafetyConfig,
    variant: Variant,
    reference: NDArray[np.float64],
) -> tuple[SafetyDecision, SafetyState]:
    """Evaluate C1 ∧ C2 at one control tick and choose φ and the velocity scale (pure).

    Args:
        y: float64 (3,), EE position y(t) [m].
        phi_decoded: float64 (3,), the newest decoded φ.
        state: previous state.
        cfg: parameters.
        variant: ``"path"`` or ``"start"``.
        reference: float64 (n, 3) polyline ``Y_ref`` (variant path) or (1, 3) start point.

    Returns:
        ``(decision, new_state)``.
    """
    if variant == "path":
        _, d = closest_point_on_polyline(y, reference)
        delta, gv, ga = cfg.delta_path, cfg.gamma_v_path, cfg.gamma_a_path
    else:
        d = float(np.linalg.norm(y - np.asarray(reference, dtype=np.float64).reshape(-1, 3)[0]))
        delta, gv, ga = cfg.delta_start, cfg.gamma_v_start, cfg.gamma_a_start
    active = bool(
        cfg.enabled
        and d > delta  # C1, ">" (A24)
        and state.prev_distance is not None
        and d > state.prev_distance  # C2
    )
    if active:
        base = state.prev_phi if cfg.phi_mode == "compound" else phi_decoded
        phi = ga * np.asarray(base, dtype=np.float64)
        v_scale = gv
    else:
        phi = np.asarray(phi_decoded, dtype=np.float64).copy()
        v_scale = 1.0
    return SafetyDecision(active, d, phi, v_scale), SafetyState(d, phi.copy())
