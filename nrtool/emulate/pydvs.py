"""M5 — clean-room re-implementation of the pyDVS reference-frame method (``algorithms.md`` §2.6).

State: a reference image ``R`` (int16, (H, W)), initialised to **128** everywhere (parity;
``m5_ref_init = "first_frame"`` starts from the first frame's gray instead). Per frame:

1. ``G = int16(cv2 BGR→GRAY(frame))`` (OpenCV fixed-point luma, rounded);
2. ``Δ = G − R``; spike ``sign(Δ)`` where ``|Δ| > θ``;
3. ``n = |Δ| // θ``, ``m = L(n)`` with ``L(0) = 0``, ``L(n) = 2^⌊log₂ n⌋`` (the reference's
   ``num_active_bits = 2`` selects table row 1, i.e. **one** active bit: the largest power-of-two
   multiple of θ not exceeding the difference);
4. ``R ← clip(int16(h·R) + sign·m·θ, 0, 255)``, history weight ``h = 1.0``;
5. the spikes are the event image (then ``record_off``/``off_as_on``).

θ is an integer (the Cython signature takes int16: a float θ is truncated). The reference's
look-up table has ``2**num_bits = 64`` rows indexed up to ``255 // θ``, so **θ ≥ 4** is required;
a smaller θ raises :class:`~nrtool.errors.EmulationError` (the reference fails with an
IndexError). Because R starts at 128 the first frames fire wherever ``|G − 128| > θ`` (start-up
burst: a pixel at 200 gives ON, ON, then nothing, R = 176 → 200; a pixel at 60 gives OFF, OFF,
R = 80 → 68). ``m5_warmup_frames`` (default 0; 8 recommended for analyses) blanks the event
images of the first frames while R converges. Unlike M0–M4, M5 emits an image for the first
frame too (``emits_first``). Flag A4: the paper's "Gamma functions" do not exist in pyDVS.
"""

from __future__ import annotations

from typing import Any, ClassVar, Literal, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.emulate import _kernels as kern
from nrtool.emulate import _kernels_pydvs as kmeth
from nrtool.emulate import reference as ref
from nrtool.emulate.base import (
    Capabilities,
    EmulatorConfig,
    ThetaRange,
    check_factors,
    check_frame,
    polarity_labels,
)
from nrtool.errors import EmulationError

__all__ = ["M5Config", "M5PyDvs", "PyDvsState"]


class M5Config(EmulatorConfig):
    """M5 options (reference streamer settings).

    Attributes:
        theta: threshold in grey levels, truncated to an integer; must be ≥ 4 (default 12).
        num_bits: table bits of the reference (6 → 64 rows; ``255 // θ`` must be < 2**num_bits).
        history_weight: h of the reference update (1.0).
        m5_ref0: initial reference value (128).
        m5_ref_init: ``"constant"`` (R₀ = m5_ref0, parity) or ``"first_frame"``.
        m5_warmup_frames: number of initial frames whose event images are blanked.
    """

    theta: float = Field(default=12.0, ge=0.0)
    num_bits: int = Field(default=6, ge=1, le=15)
    history_weight: float = Field(default=1.0, ge=0.0)
    m5_ref0: int = Field(default=128, ge=0, le=255)
    m5_ref_init: Literal["constant", "first_frame"] = "constant"
    m5_warmup_frames: int = Field(default=0, ge=0)


class PyDvsState(NamedTuple):
    """M5 state.

    Attributes:
        ref: int16, shape (H, W), the reference image R.
        frames_seen: frames processed so far (for the warm-up).
        shape: the frame shape (H, W, 3).
    """

    ref: NDArray[np.int16]
    frames_seen: int
    shape: tuple[int, ...]


class M5PyDvs:
    """M5: pyDVS reference-frame method (see the module docstring)."""

    name: ClassVar[str] = "m5"
    emits_first: ClassVar[bool] = True
    Config: ClassVar[type[M5Config]] = M5Config
    capabilities: ClassVar[Capabilities] = Capabilities(
        description="pyDVS reference frame (R₀ = 128, power-of-two update, θ ≥ 4)",
        theta=ThetaRange(4.0, 255.0, integer=True, unit="grey levels"),
        frame_policy="stateful",
        pooled=True,
        # The parity start at R₀ = 128 makes a burst of start-up events no camera produces.
        compare_defaults={"m5_ref_init": "first_frame"},
        bench_goal_ms=1.0,
        reference=ref.m5_reference,
    )

    def __init__(self, config: M5Config | None = None, rng: Any = None) -> None:
        self.config = M5Config() if config is None else config
        self.theta = int(np.trunc(self.config.theta))
        n_rows = 2**self.config.num_bits
        if self.theta < 1 or 255 // self.theta >= n_rows:
            need = 255 // n_rows + 1
            msg = (
                f"M5 (pyDVS) needs theta >= {need} (255 // theta must index the {n_rows}-row "
                f"table of num_bits={self.config.num_bits}); got theta={self.config.theta:g}"
            )
            raise EmulationError(msg)
        self.on_val, self.off_val = polarity_labels(self.config)
        self.masks = kern.pool_masks(self.on_val, self.off_val)

    @staticmethod
    def gray(frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """OpenCV BGR → GRAY, uint8 (H, W)."""
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), dtype=np.uint8)

    def init_state(self, first_frame: NDArray[np.uint8], t_us: int = 0) -> PyDvsState:
        """Return R₀ (128, or the first frame's gray); the first frame is then stepped too."""
        f = check_frame(first_frame)
        if self.config.m5_ref_init == "first_frame":
            ref = self.gray(f).astype(np.int16)
        else:
            ref = np.full(f.shape[:2], self.config.m5_ref0, np.int16)
        return PyDvsState(ref, 0, f.shape)

    def step(
        self, frame: NDArray[np.uint8], state: PyDvsState, t_us: int = 0
    ) -> tuple[NDArray[np.int8], PyDvsState]:
        """Update R with ``frame``; return the spikes as int8 (H, W) and the new state."""
        return self.step_pooled(frame, state, (1, 1), t_us)

    def step_pooled(
        self, frame: NDArray[np.uint8], state: PyDvsState, factors: tuple[int, int], t_us: int = 0
    ) -> tuple[NDArray[np.int8], PyDvsState]:
        """As :meth:`step`, with the spikes OR-pooled by ``factors = (fy, fx)``."""
        f = check_frame(frame, state.shape)
        g = self.gray(f)
        h, w = g.shape
        fy, fx = check_factors(factors, h, w)
        out = np.empty((h // fy, w // fx), np.int8)
        ref = np.empty((h, w), np.int16)
        if fy == fx == 1:
            kmeth.pydvs_step(
                g.reshape(-1),
                state.ref.reshape(-1),
                self.theta,
                float(self.config.history_weight),
                self.on_val,
                self.off_val,
                out.reshape(-1),
                ref.reshape(-1),
            )
            if state.frames_seen < self.config.m5_warmup_frames:
                out[:] = 0
            return out, PyDvsState(ref, state.frames_seen + 1, state.shape)
        if state.frames_seen < self.config.m5_warmup_frames:
            # Blanked image: the reference still moves; no label can survive.
            masks = (np.uint8(0), np.uint8(0))
        else:
            masks = self.masks
        kmeth.pydvs_pooled(
            g.reshape(-1),
            state.ref.reshape(-1),
            w,
            self.theta,
            float(self.config.history_weight),
            *masks,
            fy,
            fx,
            ref.reshape(-1),
            out,
        )
        return out, PyDvsState(ref, state.frames_seen + 1, state.shape)
