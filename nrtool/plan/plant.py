r"""Offline end-effector plant for runs without pybullet (``algorithms.md`` §9.4).

The EE velocity follows the command through a first-order lag and the position integrates it:

.. math:: \tau_a \dot v = v_{cmd} - v, \qquad \dot y = v

integrated with ``substeps`` explicit (semi-implicit) Euler sub-steps per control tick
(default τ_a = 0.1 s, 10 sub-steps). ``ideal = True`` (τ_a = 0) makes ``v = v_cmd`` over the
whole tick. The model is a calibration choice standing in for Gazebo + kortex_driver (§11.4).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field

from nrtool.core.config import StageConfig

__all__ = ["LagPlant", "PlantConfig"]


class PlantConfig(StageConfig):
    """First-order-lag plant parameters."""

    tau_a: float = Field(0.1, ge=0, description="actuator lag τ_a [s]")
    substeps: int = Field(10, ge=1, description="integration sub-steps per control tick")
    ideal: bool = Field(False, description="v = v_cmd exactly (τ_a = 0)")


class LagPlant:
    """A point EE with first-order velocity lag.

    Args:
        y0: float64 (3,), start position [m].
        config: parameters.
    """

    def __init__(self, y0: ArrayLike, config: PlantConfig | None = None) -> None:
        self.config = config or PlantConfig()
        self.y = np.asarray(y0, dtype=np.float64).reshape(3).copy()
        self.v = np.zeros(3)

    def step(self, v_cmd: ArrayLike, dt: float) -> NDArray[np.float64]:
        """Advance one control period with the command held.

        Args:
            v_cmd: float64 (3,), commanded linear velocity [m/s].
            dt: control period [s].

        Returns:
            float64 (3,), the new position [m] (a copy).
        """
        cmd = np.asarray(v_cmd, dtype=np.float64).reshape(3)
        cfg = self.config
        if cfg.ideal or cfg.tau_a == 0.0:
            self.v = cmd.copy()
            self.y = self.y + cmd * dt
            return self.y.copy()
        h = dt / cfg.substeps
        a = h / cfg.tau_a
        for _ in range(cfg.substeps):
            self.v = self.v + (cmd - self.v) * a
            self.y = self.y + self.v * h
        return self.y.copy()
