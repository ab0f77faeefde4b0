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

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.emulate import _kernels as kern
from nrtool.emulate.base import EmulatorConfig, check_frame, polarity_labels
from nrtool.emulate.frame_diff import DiffState

__all__ = ["M4Config", "M4LumaLog"]


class M4Config(EmulatorConfig):
    """M4 options: θ = 0.25 ln units, log guard ε = 1e-6."""

    theta: float = Field(default=0.25, ge=0.0)
    eps: float = Field(default=1e-6, gt=0.0)


class M4LumaLog:
    """M4: luma log difference (see the module docstring)."""

    name: ClassVar[str] = "m4"
    emits_first: ClassVar[bool] = False
    Config: ClassVar[type[M4Config]] = M4Config

    def __init__(self, config: M4Config | None = None, rng: Any = None) -> None:
        self.config = M4Config() if config is None else config
        self.on_val, self.off_val = polarity_labels(self.config)

    def init_state(self, first_frame: NDArray[np.uint8], t_us: int = 0) -> DiffState:
        """Return the state holding the first frame."""
        f = check_frame(first_frame)
        return DiffState(f, f.shape)

    def step(
        self, frame: NDArray[np.uint8], state: DiffState, t_us: int = 0
    ) -> tuple[NDArray[np.int8], DiffState]:
        """Return the event image int8 (H, W) of ``state.prev → frame`` and the new state."""
        f = check_frame(frame, state.shape)
        h, w = f.shape[:2]
        out = np.empty((h, w), np.int8)
        kern.luma_log(
            f.reshape(h * w, 3),
            state.prev.reshape(h * w, 3),
            float(self.config.theta),
            float(self.config.eps),
            self.on_val,
            self.off_val,
            out.reshape(-1),
        )
        return out, DiffState(f, state.shape)
