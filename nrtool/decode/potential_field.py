r"""Stage O: obstacle points → potential field → avoidance vector φ (``algorithms.md`` §8).

Grid points are :math:`x = (r, c)`, integer cells of the output grid (13×18), never mapped back to
pixels. For each obstacle point :math:`o`, :math:`p_o(x) = \max(\lVert x - o\rVert_2, p_{min})`
(Flag A13) and

* paper form (default, Flag A14): :math:`U_o = \frac{\eta}{2}(1/p_o - 1/p_0)` if :math:`p_o \le p_0`
  else 0;
* Khatib/Park form: :math:`U_o = \frac{\eta}{2}(1/p_o - 1/p_0)^2` if :math:`p_o \le p_0` else 0;

:math:`U = \sum_o w_o U_o` (:math:`w_o = 1`, or the activation with ``weight_by_activation``).

Mean vector (§8.2): ``grad = "numeric"`` takes ``numpy.gradient`` (unit spacing, central in the
interior, one-sided at the borders, ``edge_order = 1``); ``grad = "analytic"`` sums the
per-obstacle analytic gradients (excluding cells inside the clamp, where the potential is flat).
Then :math:`\tilde\phi_{img} = C_\delta\,(-\overline{\partial U/\partial c},
-\overline{\partial U/\partial r}) = (u, v)`, the mean over **all** cells; C_δ is a
multiplicative gain (Flag A15). Because a discrete gradient telescopes,
:math:`\sum_j g_j = \tfrac32 (U_{n-1} - U_0) - \tfrac12 (U_{n-2} - U_1)` per axis: φ̃ depends only on
the two outermost rows/columns, so a centred obstacle gives φ̃ ≈ 0 (inherent to the method) and a
right-hand obstacle pushes left.

Then (§8.3): clip each decoded vector by its norm to ``phi_max`` (Flag A16; ``element``
optional), keep the last ``n_phi`` clipped vectors (zeros included, so φ decays when the obstacle
leaves; at start-up the mean is over the vectors available) and average them (Flag A17), and map
to the end effector with ``T_cam→ee = [[0, 0], [−1, 0], [0, −1]]`` (Flag A18): φ = (0, −u, −v), so
an obstacle on the image's right moves the end effector to the image's left (+y).

:func:`pf_step` is the functional core (history in, history out); :class:`AvoidanceDecoder` is a
stateful wrapper whose :meth:`~AvoidanceDecoder.update` a planner can call, or whose
:meth:`~AvoidanceDecoder.coupling` it can use as a DMP coupling term (acceleration φ).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from nrtool.decode.config import PotentialFieldConfig

__all__ = [
    "AvoidanceDecoder",
    "AvoidanceStep",
    "PFResult",
    "clip_phi",
    "mean_negative_gradient",
    "pf_step",
    "potential",
    "potential_field",
    "to_end_effector",
]


class PFResult(NamedTuple):
    """The field of one obstacle mask.

    Attributes:
        U: float64 (H, W) potential.
        grad_r: float64 (H, W) ∂U/∂r (rows, downward).
        grad_c: float64 (H, W) ∂U/∂c (columns, rightward).
        phi_img: float64 (2,) ``(u, v)`` = C_δ·(−mean ∂U/∂c, −mean ∂U/∂r), before clipping.
    """

    U: NDArray[np.float64]
    grad_r: NDArray[np.float64]
    grad_c: NDArray[np.float64]
    phi_img: NDArray[np.float64]


def _points(mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    return np.argwhere(np.asarray(mask, np.bool_)).astype(np.float64)


def _distances(shape: tuple[int, int], pts: NDArray[np.float64]) -> NDArray[np.float64]:
    rr, cc = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    grid = np.stack([rr.ravel(), cc.ravel()], axis=1).astype(np.float64)  # (N, 2)
    diff = grid[:, None, :] - pts[None, :, :]  # (N, n, 2)
    return diff


def potential(
    mask: NDArray[np.bool_],
    cfg: PotentialFieldConfig,
    weight: NDArray[np.float32] | None = None,
) -> NDArray[np.float64]:
    """Return the summed potential U, float64 (H, W).

    Args:
        mask: bool (H, W) obstacle points.
        cfg: field parameters.
        weight: float (H, W) per-point multiplier of η, or None for 1.
    """
    m = np.asarray(mask, np.bool_)
    pts = _points(m)
    if len(pts) == 0:
        return np.zeros(m.shape, np.float64)
    diff = _distances(m.shape, pts)
    p = np.maximum(np.sqrt((diff**2).sum(axis=2)), cfg.p_min)  # (N, n)
    inner = np.where(p <= cfg.p0, 1.0 / p - 1.0 / cfg.p0, 0.0)
    if cfg.form == "khatib":
        inner = inner**2
    w = np.ones(len(pts)) if weight is None else np.asarray(weight, np.float64)[m]
    u = 0.5 * cfg.eta * (inner * w[None, :]).sum(axis=1)
    return np.asarray(u.reshape(m.shape), np.float64)


def _analytic_gradient(
    mask: NDArray[np.bool_], cfg: PotentialFieldConfig, weight: NDArray[np.float32] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    m = np.asarray(mask, np.bool_)
    pts = _points(m)
    if len(pts) == 0:
        z = np.zeros(m.shape, np.float64)
        return z, z.copy()
    diff = _distances(m.shape, pts)  # x − o
    d = np.sqrt((diff**2).sum(axis=2))
    live = (d >= cfg.p_min) & (d <= cfg.p0) & (d > 0)
    ds = np.where(live, d, 1.0)
    if cfg.form == "paper":
        # ∇ (η/2)(1/p − 1/p0) = −(η/2) / p² · (x − o)/p
        mag = np.where(live, -0.5 * cfg.eta / ds**3, 0.0)
    else:
        # ∇ (η/2)(1/p − 1/p0)² = −η (1/p − 1/p0) / p² · (x − o)/p
        mag = np.where(live, -cfg.eta * (1.0 / ds - 1.0 / cfg.p0) / ds**3, 0.0)
    w = np.ones(len(pts)) if weight is None else np.asarray(weight, np.float64)[m]
    g = (mag[:, :, None] * diff * w[None, :, None]).sum(axis=1)  # (N, 2)
    return g[:, 0].reshape(m.shape), g[:, 1].reshape(m.shape)


def potential_field(
    mask: NDArray[np.bool_],
    cfg: PotentialFieldConfig,
    weight: NDArray[np.float32] | None = None,
) -> PFResult:
    """Compute U, its gradient and the raw mean vector φ̃_img for one obstacle mask.

    Args:
        mask: bool (H, W) obstacle points (H, W ≥ 2).
        cfg: field parameters.
        weight: optional float (H, W) per-point η multiplier.
    """
    U = potential(mask, cfg, weight)
    if cfg.grad == "numeric":
        grads = np.gradient(U, edge_order=1)
        g_r, g_c = np.asarray(grads[0], np.float64), np.asarray(grads[1], np.float64)
    else:
        g_r, g_c = _analytic_gradient(mask, cfg, weight)
    phi = mean_negative_gradient(g_r, g_c, cfg.c_delta)
    return PFResult(U, np.asarray(g_r, np.float64), np.asarray(g_c, np.float64), phi)


def mean_negative_gradient(
    grad_r: NDArray[np.float64], grad_c: NDArray[np.float64], c_delta: float
) -> NDArray[np.float64]:
    """Return ``C_δ · (−mean ∂U/∂c, −mean ∂U/∂r)`` = (u, v), float64 (2,)."""
    return np.array([-float(np.mean(grad_c)), -float(np.mean(grad_r))], np.float64) * c_delta


def clip_phi(phi: NDArray[np.float64], phi_max: float, mode: str = "norm") -> NDArray[np.float64]:
    """Clip a decoded vector by its norm (default) or element-wise to ``phi_max``."""
    v = np.asarray(phi, np.float64)
    if mode == "element":
        return np.clip(v, -phi_max, phi_max)
    n = float(np.linalg.norm(v))
    return v * min(1.0, phi_max / n) if n > 0 else v.copy()


def to_end_effector(
    phi_img: NDArray[np.float64], t_cam_ee: tuple[tuple[float, float], ...]
) -> NDArray[np.float64]:
    """Map image-plane ``(u, v)`` to the end effector's ``(x, y, z)`` with the 3×2 matrix."""
    return np.asarray(t_cam_ee, np.float64) @ np.asarray(phi_img, np.float64)


