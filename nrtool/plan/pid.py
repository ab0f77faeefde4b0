r"""Cartesian PID velocity controller (``algorithms.md`` §9.3, flag A23).

Per axis, with error :math:`e_k = y_{target} - y_k` and control period Δt:

.. math:: v_k = K_p e_k + K_i I_k + K_d D_k, \qquad I_k = I_{k-1} + e_k \Delta t

The derivative term ``D`` has three forms (``derivative``):

* ``"per_cycle"`` (default): :math:`D_k = e_k - e_{k-1}`, no division by Δt. On an ideal
  velocity plant the error recursion is
  :math:`e_{k+1} = (1 - \Delta t K_p - \Delta t K_d) e_k + \Delta t K_d e_{k-1}`; the root
  product is −Δt K_d. ``algorithms.md`` §9.3 quotes only Δt K_d < 1 (f_ctrl > 10 Hz); the Jury
  test adds Δt < 2/(K_p + 2K_d), so with K_p = 5, K_d = 10 an *ideal* plant needs
  f_ctrl > 12.5 Hz (the lagged plant of §9.4 still works at 10 Hz), see :func:`error_roots`.
  It reproduces the paper's timings (T ≈ 6.3–7.0 s for a 0.65 m reach).
* ``"rate"`` (textbook): :math:`D_k = (e_k - e_{k-1})/\Delta t`. Root product −K_d = −10:
  unstable at every loop rate on an ideal plant (A23).
* ``"measurement_rate"``: :math:`D_k = -\dot y_k` (measured EE velocity; no derivative kick).

The previous error starts at 0 (the usual simple-PID initialisation; the first target is the
first DMP waypoint, a few mm away, so the first kick is small). No anti-windup; the integral is
not reset at waypoint changes. Speed saturation ``‖v‖ ≤ v_max`` is applied by the motion loop
after the safety scaling.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from nrtool.core.config import StageConfig

__all__ = ["Pid", "PidConfig", "PidState", "error_roots", "pid_step", "saturate"]

Derivative = Literal["per_cycle", "rate", "measurement_rate"]


class PidConfig(StageConfig):
    """PID gains and form (simulation defaults: 5, 0, 10)."""

    kp: float = Field(5.0, ge=0, description="proportional gain [1/s]")
    ki: float = Field(0.0, ge=0, description="integral gain [1/s²]")
    kd: float = Field(10.0, ge=0, description="derivative gain")
    derivative: Derivative = Field("per_cycle", description="derivative form (flag A23)")
    v_max: float = Field(0.5, gt=0, description="linear speed limit [m/s] (ros_kortex twist limit)")


@dataclass(frozen=True, slots=True)
class PidState:
    """PID memory.

    Attributes:
        integral: float64 (3,), Σ e·Δt [m·s].
        prev_error: float64 (3,), e_{k−1} [m].
    """

    integral: NDArray[np.float64]
    prev_error: NDArray[np.float64]

    @staticmethod
    def zeros(n: int = 3) -> PidState:
        """The initial state."""
        return PidState(np.zeros(n), np.zeros(n))


def pid_step(
    error: NDArray[np.float64],
    state: PidState,
    cfg: PidConfig,
    dt: float,
    measured_velocity: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], PidState]:
    """One controller update (pure).

    Args:
        error: float64 (3,), y_target − y [m].
        state: previous state.
        cfg: gains.
        dt: control period [s].
        measured_velocity: float64 (3,) EE velocity [m/s]; required for ``measurement_rate``.

    Returns:
        ``(v, new_state)`` with v float64 (3,) [m/s], not saturated.
    """
    integral = state.integral + error * dt
    if cfg.derivative == "per_cycle":
        d = error - state.prev_error
    elif cfg.derivative == "rate":
        d = (error - state.prev_error) / dt
    else:
        if measured_velocity is None:
            msg = "derivative='measurement_rate' needs the measured velocity"
            raise ValueError(msg)
        d = -np.asarray(measured_velocity, dtype=np.float64)
    v = cfg.kp * error + cfg.ki * integral + cfg.kd * d
    return v, PidState(integral, error.copy())


class Pid:
    """Stateful wrapper over :func:`pid_step`.

    Args:
        config: gains.
        dt: control period [s].
    """

    def __init__(self, config: PidConfig | None = None, dt: float = 0.05) -> None:
        self.config = config or PidConfig()
        self.dt = float(dt)
        self.state = PidState.zeros()

    def reset(self) -> None:
        """Zero the integral and the previous error."""
        self.state = PidState.zeros()

    def __call__(
        self, error: ArrayLike, measured_velocity: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Return the (unsaturated) velocity command [m/s], float64 (3,)."""
        e = np.asarray(error, dtype=np.float64)
        mv = None if measured_velocity is None else np.asarray(measured_velocity, dtype=np.float64)
        v, self.state = pid_step(e, self.state, self.config, self.dt, mv)
        return v


def saturate(v: NDArray[np.float64], v_max: float) -> NDArray[np.float64]:
    """Scale ``v`` (float64 (3,) m/s) down to norm ``v_max`` if it is faster."""
    n = float(np.linalg.norm(v))
    return v * (v_max / n) if n > v_max else v


def error_roots(kp: float, kd: float, dt: float, derivative: Derivative) -> NDArray[np.complex128]:
    """Roots of the error recursion of a PD loop on an ideal velocity plant (A23).

    With ``y_{k+1} = y_k + Δt v_k`` and a fixed target, ``e_{k+1} = e_k − Δt v_k``:

    * ``per_cycle``: ``e_{k+1} = (1 − ΔtK_p − ΔtK_d) e_k + ΔtK_d e_{k−1}``;
    * ``rate``: ``e_{k+1} = (1 − ΔtK_p − K_d) e_k + K_d e_{k−1}``;
    * ``measurement_rate``: with the measured velocity one period old (``ẏ_k = v_{k−1}``),
      ``v_k = K_p e_k − K_d v_{k−1}``; the roots are the eigenvalues of the (e, v) recursion.

    Returns:
        complex128 (2,) roots; the loop is stable iff all have modulus < 1.
    """
    if derivative == "per_cycle":
        a1, a2 = 1.0 - dt * kp - dt * kd, dt * kd
        return np.roots([1.0, -a1, -a2]).astype(np.complex128)
    if derivative == "rate":
        a1, a2 = 1.0 - dt * kp - kd, kd
        return np.roots([1.0, -a1, -a2]).astype(np.complex128)
    # State (e_k, v_{k-1}): v_k = kp e_k - kd v_{k-1}; e_{k+1} = e_k - dt v_k.
    m = np.array([[1.0 - dt * kp, dt * kd], [kp, -kd]])
    return np.linalg.eigvals(m).astype(np.complex128)
