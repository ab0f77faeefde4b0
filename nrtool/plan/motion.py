r"""Waypoint-following motion loop, workspace clip and termination (``algorithms.md`` §9.2, §9.6).

The DMP is a waypoint generator advanced in *waypoint time*: each control tick (default 20 Hz)

1. reads y(t);
2. checks termination — success candidate ``‖y − g‖ < δ_g`` (Task 4, flag A26: only once the
   obstacle's scripted motion has finished), else the 60 s timeout;
3. takes the newest decoded φ and applies the safety strategy (§9.5, :mod:`nrtool.plan.safety`);
4. with ``tol = δ_obs`` while avoidance is active (‖φ‖ > 0, flag A22) and ``δ_y`` otherwise,
   advances the DMP by **at most one** step when ``‖y − y_tgt‖ < tol`` and clips the new target
   to the workspace box ``[δ⁻, δ⁺]`` (the DMP's own state is left untouched unless
   ``clip_writeback``, flag A21);
5. computes ``e = y_tgt − y`` → PID (§9.3) → safety velocity scale → speed saturation → command.

The first target is the start position, so the first tick always advances the DMP.
:func:`simulate_offline` closes this loop over the first-order-lag plant of
:mod:`nrtool.plan.plant` and returns a :class:`~nrtool.core.trajectory.Trajectory`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, field_validator

from nrtool.core.config import StageConfig
from nrtool.core.trajectory import Trajectory
from nrtool.plan.dmp import Dmp, DmpConfig
from nrtool.plan.pid import PidConfig, PidState, pid_step, saturate
from nrtool.plan.plant import LagPlant, PlantConfig
from nrtool.plan.safety import SafetyConfig, SafetyState, Variant, safety_step

__all__ = [
    "MotionConfig",
    "MotionLoop",
    "TickOutput",
    "simulate_offline",
]

_INF3 = (math.inf, math.inf, math.inf)
_NINF3 = (-math.inf, -math.inf, -math.inf)


class MotionConfig(StageConfig):
    """Motion-loop parameters (``algorithms.md`` §9, §11)."""

    f_ctrl: float = Field(20.0, gt=0, description="motion-loop rate [Hz]")
    delta_y: float = Field(0.01, gt=0, description="position reaching tolerance δ_y [m]")
    delta_obs: float = Field(0.02, gt=0, description="reaching tolerance during avoidance [m]")
    delta_g: float = Field(0.03, gt=0, description="goal tolerance δ_g [m]")
    timeout_s: float = Field(60.0, gt=0, description="trial timeout [s]")
    workspace_lo: tuple[float, float, float] = Field(_NINF3, description="δ⁻_pos [m]")
    workspace_hi: tuple[float, float, float] = Field(_INF3, description="δ⁺_pos [m]")
    clip_writeback: bool = Field(False, description="write the clipped target back (A21)")
    dmp: DmpConfig = Field(default_factory=DmpConfig)
    pid: PidConfig = Field(default_factory=PidConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)

    @field_validator("workspace_hi")
    @classmethod
    def _hi_above_lo(
        cls, v: tuple[float, float, float], info: object
    ) -> tuple[float, float, float]:
        data = getattr(info, "data", {})
        lo = data.get("workspace_lo", _NINF3)
        if any(h < lo_i for h, lo_i in zip(v, lo, strict=True)):
            msg = f"workspace_hi {v} must be >= workspace_lo {lo} in every axis"
            raise ValueError(msg)
        return v

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.f_ctrl


@dataclass(frozen=True, slots=True)
class TickOutput:
    """Result of one control tick.

    Attributes:
        v_cmd: float64 (3,), velocity command [m/s] (0 when ``done``).
        y_target: float64 (3,), current waypoint [m].
        phi: float64 (3,), φ applied this tick.
        safety_active: C1 ∧ C2 held.
        stepped: the DMP advanced this tick.
        done: the trial terminates at this sample.
        reason: ``"goal"`` / ``"timeout"`` when done, else ``""``.
    """

    v_cmd: NDArray[np.float64]
    y_target: NDArray[np.float64]
    phi: NDArray[np.float64]
    safety_active: bool
    stepped: bool
    done: bool
    reason: str


class MotionLoop:
    """The §9.2 loop around a DMP, a PID and the safety strategy (explicit state inside).

    Args:
        config: parameters.
        start: float64 (3,), EE start position y0 [m].
        goal: float64 (3,), task goal g [m].
        variant: safety reference: ``"path"`` (Tasks 1–3) or ``"start"`` (Task 4); the
            config's ``safety.variant`` wins when set.
        dmp_weights: optional float64 (3, n_bfs) basis weights (None: straight line).
    """

    def __init__(
        self,
        config: MotionConfig,
        start: ArrayLike,
        goal: ArrayLike,
        *,
        variant: Variant = "path",
        dmp_weights: ArrayLike | None = None,
    ) -> None:
        self.config = config
        self.start = np.asarray(start, dtype=np.float64).reshape(3).copy()
        self.goal = np.asarray(goal, dtype=np.float64).reshape(3).copy()
        self.variant: Variant = config.safety.variant or variant
        self.dmp = Dmp(self.start, self.goal, config.dmp, dmp_weights)
        self.y_ref = (
            self.dmp.rollout_reference() if self.variant == "path" else self.start[None, :].copy()
        )
        self._lo = np.asarray(config.workspace_lo, dtype=np.float64)
        self._hi = np.asarray(config.workspace_hi, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Restart from y0 (DMP, PID, safety memory, target)."""
        self.dmp.reset()
        self.pid_state = PidState.zeros()
        self.safety_state = SafetyState.initial()
        self.y_target = self.start.copy()

    def clip_workspace(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Clip a target to the workspace box, float64 (3,) [m]."""
        return np.minimum(self._hi, np.maximum(self._lo, p))

    def tick(
        self,
        t_s: float,
        y: ArrayLike,
        phi_decoded: ArrayLike | None = None,
        *,
        ydot: ArrayLike | None = None,
        obstacle_done: bool = True,
    ) -> TickOutput:
        """Run one control tick.

        Args:
            t_s: time since the trigger [s].
            y: float64 (3,), measured EE position [m].
            phi_decoded: float64 (3,), newest decoded φ (None = 0).
            ydot: float64 (3,), measured EE velocity [m/s] (``measurement_rate`` PID only).
            obstacle_done: the obstacle's scripted motion has finished (Task 4 rule, A26).

        Returns:
            The tick's command and bookkeeping.
        """
        cfg = self.config
        yv = np.asarray(y, dtype=np.float64).reshape(3)
        zero = np.zeros(3)
        # 2. termination
        reason = ""
        if obstacle_done and float(np.linalg.norm(yv - self.goal)) < cfg.delta_g:
            reason = "goal"
        elif t_s >= cfg.timeout_s - 1e-9:
            reason = "timeout"
        phi_in = zero if phi_decoded is None else np.asarray(phi_decoded, dtype=np.float64)
        if reason:
            return TickOutput(zero, self.y_target.copy(), zero, False, False, True, reason)
        # 3. φ and the safety strategy
        decision, self.safety_state = safety_step(
            yv, phi_in, self.safety_state, cfg.safety, self.variant, self.y_ref
        )
        phi = decision.phi
        # 4. waypoint advance
        tol = cfg.delta_obs if float(np.linalg.norm(phi)) > 0.0 else cfg.delta_y
        stepped = False
        if float(np.linalg.norm(yv - self.y_target)) < tol:
            raw = self.dmp.step(external_force=phi)
            clipped = self.clip_workspace(raw)
            if cfg.clip_writeback and not np.array_equal(clipped, raw):
                # Write the clipped position back and stop pushing into the bound.
                self.dmp.dy = np.where(clipped != raw, 0.0, self.dmp.dy)
                self.dmp.y = clipped.copy()
            self.y_target = clipped
            stepped = True
        # 5. PID → safety scale → saturation
        e = self.y_target - yv
        yd = None if ydot is None else np.asarray(ydot, dtype=np.float64)
        v, self.pid_state = pid_step(e, self.pid_state, cfg.pid, cfg.dt, yd)
        v = saturate(v * decision.v_scale, cfg.pid.v_max)
        return TickOutput(v, self.y_target.copy(), phi.copy(), decision.active, stepped, False, "")


PhiFunction = Callable[[float, NDArray[np.float64]], ArrayLike]


def simulate_offline(
    start: ArrayLike,
    goal: ArrayLike,
    config: MotionConfig | None = None,
    plant: PlantConfig | None = None,
    *,
    phi_fn: PhiFunction | None = None,
    variant: Variant = "path",
    obstacle_done_s: float = 0.0,
    dmp_weights: ArrayLike | None = None,
) -> Trajectory:
    """Close the motion loop over the offline first-order-lag plant.

    Args:
        start: float64 (3,), y0 [m].
        goal: float64 (3,), g [m].
        config: motion parameters.
        plant: plant parameters.
        phi_fn: ``phi_fn(t_s, y) → φ`` (float64 (3,)) giving the decoded φ each tick; None = 0.
        variant: safety variant (Task 4: ``"start"``).
        obstacle_done_s: time at which the scripted obstacle motion ends (A26) [s].
        dmp_weights: optional DMP weights.

    Returns:
        The trajectory, sampled at the control rate.
    """
    cfg = config or MotionConfig()
    loop = MotionLoop(cfg, start, goal, variant=variant, dmp_weights=dmp_weights)
    lag = LagPlant(loop.start, plant)
    dt = cfg.dt
    rows_t: list[float] = []
    rows: dict[str, list[NDArray[np.float64]]] = {
        k: [] for k in ("y", "y_target", "v_cmd", "phi", "phi_decoded")
    }
    active: list[bool] = []
    reason = "timeout"
    k = 0
    while True:
        t = k * dt
        y = lag.y.copy()
        phi_dec = np.zeros(3) if phi_fn is None else np.asarray(phi_fn(t, y), dtype=np.float64)
        out = loop.tick(t, y, phi_dec, ydot=lag.v, obstacle_done=t >= obstacle_done_s)
        rows_t.append(t)
        rows["y"].append(y)
        rows["y_target"].append(out.y_target)
        rows["v_cmd"].append(out.v_cmd)
        rows["phi"].append(out.phi)
        rows["phi_decoded"].append(phi_dec)
        active.append(out.safety_active)
        if out.done:
            reason = out.reason
            break
        lag.step(out.v_cmd, dt)
        k += 1
    n = len(rows_t)
    return Trajectory(
        t=np.asarray(rows_t),
        y=np.asarray(rows["y"]),
        y_target=np.asarray(rows["y_target"]),
        v_cmd=np.asarray(rows["v_cmd"]),
        phi=np.asarray(rows["phi"]),
        phi_decoded=np.asarray(rows["phi_decoded"]),
        safety_active=np.asarray(active, dtype=bool),
        overlap=np.zeros((n, 0), dtype=bool),
        q=np.zeros((n, 0)),
        obstacle=np.full((n, 3), np.nan),
        start=loop.start,
        goal=loop.goal,
        reason=reason,
        meta={"plant": "offline-lag", "f_ctrl": cfg.f_ctrl},
    )