@dataclass(frozen=True, slots=True)
class AvoidanceStep:
    """One decoded avoidance vector.

    Attributes:
        phi_img_raw: float64 (2,) (u, v) before clipping.
        phi_img_clipped: float64 (2,) after clipping.
        phi_img_avg: float64 (2,) history average.
        phi_ee: float64 (3,) in the end-effector frame (x, y, z).
        field: the potential field it came from.
    """

    phi_img_raw: NDArray[np.float64]
    phi_img_clipped: NDArray[np.float64]
    phi_img_avg: NDArray[np.float64]
    phi_ee: NDArray[np.float64]
    field: PFResult


def pf_step(
    mask: NDArray[np.bool_],
    history: tuple[NDArray[np.float64], ...],
    cfg: PotentialFieldConfig,
    weight: NDArray[np.float32] | None = None,
) -> tuple[AvoidanceStep, tuple[NDArray[np.float64], ...]]:
    """Decode one obstacle mask into φ (pure).

    Args:
        mask: bool (H, W) obstacle points.
        history: the last clipped vectors, oldest first (at most ``n_phi − 1`` are used).
        cfg: field parameters.
        weight: optional per-point η multipliers.

    Returns:
        The step and the new history (at most ``n_phi`` vectors, newest last).
    """
    field = potential_field(mask, cfg, weight)
    clipped = clip_phi(field.phi_img, cfg.phi_max, cfg.clip)
    hist = (*history, clipped)[-cfg.n_phi :]
    avg = np.mean(np.stack(hist), axis=0)
    phi_ee = to_end_effector(avg, cfg.t_cam_ee)
    return AvoidanceStep(field.phi_img, clipped, avg, phi_ee, field), hist


