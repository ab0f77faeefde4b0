"""Frame-difference emulators M0–M3 (``algorithms.md`` §2.2–§2.4, §2.7).

Notation: ``c`` and ``p`` are the current and previous frame (BGR ``uint8``), θ the threshold.

* **M1** (paper default, θ = 28): ``D = int(c) − int(p)`` per channel; ON ⇔ ``D > θ`` in **all
  three** channels, OFF ⇔ ``D < −θ`` in all three. A pure hue change (white → red, D = (0, −255,
  −255)) gives no event.
* **M2** (θ = 28, Flag A2): M1 on both frames smoothed by OpenCV's normalised 5×5 box filter
  (``cv2.blur``: uint8 in and out, rounded, ``BORDER_REFLECT_101``).
* **M3** (θ = 0.20 ln units, Flag A3): ``D = ln(int(c) + 10) − ln(int(p) + 10)`` per channel,
  then the all-channels rule of M1. The +10 offset is the reference's.
* **M0** (grayscale baseline, the reference's ``compute_from_rgb = False``): OpenCV BGR→GRAY of
  both frames, ``D = int(c) − int(p)`` (or the +10 log variant with ``log = True``), ±θ as a float.

Parity ``theta_uint8`` (M1–M3, default off, **Flag A3**): the reference stores θ in a uint8 array,
so θ is truncated toward zero and wraps modulo 256 (float θ = 300.0 acts as 44; for M3 any
fractional θ collapses to 0, "any strictly positive change in all channels"). By default θ is
compared as a float.

Implementation: integer differences compare against ``floor(θ)``, which is exact for integer
``D``. Log rules are compiled to per-channel monotone thresholds ``c > a·p + b``; that form is
verified against the float64 logarithm on all 256 × 256 value pairs when the emulator is built,
and an exact 256-entry threshold table is used instead if any pair disagrees. Either way the
decisions equal the plain formula (:mod:`nrtool.emulate.reference`) bit for bit.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple, cast

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from nrtool.emulate import _kernels as kern
from nrtool.emulate import reference as ref
from nrtool.emulate.base import (
    Capabilities,
    EmulatorConfig,
    ThetaRange,
    ThetaVariant,
    check_factors,
    check_frame,
    effective_theta,
    polarity_labels,
)

__all__ = [
    "BoxBlur",
    "DiffState",
    "LinearRule",
    "LogRule",
    "M0Config",
    "M0Grayscale",
    "M1Config",
    "M1RgbDiff",
    "M2BlurDiff",
    "M2Config",
    "M3Config",
    "M3LogDiff",
]

#: θ of the integer-difference rules (0 … 255 grey levels) and of the log rules (ln units).
_GREY = ThetaRange(0.0, 255.0, integer=True, unit="grey levels")
_LN = ThetaRange(1e-3, 5.0, integer=False, unit="ln units")


def _declare(
    description: str, theta: ThetaRange, pair: ref.PairFn, *variants: ThetaVariant
) -> Capabilities:
    """M0–M3 alike: pairwise, fused step, 0.5 ms goal, ``pair`` as the reference."""
    return Capabilities(
        description=description,
        theta=theta,
        frame_policy="pairwise",
        pooled=True,
        bench_goal_ms=0.5,
        reference=ref.pair_reference(pair),
        theta_variants=variants,
    )


class LinearRule:
    """``D > θ`` / ``D < −θ`` on integer differences, decided as ``D > floor(θ)``."""

    def __init__(self, theta: float) -> None:
        self.theta = float(theta)
        self.th = np.uint8(min(int(np.floor(self.theta)), 255))

    def __call__(
        self,
        cur: NDArray[np.uint8],
        prev: NDArray[np.uint8],
        nch: int,
        on_val: np.int8,
        off_val: np.int8,
        out: NDArray[np.int8],
    ) -> None:
        """Label ``out`` (int8, flat) from flat uint8 ``cur``/``prev`` with ``nch`` channels."""
        kern.codes_int(cur, prev, self.th, nch, on_val, off_val, out)

    def pooled(
        self,
        cur: NDArray[np.uint8],
        prev: NDArray[np.uint8],
        w: int,
        nch: int,
        masks: tuple[np.uint8, np.uint8],
        factors: tuple[int, int],
        out: NDArray[np.int8],
    ) -> None:
        """OR-pooled labels: ``out`` int8 (H/fy, W/fx) from flat uint8 frames of width ``w``."""
        kern.diff_int_pooled(cur, prev, w, self.th, nch, *masks, *factors, out)


class LogRule:
    """``ln(c + k) − ln(p + k) > θ`` (ON) / ``< −θ`` (OFF) per channel, k = ``offset``.

    Attributes:
        on_thr: int16, shape (256,): smallest ``c`` that is ON for each ``p`` (256 = never).
        off_thr: int16, shape (256,): largest ``c`` that is OFF for each ``p`` (−1 = never).
        affine: True when the fast ``c > a·p + b`` form reproduces the tables exactly.
    """

    def __init__(self, theta: float, offset: float = 10.0) -> None:
        self.theta = float(theta)
        self.offset = float(offset)
        v = np.arange(256, dtype=np.float64)
        lut = np.log(v + self.offset)
        d = lut[None, :] - lut[:, None]  # d[p, c]: the reference's float64 difference
        on_tab = d > self.theta
        off_tab = d < -self.theta
        self.on_thr = np.where(on_tab.any(axis=1), on_tab.argmax(axis=1), 256).astype(np.int16)
        last = 255 - off_tab[:, ::-1].argmax(axis=1)
        self.off_thr = np.where(off_tab.any(axis=1), last, -1).astype(np.int16)
        cc = np.arange(256)
        # Both tables must be monotone in c for a threshold to describe them (log is monotone).
        if not (
            np.array_equal(on_tab, cc[None, :] >= self.on_thr[:, None])
            and np.array_equal(off_tab, cc[None, :] <= self.off_thr[:, None])
        ):
            msg = "log rule is not monotone in the current value"
            raise RuntimeError(msg)
        e_on, e_off = np.exp(self.theta), np.exp(-self.theta)
        self.params = (
            np.float32(e_on),
            np.float32(e_on * self.offset - self.offset),
            np.float32(e_off),
            np.float32(e_off * self.offset - self.offset),
        )
        self.affine = self._verify_affine(on_tab, off_tab)

    def _verify_affine(self, on_tab: NDArray[np.bool_], off_tab: NDArray[np.bool_]) -> bool:
        # Run the compiled kernel itself on every (p, c) pair: the check covers its exact code.
        p = np.repeat(np.arange(256, dtype=np.uint8), 256)
        c = np.tile(np.arange(256, dtype=np.uint8), 256)
        out = np.empty(p.size, np.int8)
        a_on, b_on, a_off, b_off = self.params
        kern.codes_affine(c, p, a_on, b_on, a_off, b_off, 1, np.int8(1), np.int8(-1), out)
        want = on_tab.astype(np.int8) - off_tab.astype(np.int8)
        return bool(np.array_equal(out.reshape(256, 256), want))

    def __call__(
        self,
        cur: NDArray[np.uint8],
        prev: NDArray[np.uint8],
        nch: int,
        on_val: np.int8,
        off_val: np.int8,
        out: NDArray[np.int8],
    ) -> None:
        """Label ``out`` (int8, flat) from flat uint8 ``cur``/``prev`` with ``nch`` channels."""
        if self.affine:
            a_on, b_on, a_off, b_off = self.params
            kern.codes_affine(cur, prev, a_on, b_on, a_off, b_off, nch, on_val, off_val, out)
        else:
            kern.codes_table(cur, prev, self.on_thr, self.off_thr, nch, on_val, off_val, out)

    def pooled(
        self,
        cur: NDArray[np.uint8],
        prev: NDArray[np.uint8],
        w: int,
        nch: int,
        masks: tuple[np.uint8, np.uint8],
        factors: tuple[int, int],
        out: NDArray[np.int8],
    ) -> None:
        """OR-pooled labels: ``out`` int8 (H/fy, W/fx) from flat uint8 frames of width ``w``."""
        if self.affine:
            kern.diff_affine_pooled(cur, prev, w, *self.params, nch, *masks, *factors, out)
        else:
            kern.diff_table_pooled(
                cur, prev, w, self.on_thr, self.off_thr, nch, *masks, *factors, out
            )


class DiffState(NamedTuple):
    """State of M0–M4: the prepared previous frame.

    Attributes:
        prev: uint8, the previous frame after the method's preprocessing: (H, W, 3) BGR for
            M1/M3/M4, blurred (H, W, 3) for M2, gray (H, W) for M0.
        shape: the raw frame shape (H, W, 3).
    """

    prev: NDArray[np.uint8]
    shape: tuple[int, ...]


class M1Config(EmulatorConfig):
    """M1 options: θ = 28 (paper, simulation; 45 on the real robot)."""

    theta: float = Field(default=28.0, ge=0.0)
    theta_uint8: bool = False


class M2Config(M1Config):
    """M2 options: as M1 plus the box size (5 in the paper and reference)."""

    blur_size: int = Field(default=5, ge=1)


class M3Config(EmulatorConfig):
    """M3 options: θ = 0.20 ln units (Flag A3), +10 offset (reference)."""

    theta: float = Field(default=0.20, ge=0.0)
    theta_uint8: bool = False
    log_offset: float = Field(default=10.0, gt=0.0)


class M0Config(EmulatorConfig):
    """M0 options: θ = 28 grey levels; ``log = True`` uses ``ln(I + log_offset)`` instead."""

    theta: float = Field(default=28.0, ge=0.0)
    log: bool = False
    log_offset: float = Field(default=10.0, gt=0.0)


class BoxBlur:
    """M2's normalised box blur, ``cv2.blur(frame, (k, k))``, optionally fused with M1.

    :func:`nrtool.emulate._kernels.blur_diff_pooled` computes the blur with running sums and
    the rule in the same pass. It is used only where it is exact: odd ``k`` ≤ 15 (uint16 sums),
    a frame larger than the radius (one mirror reflection), and a self-check at construction
    against ``cv2.blur`` on a frame whose windows take every sum ``0 … 255·k²`` (k = 3, 5) or
    on random frames (other k) passes. Otherwise ``cv2.blur`` itself runs, then the rule.

    Attributes:
        k: box side.
        fused: True when the fused kernel may be used.
    """

    def __init__(self, k: int) -> None:
        self.k = int(k)
        self.r = self.k // 2
        d = self.k * self.k
        self.div_mul, self.div_shift = 0, 0
        self.fused = self.k % 2 == 1 and 3 <= self.k <= 15
        if self.fused:
            self.div_mul, self.div_shift = _division_magic(d, 255 * d + d // 2)
            self.fused = self._self_check()

    def blur(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """``cv2.blur`` (uint8 rounding, BORDER_REFLECT_101)."""
        return np.asarray(cv2.blur(frame, (self.k, self.k)), dtype=np.uint8)

    def can_fuse(self, h: int, w: int) -> bool:
        """Whether the fused kernel is exact for an H × W frame."""
        return self.fused and self.r < h and self.r < w

    def run_fused(
        self,
        frame: NDArray[np.uint8],
        prev_blur: NDArray[np.uint8],
        th: np.uint8,
        masks: tuple[np.uint8, np.uint8],
        factors: tuple[int, int],
        out: NDArray[np.int8],
    ) -> NDArray[np.uint8]:
        """Blur ``frame``, label against ``prev_blur`` into ``out``; return the blurred frame."""
        h, w = frame.shape[:2]
        cur_blur = np.empty_like(frame)
        kern.blur_diff_pooled(
            frame.reshape(-1),
            prev_blur.reshape(-1),
            h,
            w,
            self.r,
            self.div_mul,
            self.div_shift,
            th,
            *masks,
            *factors,
            cur_blur.reshape(-1),
            out,
        )
        return cur_blur

    def _self_check(self) -> bool:
        rng = np.random.default_rng(20240601)
        frames = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in ((23, 31), (9, 7))]
        if self.k <= 5:
            frames.append(_all_sums_frame(self.k))
        for f in frames:
            if not self.can_fuse(*f.shape[:2]):
                continue
            h, w = f.shape[:2]
            out = np.empty((h, w), np.int8)
            got = self.run_fused(f, f, np.uint8(0), (np.uint8(1), np.uint8(2)), (1, 1), out)
            if not np.array_equal(got, self.blur(f)):
                return False
        return True


def _division_magic(d: int, x_max: int) -> tuple[int, int]:
    """Return ``(m, s)`` with ``(x · m) >> s == x // d`` for every ``0 <= x <= x_max``."""
    x = np.arange(x_max + 1, dtype=np.uint64)
    for shift in range(8, 40):
        m = -(-(1 << shift) // d)
        if np.array_equal((x * np.uint64(m)) >> np.uint64(shift), x // np.uint64(d)):
            return m, shift
    msg = f"no division magic for {d}"  # pragma: no cover - exists for every d < 2^16
    raise RuntimeError(msg)


def _all_sums_frame(k: int) -> NDArray[np.uint8]:
    """A frame of k × k tiles whose centre windows sum to every value 0 … 255·k²."""
    d = k * k
    every = np.arange(255 * d + 1)
    n = -(-len(every) // 3)  # three channels per tile
    sums = np.concatenate([every, np.zeros(3 * n - len(every), np.int64)]).reshape(n, 3)
    q, rem = sums // d, sums % d
    cells = np.arange(d)
    tiles = q[:, None, :] + (cells[None, :, None] < rem[:, None, :])  # (n, k·k, 3)
    side = int(np.ceil(np.sqrt(n)))
    pad = np.zeros((side * side - n, d, 3), np.int64)
    tiles = np.concatenate([tiles, pad]).reshape(side, side, k, k, 3)
    frame = tiles.transpose(0, 2, 1, 3, 4).reshape(side * k, side * k, 3)
    return np.ascontiguousarray(frame, dtype=np.uint8)


class _DiffEmulator:
    """Shared driver of the stateless frame-pair methods."""

    name: ClassVar[str] = ""
    emits_first: ClassVar[bool] = False
    Config: ClassVar[type[EmulatorConfig]] = EmulatorConfig
    capabilities: ClassVar[Capabilities]
    nch: ClassVar[int] = 3

    def __init__(self, config: EmulatorConfig | None = None, rng: Any = None) -> None:
        cfg = self.Config() if config is None else config
        if not isinstance(cfg, self.Config):
            msg = f"{self.name} needs a {self.Config.__name__}, got {type(cfg).__name__}"
            raise TypeError(msg)
        self.config = cfg
        self.on_val, self.off_val = polarity_labels(cfg)
        self.masks = kern.pool_masks(self.on_val, self.off_val)
        self.rule = self._make_rule()

    def _make_rule(self) -> LinearRule | LogRule:
        raise NotImplementedError

    def prepare(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Per-frame preprocessing (identity; M2 blurs, M0 converts to gray)."""
        return frame

    def init_state(self, first_frame: NDArray[np.uint8], t_us: int = 0) -> DiffState:
        """Return the state holding the prepared first frame."""
        f = check_frame(first_frame)
        return DiffState(self.prepare(f), f.shape)

    def step(
        self, frame: NDArray[np.uint8], state: DiffState, t_us: int = 0
    ) -> tuple[NDArray[np.int8], DiffState]:
        """Return the event image int8 (H, W) of ``state.prev → frame`` and the new state."""
        return self.step_pooled(frame, state, (1, 1), t_us)

    def step_pooled(
        self, frame: NDArray[np.uint8], state: DiffState, factors: tuple[int, int], t_us: int = 0
    ) -> tuple[NDArray[np.int8], DiffState]:
        """Return the OR-pooled event image and the new state (see :func:`pooled_factors`).

        Args:
            frame: BGR uint8 (H, W, 3).
            state: the previous state.
            factors: ``(fy, fx)`` dividing H and W; ``(1, 1)`` gives the full image.
            t_us: the frame time (unused by frame-pair methods).

        Returns:
            int8 (H / fy, W / fx), equal to ``resize_image(step(frame)[0], …)``; the state.
        """
        f = check_frame(frame, state.shape)
        h, w = f.shape[:2]
        fy, fx = check_factors(factors, h, w)
        cur = self.prepare(f)
        out = np.empty((h // fy, w // fx), np.int8)
        if fy == fx == 1:
            # Full resolution: one flat pass over the frame is faster than the row-wise fold.
            flat = (cur.reshape(-1), state.prev.reshape(-1), self.nch, self.on_val, self.off_val)
            self.rule(*flat, out.reshape(-1))
        else:
            self.rule.pooled(
                cur.reshape(-1), state.prev.reshape(-1), w, self.nch, self.masks, (fy, fx), out
            )
        return out, DiffState(cur, state.shape)


class M1RgbDiff(_DiffEmulator):
    """M1: multi-channel RGB difference, all three channels strictly beyond ±θ."""

    name = "m1"
    Config = M1Config
    capabilities = _declare(
        "multi-channel RGB difference, all three channels beyond ±θ (the paper's)",
        _GREY,
        ref.m1_pair,
    )

    def _make_rule(self) -> LinearRule:
        c = cast(M1Config, self.config)
        return LinearRule(effective_theta(c.theta, c.theta_uint8))


class M2BlurDiff(M1RgbDiff):
    """M2: M1 after a normalised box blur of both frames (fused with the rule where exact)."""

    name = "m2"
    Config = M2Config
    capabilities = _declare(
        "M1 after a normalised 5×5 box blur of both frames",
        _GREY,
        ref.m2_pair,
    )

    def __init__(self, config: EmulatorConfig | None = None, rng: Any = None) -> None:
        super().__init__(config, rng)
        k = self.config.blur_size if isinstance(self.config, M2Config) else 5
        self.box = BoxBlur(k)

    def prepare(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Blur with ``cv2.blur`` (uint8 rounding, BORDER_REFLECT_101)."""
        return self.box.blur(frame)

    def step_pooled(
        self, frame: NDArray[np.uint8], state: DiffState, factors: tuple[int, int], t_us: int = 0
    ) -> tuple[NDArray[np.int8], DiffState]:
        """As :meth:`_DiffEmulator.step_pooled`; blur and rule in one pass where exact."""
        f = check_frame(frame, state.shape)
        h, w = f.shape[:2]
        if (
            tuple(factors) == (1, 1)
            or not self.box.can_fuse(h, w)
            or not isinstance(self.rule, LinearRule)
        ):
            return super().step_pooled(f, state, factors, t_us)
        fy, fx = check_factors(factors, h, w)
        out = np.empty((h // fy, w // fx), np.int8)
        cur = self.box.run_fused(f, state.prev, self.rule.th, self.masks, (fy, fx), out)
        return out, DiffState(cur, state.shape)


class M3LogDiff(_DiffEmulator):
    """M3: multi-channel ``ln(I + 10)`` difference, all three channels beyond ±θ."""

    name = "m3"
    Config = M3Config
    capabilities = _declare(
        "multi-channel ln(I + 10) difference, all three channels beyond ±θ",
        _LN,
        ref.m3_pair,
    )

    def _make_rule(self) -> LogRule:
        c = cast(M3Config, self.config)
        return LogRule(effective_theta(c.theta, c.theta_uint8), c.log_offset)


class M0Grayscale(_DiffEmulator):
    """M0: OpenCV grayscale difference (linear or +offset log), float θ."""

    name = "m0"
    Config = M0Config
    capabilities = _declare(
        "grayscale difference (linear, or ln(I + 10) with log=true)",
        _GREY,
        ref.m0_pair,
        ThetaVariant("log", True, _LN),
    )
    nch = 1

    def _make_rule(self) -> LinearRule | LogRule:
        c = cast(M0Config, self.config)
        return LogRule(c.theta, c.log_offset) if c.log else LinearRule(c.theta)

    def prepare(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Convert BGR → GRAY (OpenCV fixed-point luma)."""
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
