"""Compiled kernels of M4, the luma log method (:mod:`nrtool.emulate.luma_log`).

Conventions and numba's on-disk cache: :mod:`nrtool.emulate._kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nrtool.emulate._kernels import emit_pooled, fold_codes

__all__ = ["luma1000", "luma_log", "luma_log_pooled"]


@njit(cache=True, nogil=True)
def _log_guarded(y: float, eps: float) -> float:
    return float(np.log(max(y, eps)))


@njit(cache=True, nogil=True)
def _luma64(px: np.ndarray) -> float:
    # The reference's float64 expression, in its order (R, G, B weights left to right).
    return 0.299 * np.float64(px[2]) + 0.587 * np.float64(px[1]) + 0.114 * np.float64(px[0])


@njit(cache=True, nogil=True)
def luma_log(
    cur: np.ndarray,
    prev: np.ndarray,
    theta: float,
    eps: float,
    on_val: np.int8,
    off_val: np.int8,
    out: np.ndarray,
) -> None:
    """M4: ``ln(max(Y_cur, ε)) − ln(max(Y_prev, ε))`` against ±θ, Y = 0.299 R + 0.587 G + 0.114 B.

    Pass 1 (branch-free, vectorisable) decides by the ratio of the exact integer lumas
    ``1000·Y = 299 R + 587 G + 114 B`` (log is monotone, so ``D > θ ⇔ Y_cur/Y_prev > e^θ``)
    and flags pixels within 1e-4 (relative) of either boundary; pass 2 (only if any was flagged)
    evaluates the float64 logarithms of the reference formula for the flagged pixels. The result
    therefore equals the formula. ``Y = 0`` (pure black) is the only luma below ε; it becomes ε.

    Args:
        cur: uint8, shape (n, 3), BGR, current frame.
        prev: uint8, shape (n, 3), BGR, previous frame.
        theta: threshold in ln units.
        eps: the log guard ε (1e-6, must be < 0.114).
        on_val: label written for ON.
        off_val: label written for OFF.
        out: int8, shape (n,), written.
    """
    n = out.size
    k_up = np.float32(np.exp(theta))
    k_dn = np.float32(np.exp(-theta))
    e1000 = np.float32(eps * 1000.0)
    m_hi = np.float32(1.0 + 1e-4)
    m_lo = np.float32(1.0 - 1e-4)
    c8 = cur.reshape(-1)
    p8 = prev.reshape(-1)
    w_r, w_g, w_b = np.float32(299.0), np.float32(587.0), np.float32(114.0)
    n_near = 0
    for i in range(n):
        # Flat indexing (not [i, ch]) lets LLVM vectorise the interleaved BGR loads.
        # Integer-valued float32 sums (< 2^24): exact, like 299 R + 587 G + 114 B in integers.
        yc = w_r * np.float32(c8[3 * i + 2]) + w_g * np.float32(c8[3 * i + 1])
        yc = yc + w_b * np.float32(c8[3 * i])
        yp = w_r * np.float32(p8[3 * i + 2]) + w_g * np.float32(p8[3 * i + 1])
        yp = yp + w_b * np.float32(p8[3 * i])
        yc = max(yc, e1000)
        yp = max(yp, e1000)
        hi = yp * k_up
        lo = yp * k_dn
        on = yc > hi * m_hi
        off = yc < lo * m_lo
        near = ((yc >= hi * m_lo) & (yc <= hi * m_hi)) | ((yc >= lo * m_lo) & (yc <= lo * m_hi))
        lab = np.int32(on) * np.int32(on_val) + np.int32(off) * np.int32(off_val)
        # 2 marks "too close to call by the ratio": labels are only −1, 0 and 1.
        out[i] = np.int8(lab + np.int32(near) * (2 - lab))
        n_near += int(near)
    if n_near:
        for i in range(n):
            if out[i] == 2:
                px_c = c8[3 * i : 3 * i + 3]
                px_p = p8[3 * i : 3 * i + 3]
                d = _log_guarded(_luma64(px_c), eps) - _log_guarded(_luma64(px_p), eps)
                out[i] = on_val if d > theta else (off_val if d < -theta else np.int8(0))


@njit(cache=True, nogil=True)
def luma1000(frame: np.ndarray, out: np.ndarray) -> None:
    """Integer luma ``299 R + 587 G + 114 B`` as float32 (exact: < 2^24).

    Args:
        frame: uint8, shape (n·3,), BGR, flattened.
        out: float32, shape (n,), written.
    """
    w_r, w_g, w_b = np.float32(299.0), np.float32(587.0), np.float32(114.0)
    for i in range(out.size):
        y = w_r * np.float32(frame[3 * i + 2]) + w_g * np.float32(frame[3 * i + 1])
        out[i] = y + w_b * np.float32(frame[3 * i])


@njit(cache=True, nogil=True, inline="always")
def _luma_row(c8: np.ndarray, w: int, out: np.ndarray) -> None:
    w_r, w_g, w_b = np.float32(299.0), np.float32(587.0), np.float32(114.0)
    for x in range(w):
        y = w_r * np.float32(c8[3 * x + 2]) + w_g * np.float32(c8[3 * x + 1])
        out[x] = y + w_b * np.float32(c8[3 * x])


@njit(cache=True, nogil=True)
def luma_log_pooled(
    cur: np.ndarray,
    prev: np.ndarray,
    y_prev: np.ndarray,
    w: int,
    theta: float,
    eps: float,
    pm: np.uint8,
    nm: np.uint8,
    fy: int,
    fx: int,
    y_cur: np.ndarray,
    out: np.ndarray,
) -> None:
    """M4 fused with OR-pooling; each frame's luma is computed once and kept in the state.

    Decision (equal to the reference formula ``ln(max(Y_c, ε)) − ln(max(Y_p, ε)) > θ``): with
    the exact integer lumas ``y = 1000·Y = 299 R + 587 G + 114 B`` (float32, exact below 2^24),
    clamped at ``1000·ε``, a pixel is ON when ``y_c > y_p · e^θ(1 + 10⁻⁴)``, OFF when
    ``y_c < y_p · e^−θ(1 − 10⁻⁴)`` and quiet when ``y_p · e^−θ(1 + 10⁻⁴) < y_c < y_p ·
    e^θ(1 − 10⁻⁴)``. float32 rounding moves these products by < 3·10⁻⁷ relative, and the
    reference's float64 luma and logarithms differ from the exact ``ln`` of the ratio by
    < 10⁻¹⁴, so each of these outcomes implies the formula's. Any other pixel (within 10⁻⁴ of
    a boundary) is decided by the reference's own float64 arithmetic from its BGR values.

    Args:
        cur: uint8, shape (H·W·3,), BGR, current frame, flattened.
        prev: uint8, same shape, previous frame (only read for near-boundary pixels).
        y_prev: float32, shape (H·W,), ``299 R + 587 G + 114 B`` of ``prev``.
        w: frame width W.
        theta: threshold in ln units.
        eps: the log guard ε (< 0.114, so only pure black is clamped).
        pm: code bits labelled +1 (:func:`pool_masks`).
        nm: code bits labelled −1.
        fy: row factor.
        fx: column factor.
        y_cur: float32, shape (H·W,), written with the lumas of ``cur``.
        out: int8, shape (H / fy, W / fx), written.
    """
    e = np.exp(theta)
    c_on = np.float32(e * (1.0 + 1e-4))
    c_quiet_hi = np.float32(e * (1.0 - 1e-4))
    c_quiet_lo = np.float32((1.0 + 1e-4) / e)
    c_off = np.float32((1.0 - 1e-4) / e)
    e1000 = np.float32(eps * 1000.0)
    s = np.empty(w, np.uint8)
    acc = np.empty(w, np.uint8)
    for i in range(out.shape[0]):
        acc[:] = 0
        for u in range(fy):
            r = i * fy + u
            c8 = cur[r * w * 3 : (r + 1) * w * 3]
            yc_row = y_cur[r * w : (r + 1) * w]
            yp_row = y_prev[r * w : (r + 1) * w]
            _luma_row(c8, w, yc_row)
            for x in range(w):
                yc = max(yc_row[x], e1000)
                yp = max(yp_row[x], e1000)
                a = np.uint8(yc > yp * c_on)
                b = np.uint8(yc < yp * c_off)
                q = np.uint8(yc > yp * c_quiet_lo) & np.uint8(yc < yp * c_quiet_hi)
                # Code 3: "too close to call by the ratio" (a, b and q exclude each other).
                s[x] = a + b + b + np.uint8(3) * (np.uint8(1) ^ (a | b | q))
            n_near = 0
            for x in range(w):
                n_near += s[x] == 3
            if n_near:
                p8 = prev[r * w * 3 : (r + 1) * w * 3]
                for x in range(w):
                    if s[x] == 3:
                        d = _log_guarded(_luma64(c8[3 * x : 3 * x + 3]), eps) - _log_guarded(
                            _luma64(p8[3 * x : 3 * x + 3]), eps
                        )
                        s[x] = np.uint8(1) if d > theta else (np.uint8(2) if d < -theta else 0)
            fold_codes(s, w, 1, acc)
        emit_pooled(acc, 1, fx, pm, nm, out[i])
