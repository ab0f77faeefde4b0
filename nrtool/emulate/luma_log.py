"""M4 — the "Salvatore" luminance-log method (``algorithms.md`` §2.5).

``Y = 0.299 R + 0.587 G + 0.114 B`` (float64, after BGR → RGB), ``D = ln(max(Y_cur, ε)) −
ln(max(Y_prev, ε))`` with ε = 1e-6; ON ⇔ ``D > θ``, OFF ⇔ ``D < −θ``. Single channel, float θ
(no uint8 quirk), default θ = 0.25 (the reference function's own default; callers must set it,
the node's θ = 60 would never fire).

**Decision** (quirk of the reference): ``ln(0) = −∞`` at black pixels gave ±∞ and NaN with
runtime warnings; the ε guard keeps the event semantics (any change from or to pure black
exceeds every reasonable θ) without NaNs. The fast kernel decides by the luma ratio and only
takes logarithms near the decision boundary, which gives the same decisions as the formula.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.emulate import _kernels as kern
from nrtool.emulate import _kernels_luma as kmeth
from nrtool.emulate import reference as ref
from nrtool.emulate.base import (
    Capabilities,
    EmulatorConfig,
    ThetaRange,
    check_factors,
    check_frame,
    polarity_labels,
)

__all__ = ["LumaState", "M4Config", "M4LumaLog"]


class M4Config(EmulatorConfig):
    """M4 options: θ = 0.25 ln units, log guard ε = 1e-6."""

    theta: float = Field(default=0.25, ge=0.0)
    eps: float = Field(default=1e-6, gt=0.0)


class LumaState(NamedTuple):
    """M4 state.

    Attributes:
        prev: uint8, shape (H, W, 3), the previous BGR frame (read only near the boundary).
        luma: float32, shape (H·W,), its integer lumas ``299 R + 587 G + 114 B``.
        shape: the frame shape (H, W, 3).
    """

    prev: NDArray[np.uint8]
    luma: NDArray[np.float32]
    shape: tuple[int, ...]


class M4LumaLog:
    """M4: luma log difference (see the module docstring)."""

    name: ClassVar[str] = "m4"
    emits_first: ClassVar[bool] = False
    Config: ClassVar[type[M4Config]] = M4Config
    capabilities: ClassVar[Capabilities] = Capabilities(
        description='luma log difference, ε-guarded ("Salvatore")',
        theta=ThetaRange(1e-3, 5.0, integer=False, unit="ln units"),
        frame_policy="pairwise",
        pooled=True,
        bench_goal_ms=0.5,
        reference=ref.pair_reference(ref.m4_pair),
    )

    def __init__(self, config: M4Config | None = None, rng: Any = None) -> None:
        self.config = M4Config() if config is None else config
        self.on_val, self.off_val = polarity_labels(self.config)
        self.masks = kern.pool_masks(self.on_val, self.off_val)

    def init_state(self, first_frame: NDArray[np.uint8], t_us: int = 0) -> LumaState:
        """Return the state holding the first frame and its luma."""
        f = check_frame(first_frame)
        luma = np.empty(f.shape[0] * f.shape[1], np.float32)
        kmeth.luma1000(f.reshape(-1), luma)
        return LumaState(f, luma, f.shape)

    def step(
        self, frame: NDArray[np.uint8], state: LumaState, t_us: int = 0
    ) -> tuple[NDArray[np.int8], LumaState]:
        """Return the event image int8 (H, W) of ``state.prev → frame`` and the new state."""
        return self.step_pooled(frame, state, (1, 1), t_us)

    def step_pooled(
        self, frame: NDArray[np.uint8], state: LumaState, factors: tuple[int, int], t_us: int = 0
    ) -> tuple[NDArray[np.int8], LumaState]:
        """Return the event image OR-pooled by ``factors = (fy, fx)`` and the new state."""
        f = check_frame(frame, state.shape)
        h, w = f.shape[:2]
        fy, fx = check_factors(factors, h, w)
        out = np.empty((h // fy, w // fx), np.int8)
        luma = np.empty(h * w, np.float32)
        kmeth.luma_log_pooled(
            f.reshape(-1),
            state.prev.reshape(-1),
            state.luma,
            w,
            float(self.config.theta),
            float(self.config.eps),
            *self.masks,
            fy,
            fx,
            luma,
            out,
        )
        return out, LumaState(f, luma, state.shape)
