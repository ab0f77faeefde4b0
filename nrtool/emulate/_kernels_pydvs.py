"""Compiled kernels of M5, the pyDVS reference-frame method (:mod:`nrtool.emulate.pydvs`).

Conventions and numba's on-disk cache: :mod:`nrtool.emulate._kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nrtool.emulate._kernels import emit_pooled, fold_codes

__all__ = ["pydvs_pooled", "pydvs_step"]


@njit(cache=True, nogil=True)
def pydvs_step(
    gray: np.ndarray,
    ref: np.ndarray,
    theta: int,
    history_weight: float,
    on_val: np.int8,
    off_val: np.int8,
    out: np.ndarray,
    ref_out: np.ndarray,
) -> None:
    """M5: one pyDVS reference-frame update (``algorithms.md`` §2.6).

    ``Δ = G − R``; where ``|Δ| > θ``: spike ``sign(Δ)``, ``n = |Δ| // θ``, ``m = 2^⌊log₂ n⌋``,
    ``R ← clip(int16(h·R) + sign·m·θ, 0, 255)``; elsewhere ``R ← clip(int16(h·R), 0, 255)``.
    ``m·θ`` is computed without division as the largest ``θ·2^j`` not above ``|Δ|`` (the same
    number, since ``θ·2^j ≤ |Δ| ⇔ 2^j ≤ |Δ| // θ``), which keeps the loop branch-free.

    Args:
        gray: uint8, shape (n,), OpenCV BGR→GRAY of the frame.
        ref: int16, shape (n,), the reference R before the update.
        theta: integer threshold (≥ 1).
        history_weight: h (1.0 in the reference).
        on_val: label written for ON.
        off_val: label written for OFF.
        out: int8, shape (n,), labels written.
        ref_out: int16, shape (n,), the updated R written.
    """
    th = np.int32(theta)
    exact_h = history_weight == 1.0
    for i in range(out.size):
        r = np.int32(ref[i])
        # int16(h·R) truncates toward zero (R ≥ 0, so this is floor).
        rh = r if exact_h else np.int32(np.float64(r) * history_weight)
        delta = np.int32(gray[i]) - r
        a = abs(delta)
        step = np.int32(0)
        for j in range(8):  # θ·2^j ≤ 255 needs j ≤ 7
            c = th << j
            step = c if c <= a else step
        step = step if a > th else np.int32(0)
        rh = rh + step if delta > 0 else rh - step
        rh = min(max(rh, np.int32(0)), np.int32(255))
        ref_out[i] = np.int16(rh)
        out[i] = on_val if delta > th else (off_val if delta < -th else np.int8(0))


@njit(cache=True, nogil=True)
def pydvs_pooled(
    gray: np.ndarray,
    ref: np.ndarray,
    w: int,
    theta: int,
    history_weight: float,
    pm: np.uint8,
    nm: np.uint8,
    fy: int,
    fx: int,
    ref_out: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`pydvs_step` fused with OR-pooling (codes: 1 ON, 2 OFF).

    Args:
        gray: uint8, shape (H·W,), OpenCV BGR→GRAY of the frame.
        ref: int16, shape (H·W,), the reference R before the update.
        w: frame width W.
        theta: integer threshold (≥ 1).
        history_weight: h.
        pm: code bits labelled +1 (:func:`pool_masks`).
        nm: code bits labelled −1.
        fy: row factor.
        fx: column factor.
        ref_out: int16, shape (H·W,), the updated R written.
        out: int8, shape (H / fy, W / fx), written.
    """
    th = np.int32(theta)
    exact_h = history_weight == 1.0
    s = np.empty(w, np.uint8)
    acc = np.empty(w, np.uint8)
    for i in range(out.shape[0]):
        acc[:] = 0
        for u in range(fy):
            base = (i * fy + u) * w
            for x in range(w):
                r = np.int32(ref[base + x])
                rh = r if exact_h else np.int32(np.float64(r) * history_weight)
                delta = np.int32(gray[base + x]) - r
                a = abs(delta)
                step = np.int32(0)
                for j in range(8):
                    c = th << j
                    step = c if c <= a else step
                step = step if a > th else np.int32(0)
                rh = rh + step if delta > 0 else rh - step
                rh = min(max(rh, np.int32(0)), np.int32(255))
                ref_out[base + x] = np.int16(rh)
                s[x] = np.uint8(delta > th) | (np.uint8(delta < -th) << np.uint8(1))
            fold_codes(s, w, 1, acc)
        emit_pooled(acc, 1, fx, pm, nm, out[i])
