"""Plain numpy implementations of M0–M5, written straight from ``algorithms.md`` §2.

They are the baselines of ``nrtool bench emulate`` and the oracles of the parity tests: every
fast path in :mod:`nrtool.emulate` must give identical event images. Nothing here is optimised
(int16 differences, ``np.log`` on whole frames, boolean masks), on purpose.

A method names its counterpart in its declaration (``Capabilities.reference``, a
:data:`~nrtool.emulate.base.ReferenceFactory`): :func:`pair_reference` of a pair function for
the frame-pair methods, :func:`m5_reference` for M5; the DVS model builds its own from
:func:`dvs_clean_interval`. :func:`run` runs any registered method's counterpart over a frame
sequence. This module imports no method module (their configs only for type checking), so the
method modules can import it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from nrtool.emulate.base import EmulatorConfig, ReferenceFactory, ReferenceStep, effective_theta
from nrtool.emulate.registry import emulator_class

if TYPE_CHECKING:
    from nrtool.emulate.frame_diff import M0Config, M1Config, M2Config, M3Config
    from nrtool.emulate.luma_log import M4Config
    from nrtool.emulate.pydvs import M5Config

__all__ = [
    "PairFn",
    "dvs_clean_interval",
    "labels",
    "m0_pair",
    "m1_pair",
    "m2_pair",
    "m3_pair",
    "m4_pair",
    "m5_reference",
    "m5_step",
    "pair_reference",
    "run",
]

#: A plain pair rule: ``(current BGR frame, previous BGR frame, config) → int8 (H, W) image``.
PairFn = Callable[[NDArray[np.uint8], NDArray[np.uint8], Any], NDArray[np.int8]]


def labels(on: NDArray[np.bool_], off: NDArray[np.bool_], cfg: EmulatorConfig) -> NDArray[np.int8]:
    """Canonical int8 image from ON/OFF masks under ``record_off`` and ``off_as_on``."""
    out = np.zeros(on.shape, np.int8)
    out[on] = 1
    if cfg.record_off:
        out[off] = 1 if cfg.off_as_on else -1
    return out


def _all_channels(
    d: NDArray[np.float64] | NDArray[np.int16], theta: float, cfg: EmulatorConfig
) -> NDArray[np.int8]:
    on = np.all(d > theta, axis=2)
    off = np.all(d < -theta, axis=2)
    return labels(on, off, cfg)


def m1_pair(cur: NDArray[np.uint8], prev: NDArray[np.uint8], cfg: M1Config) -> NDArray[np.int8]:
    """M1 on one BGR frame pair."""
    rgb_c = cur[..., ::-1].astype(np.int16)
    rgb_p = prev[..., ::-1].astype(np.int16)
    return _all_channels(rgb_c - rgb_p, effective_theta(cfg.theta, cfg.theta_uint8), cfg)


def m2_pair(cur: NDArray[np.uint8], prev: NDArray[np.uint8], cfg: M2Config) -> NDArray[np.int8]:
    """M2 on one BGR frame pair (both blurred here)."""
    k = (cfg.blur_size, cfg.blur_size)
    return m1_pair(
        np.asarray(cv2.blur(cur, k), np.uint8), np.asarray(cv2.blur(prev, k), np.uint8), cfg
    )


def m3_pair(cur: NDArray[np.uint8], prev: NDArray[np.uint8], cfg: M3Config) -> NDArray[np.int8]:
    """M3 on one BGR frame pair."""
    d = np.log(cur.astype(np.float64) + cfg.log_offset) - np.log(
        prev.astype(np.float64) + cfg.log_offset
    )
    return _all_channels(d, effective_theta(cfg.theta, cfg.theta_uint8), cfg)


def m0_pair(cur: NDArray[np.uint8], prev: NDArray[np.uint8], cfg: M0Config) -> NDArray[np.int8]:
    """M0 on one BGR frame pair."""
    gc = cv2.cvtColor(cur, cv2.COLOR_BGR2GRAY)
    gp = cv2.cvtColor(prev, cv2.COLOR_BGR2GRAY)
    if cfg.log:
        d = np.log(gc.astype(np.float64) + cfg.log_offset) - np.log(
            gp.astype(np.float64) + cfg.log_offset
        )
    else:
        d = gc.astype(np.int16) - gp.astype(np.int16)
    return labels(d > cfg.theta, d < -cfg.theta, cfg)


def _luma(frame: NDArray[np.uint8]) -> NDArray[np.float64]:
    rgb = frame[..., ::-1].astype(np.float64)
    return 0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]


def m4_pair(cur: NDArray[np.uint8], prev: NDArray[np.uint8], cfg: M4Config) -> NDArray[np.int8]:
    """M4 on one BGR frame pair."""
    d = np.log(np.maximum(_luma(cur), cfg.eps)) - np.log(np.maximum(_luma(prev), cfg.eps))
    return labels(d > cfg.theta, d < -cfg.theta, cfg)


def pair_reference(pair: PairFn) -> ReferenceFactory:
    """The :data:`~nrtool.emulate.base.ReferenceFactory` of a frame-pair rule.

    The stepper keeps the previous frame (the first one to begin with) and returns
    ``pair(frame, previous, config)``.
    """

    def make(config: Any, first: NDArray[np.uint8], t0_us: int, state0: Any) -> ReferenceStep:
        prev = [first]

        def step(frame: NDArray[np.uint8], t_us: int) -> NDArray[np.int8]:
            img = pair(frame, prev[0], config)
            prev[0] = frame
            return img

        return step

    return make


def m5_step(
    frame: NDArray[np.uint8], ref: NDArray[np.int16], cfg: M5Config
) -> tuple[NDArray[np.int8], NDArray[np.int16]]:
    """One M5 update (warm-up not applied): the spike image and the new reference."""
    theta = int(np.trunc(cfg.theta))
    table = np.zeros(2**cfg.num_bits, np.int16)
    table[1:] = 2 ** np.floor(np.log2(np.arange(1, len(table)))).astype(np.int16)
    g = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY).astype(np.int16)
    delta = g - ref
    active = np.abs(delta) > theta
    spk = np.where(active, 1, 0).astype(np.int16)
    spk[delta < -theta] = -1
    m = table[(np.abs(delta) * active) // theta]
    new = np.clip((cfg.history_weight * ref).astype(np.int16) + spk * m * theta, 0, 255)
    return labels(spk > 0, spk < 0, cfg), new.astype(np.int16)


def m5_reference(cfg: M5Config, first: NDArray[np.uint8], t0_us: int, state0: Any) -> ReferenceStep:
    """M5's :data:`~nrtool.emulate.base.ReferenceFactory`: R₀, then :func:`m5_step` per frame.

    The stepper is fed every frame, the first included; the images of the first
    ``m5_warmup_frames`` frames are blank.
    """
    if cfg.m5_ref_init == "first_frame":
        ref = cv2.cvtColor(first, cv2.COLOR_BGR2GRAY).astype(np.int16)
    else:
        ref = np.full(first.shape[:2], cfg.m5_ref0, np.int16)
    seen = 0

    def step(frame: NDArray[np.uint8], t_us: int) -> NDArray[np.int8]:
        nonlocal ref, seen
        img, ref = m5_step(frame, ref, cfg)
        if seen < cfg.m5_warmup_frames:
            img[:] = 0
        seen += 1
        return img

    return step


def run(
    method: str,
    frames: Sequence[NDArray[np.uint8]],
    cfg: EmulatorConfig,
    t_us: Sequence[int] | None = None,
) -> NDArray[np.int8]:
    """Event images of ``method`` over ``frames`` with its plain-numpy counterpart.

    Args:
        method: a registered method whose declaration has a ``reference``.
        frames: BGR uint8 (H, W, 3) frames.
        cfg: the method's config.
        t_us: frame times in µs (default 0, 33 333, … : 30 fps).

    Returns:
        int8, shape (n − 1, H, W), or (n, H, W) for a method that ``emits_first`` (M5).

    Raises:
        ValueError: the method declares no reference.
    """
    cls = emulator_class(method)
    make = cls.capabilities.reference
    if make is None:
        msg = f"{method}: the method declares no reference implementation"
        raise ValueError(msg)
    times = [round(k * 1e6 / 30) for k in range(len(frames))] if t_us is None else list(t_us)
    # The fast emulator's initial state carries the draws a stochastic method shares (DVS).
    state0 = cls(cfg, np.random.default_rng(0)).init_state(frames[0], int(times[0]))
    step = make(cfg, frames[0], int(times[0]), state0)
    first = 0 if cls.emits_first else 1
    imgs = [step(frames[i], int(times[i])) for i in range(first, len(frames))]
    h, w = frames[0].shape[:2]
    return np.stack(imgs) if imgs else np.zeros((0, h, w), np.int8)


def dvs_clean_interval(
    d0: NDArray[np.float64],
    d1: NDArray[np.float64],
    th_on: NDArray[np.float64],
    th_off: NDArray[np.float64],
    t_prev: int,
    t_cur: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int8], NDArray[np.float64]]:
    """The DVS model over one interval without noise or refractoriness, in plain numpy.

    Linear timestamps (``timestamps = "linear"``). Every pixel whose residual ``d1`` reaches
    ``k`` thresholds emits ``k`` events of one polarity; event k is stamped where the residual
    line from ``d0`` to ``d1`` crosses its level. The float expressions are those of the
    compiled kernel, so the results are identical.

    Args:
        d0: float64 (n,), residual at ``t_prev``.
        d1: float64 (n,), residual at ``t_cur``.
        th_on: float64 (n,), ON thresholds.
        th_off: float64 (n,), OFF thresholds.
        t_prev: previous frame time, µs.
        t_cur: current frame time, µs.

    Returns:
        ``(t, idx, pol, shift)``: events sorted by time (ties by pixel), and the reference change
        per pixel.
    """
    dt = t_cur - t_prev
    outs_t, outs_i, outs_p = [], [], []
    shift = np.zeros(d0.size)
    for sign in (1, -1):
        th = th_on if sign > 0 else th_off
        # The kernel's test for event k (k = 1, 2, …): d1 − shift_{k−1} ≥ θ_on, with
        # shift_{k−1} = (k−1)·θ_on − 0·θ_off (ON) or 0·θ_on − (k−1)·θ_off (OFF); it is
        # monotone in k, so the event count is the largest k that passes.
        est = np.floor(np.abs(d1) / th).astype(np.int64)
        n = np.zeros(d0.size, np.int64)
        for cand in (est - 1, est, est + 1, est + 2):
            k1 = np.maximum(cand, 1)
            if sign > 0:
                passes = (d1 - ((k1 - 1) * th_on - 0 * th_off)) >= th_on
            else:
                passes = (d1 - (0 * th_on - (k1 - 1) * th_off)) <= -th_off
            n = np.where(passes & (k1 > n), k1, n)
        idx = np.repeat(np.arange(d0.size), n)
        k = np.arange(idx.size) - np.repeat(np.cumsum(n) - n, n) + 1
        if sign > 0:
            level = ((k - 1) * th_on[idx] - 0 * th_off[idx]) + th_on[idx]
            shift = np.where(n > 0, n * th_on - 0 * th_off, shift)
        else:
            level = (0 * th_on[idx] - (k - 1) * th_off[idx]) - th_off[idx]
            shift = np.where(n > 0, 0 * th_on - n * th_off, shift)
        a0, a1 = d0[idx], d1[idx]
        same = a1 == a0
        f = np.where(same, 0.0, (level - a0) / np.where(same, 1.0, a1 - a0))
        f = np.minimum(np.maximum(f, 0.0), 1.0)
        t = t_prev + np.floor(f * dt + 0.5).astype(np.int64)
        if dt > 0:
            t = np.minimum(np.maximum(t, t_prev + 1), t_cur)
        outs_t.append(t)
        outs_i.append(idx)
        outs_p.append(np.full(idx.size, sign, np.int8))
    t_all = np.concatenate(outs_t)
    i_all = np.concatenate(outs_i)
    p_all = np.concatenate(outs_p)
    order = np.lexsort((i_all, t_all))  # by time, then pixel (a pixel has one polarity here)
    return t_all[order], i_all[order], p_all[order], shift