class AvoidanceDecoder:
    """Stateful wrapper of :func:`pf_step`: keeps the φ history between SNN outputs.

    Args:
        cfg: field parameters.
    """

    def __init__(self, cfg: PotentialFieldConfig | None = None) -> None:
        self.cfg = cfg or PotentialFieldConfig()
        self.history: tuple[NDArray[np.float64], ...] = ()
        self.phi_ee: NDArray[np.float64] = np.zeros(3)

    def reset(self) -> None:
        """Forget the history (φ = 0)."""
        self.history = ()
        self.phi_ee = np.zeros(3)

    def update(
        self, mask: NDArray[np.bool_], weight: NDArray[np.float32] | None = None
    ) -> AvoidanceStep:
        """Decode a new obstacle mask; the newest φ is kept in :attr:`phi_ee`."""
        step, self.history = pf_step(mask, self.history, self.cfg, weight)
        self.phi_ee = step.phi_ee
        return step

    def coupling(
        self, y: NDArray[np.float64], yd: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """DMP coupling-term form ``(cd, cdd)``: zero velocity coupling, acceleration φ.

        Args:
            y: float64 (3,) position in m (unused: φ comes from the image).
            yd: float64 (3,) velocity in m/s (unused).
        """
        return np.zeros_like(np.asarray(y, np.float64)), self.phi_ee.copy()
