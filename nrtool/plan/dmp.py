r"""Discrete DMP with pydmps ``DMPs_discrete`` semantics (own implementation).

Implements ``algorithms.md`` §9.1 (flags A20, A21 are handled in :mod:`nrtool.plan.motion`).

Notation (per dimension d of the EE position, τ the time scale, dt the integration step):

* canonical system: :math:`x \leftarrow x - a_x x\,\mathrm{dt}\,\tau`, :math:`x_0 = 1`;
* basis functions :math:`\psi_i(x) = \exp(-h_i (x - c_i)^2)` with centres
  :math:`c_i = \exp(-a_x\,\mathrm{linspace}(0, 1, n_{bfs})_i)` and widths
  :math:`h_i = n_{bfs}^{1.5} / c_i / a_x`;
* forcing term :math:`f = x\,(g - y_0)\,\sum_i \psi_i w_i / \sum_i \psi_i`;
* transformation system (pydmps 0.2, the paper's equation with the additive term φ):

  .. math::
      \ddot y = \tau\,[a_y (b_y (g - y) - \dot y/\tau) + f] + \varphi,\qquad
      \dot y \leftarrow \dot y + \ddot y\,\tau\,\mathrm{dt},\qquad
      y \leftarrow y + \dot y\,\mathrm{dt}

  (semi-implicit Euler: the new velocity is used). At τ = 1 this is
  :math:`\ddot y = a_y(b_y(g - y) - \dot y) + f + \varphi`, identical in pydmps 0.2 and HEAD.

Defaults are pydmps': dt = 0.01, a_y = 25, b_y = a_y/4, a_x = 1 (so x(1 s) ≈ 0.37), τ = 1,
w = 0 (the paper keeps the shape fixed, flag A20; ``n_bfs`` = 50 is then unused). As in pydmps,
a goal closer than 1e-4 to the start in some dimension is moved by +1e-4 there (Task 4 offsets
all three). A :class:`~nrtool.plan.protocols.CouplingTerm` may be passed to :meth:`Dmp.step`;
its acceleration is added like φ (movement_primitives' coupling API).

References: studywolf/pydmps (0.2 = 2383b6b; HEAD cdc1ef1), dfki-ric/movement_primitives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from nrtool.core.config import StageConfig
from nrtool.plan.protocols import CouplingTerm

__all__ = ["Dmp", "DmpConfig", "DmpState"]

_GOAL_OFFSET = 1e-4  # pydmps check_offset: keeps the forcing term's (g - y0) non-zero


class DmpConfig(StageConfig):
    """DMP parameters (pydmps defaults, ``algorithms.md`` §11.3)."""

    dt: float = Field(0.01, gt=0, description="integration step [s of DMP time]")
    ay: float = Field(25.0, gt=0, description="spring-damper gain α_y")
    by: float | None = Field(None, gt=0, description="β_y; None gives α_y/4 (critical damping)")
    ax: float = Field(1.0, gt=0, description="canonical-system decay α_x")
    tau: float = Field(1.0, gt=0, description="time scale τ")
    n_bfs: int = Field(50, ge=1, description="number of basis functions (unused while w = 0)")
    run_time: float = Field(1.0, gt=0, description="nominal run time [s]; imitation grid length")
    yref_tol: float = Field(1e-3, gt=0, description="Y_ref rollout stops within this of g [m]")
    yref_max_steps: int = Field(1000, ge=1, description="Y_ref rollout step cap")

    @property
    def by_value(self) -> float:
        """β_y with the α_y/4 default resolved."""
        return self.ay / 4.0 if self.by is None else self.by


@dataclass(frozen=True, slots=True)
class DmpState:
    """Integrator state (read-only copies).

    Attributes:
        x: canonical phase (1 at the start).
        y: float64 (3,), position [m].
        dy: float64 (3,), velocity [m per DMP second].
        ddy: float64 (3,), last acceleration.
        n_steps: number of steps taken since reset.
    """

    x: float
    y: NDArray[np.float64]
    dy: NDArray[np.float64]
    ddy: NDArray[np.float64]
    n_steps: int


def _vec3(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.ndim != 1 or a.size == 0 or not bool(np.all(np.isfinite(a))):
        msg = f"{name} must be a finite 1-D vector, got {v!r}"
        raise ValueError(msg)
    return a.copy()


class Dmp:
    """A multi-dimensional discrete DMP (one transformation system per dimension).

    Args:
        y0: float64 (n_dims,), start position [m].
        goal: float64 (n_dims,), goal position [m]; dimensions within 1e-4 of ``y0`` are
            offset by +1e-4 (pydmps ``check_offset``).
        config: parameters.
        w: float64 (n_dims, n_bfs) basis weights; None gives zeros (straight line).
    """

    def __init__(
        self,
        y0: ArrayLike,
        goal: ArrayLike,
        config: DmpConfig | None = None,
        w: ArrayLike | None = None,
    ) -> None:
        self.config = config or DmpConfig()
        cfg = self.config
        self.y0 = _vec3(y0, "y0")
        self.goal = _vec3(goal, "goal")
        if self.goal.shape != self.y0.shape:
            msg = f"goal has {self.goal.size} dims, y0 has {self.y0.size}"
            raise ValueError(msg)
        self.n_dims = self.y0.size
        self._check_offset()
        self.c = np.exp(-cfg.ax * np.linspace(0.0, cfg.run_time, cfg.n_bfs))
        self.h = np.ones(cfg.n_bfs) * cfg.n_bfs**1.5 / self.c / cfg.ax
        if w is None:
            self.w = np.zeros((self.n_dims, cfg.n_bfs))
        else:
            wa = np.asarray(w, dtype=np.float64)
            if wa.shape != (self.n_dims, cfg.n_bfs):
                msg = f"w must have shape ({self.n_dims}, {cfg.n_bfs}), got {wa.shape}"
                raise ValueError(msg)
            self.w = wa.copy()
        self.reset()

    # -- construction helpers -------------------------------------------------------------

    def _check_offset(self) -> None:
        close = np.abs(self.y0 - self.goal) < _GOAL_OFFSET
        self.goal = np.where(close, self.goal + _GOAL_OFFSET, self.goal)

    @classmethod
    def from_demo(cls, y_des: ArrayLike, config: DmpConfig | None = None) -> Dmp:
        """Build a DMP whose weights imitate a demonstration (pydmps ``imitate_path``).

        Args:
            y_des: float64 (n_dims, T) or (T,) demonstration, uniformly spaced in time over
                ``run_time``; ``y0`` is the first sample and ``g`` the last.
            config: parameters.
        """
        cfg = config or DmpConfig()
        demo = np.atleast_2d(np.asarray(y_des, dtype=np.float64))
        if demo.shape[1] < 2:
            msg = f"demonstration needs at least 2 samples, got shape {demo.shape}"
            raise ValueError(msg)
        dmp = cls(demo[:, 0], demo[:, -1], cfg)
        dmp.imitate_path(demo)
        return dmp

    def imitate_path(self, y_des: ArrayLike) -> NDArray[np.float64]:
        """Fit the weights to a demonstration (pydmps semantics, HEAD derivatives).

        The demonstration is linearly resampled to ``run_time/dt`` points; derivatives use
        ``np.gradient``; ``f_target = ÿ_d − a_y(b_y(g − y_d) − ẏ_d)``; weights by locally
        weighted regression ``w_i = Σ x ψ_i f / Σ x² ψ_i``, divided by ``(g − y0)`` where
        ``|g − y0| > 1e-5``. Resets the state.

        Args:
            y_des: float64 (n_dims, T) demonstration.

        Returns:
            The new weights, float64 (n_dims, n_bfs).
        """
        cfg = self.config
        demo = np.atleast_2d(np.asarray(y_des, dtype=np.float64))
        if demo.shape[0] != self.n_dims:
            msg = f"demonstration has {demo.shape[0]} dims, the DMP {self.n_dims}"
            raise ValueError(msg)
        self.y0 = demo[:, 0].copy()
        self.goal = demo[:, -1].copy()
        self._check_offset()
        n_t = round(cfg.run_time / cfg.dt)
        src = np.linspace(0.0, cfg.run_time, demo.shape[1])
        dst = np.linspace(0.0, cfg.run_time, n_t)
        yd = np.stack([np.interp(dst, src, row) for row in demo])
        dyd = np.gradient(yd, cfg.dt, axis=1)
        ddyd = np.gradient(dyd, cfg.dt, axis=1)
        by = cfg.by_value
        f_target = ddyd - cfg.ay * (by * (self.goal[:, None] - yd) - dyd)
        x_track = self._canonical_rollout(n_t)
        psi = self._psi(x_track)  # (T, n_bfs)
        k = self.goal - self.y0
        num = np.einsum("t,tb,dt->db", x_track, psi, f_target)
        den = np.einsum("t,tb->b", x_track**2, psi)
        with np.errstate(divide="ignore", invalid="ignore"):
            w = num / den[None, :]
            w = np.where(np.abs(k)[:, None] > 1e-5, w / k[:, None], w)
        self.w = np.nan_to_num(w)
        self.reset()
        return np.asarray(self.w, np.float64).copy()

    def _canonical_rollout(self, n: int) -> NDArray[np.float64]:
        cfg = self.config
        # x_k = (1 - a_x dt τ)^k, recorded before each step as pydmps' rollout does.
        return np.power(1.0 - cfg.ax * cfg.dt * cfg.tau, np.arange(n, dtype=np.float64))

    def _psi(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        out: NDArray[np.float64] = np.exp(
            -self.h[None, :] * (np.asarray(x)[:, None] - self.c[None, :]) ** 2
        )
        return out

    # -- integration ----------------------------------------------------------------------

    def reset(self) -> None:
        """Return to the start: x = 1, y = y0, ẏ = ÿ = 0."""
        self.x = 1.0
        self.y = self.y0.copy()
        self.dy = np.zeros(self.n_dims)
        self.ddy = np.zeros(self.n_dims)
        self.n_steps = 0

    @property
    def state(self) -> DmpState:
        """A read-only snapshot of the integrator state."""
        return DmpState(self.x, self.y.copy(), self.dy.copy(), self.ddy.copy(), self.n_steps)

    def step(
        self,
        external_force: ArrayLike | None = None,
        *,
        tau: float | None = None,
        error: float = 0.0,
        coupling: CouplingTerm | None = None,
    ) -> NDArray[np.float64]:
        """Advance one step and return the new position.

        Args:
            external_force: float64 (n_dims,) φ, added to ÿ after the spring term; None = 0.
            tau: time scale (default ``config.tau``).
            error: pydmps error coupling: the step is slowed by ``1/(1 + error)``.
            coupling: optional coupling term; its ``cdd`` is added to ÿ and ``cd`` to ẏ.

        Returns:
            float64 (n_dims,), the new position y (a copy).
        """
        cfg = self.config
        t = cfg.tau if tau is None else float(tau)
        ec = 1.0 / (1.0 + error)
        self.x += -cfg.ax * self.x * ec * t * cfg.dt
        psi = np.exp(-self.h * (self.x - self.c) ** 2)
        s = float(psi.sum())
        front = self.x * (self.goal - self.y0)
        f = front * (self.w @ psi) / s if s > 0 else np.zeros(self.n_dims)
        by = cfg.by_value
        ddy = (cfg.ay * (by * (self.goal - self.y) - self.dy / t) + f) * t
        if external_force is not None:
            phi = np.asarray(external_force, dtype=np.float64)
            if phi.shape != (self.n_dims,):
                msg = f"external_force must have shape ({self.n_dims},), got {phi.shape}"
                raise ValueError(msg)
            ddy = ddy + phi
        cd = np.zeros(self.n_dims)
        if coupling is not None:
            cd_c, cdd_c = coupling.coupling(self.y.copy(), self.dy.copy())
            ddy = ddy + np.asarray(cdd_c, dtype=np.float64)
            cd = np.asarray(cd_c, dtype=np.float64)
        self.ddy = ddy
        self.dy = self.dy + ddy * t * cfg.dt * ec
        self.y = self.y + (self.dy + cd) * cfg.dt * ec
        self.n_steps += 1
        return self.y.copy()

    def rollout_reference(self) -> NDArray[np.float64]:
        """Pre-planned trajectory ``Y_ref`` (``algorithms.md`` §9.1).

        A copy of this DMP (same y0, g, w, parameters) is stepped with φ = 0 until
        ``‖y − g‖ < yref_tol`` or ``yref_max_steps`` steps. The start is included.

        Returns:
            float64 (n_points, n_dims) polyline [m].
        """
        cfg = self.config
        twin = Dmp(self.y0, self.goal, cfg, self.w)
        twin.goal = self.goal.copy()  # keep the already-offset goal exactly
        twin.reset()
        pts = [twin.y.copy()]
        for _ in range(cfg.yref_max_steps):
            pts.append(twin.step())
            if float(np.linalg.norm(twin.y - twin.goal)) < cfg.yref_tol:
                break
        return np.asarray(pts)
