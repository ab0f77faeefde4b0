"""Compiled hot loops of the emulators (numba, single-threaded, one pass over the pixels).

This module holds the frame-difference kernels (M0–M3), OR-pooling and the row folding that
every fused "emulate + OR-pool" kernel shares; the method-specific ones are in
:mod:`~nrtool.emulate._kernels_luma` (M4), :mod:`~nrtool.emulate._kernels_pydvs` (M5) and
:mod:`~nrtool.emulate._kernels_dvs` (the DVS model).

Every kernel writes the canonical int8 labels directly (``on_val``/``off_val`` already carry the
``record_off``/``off_as_on`` mapping, so no second pass is needed) and allocates nothing that
scales with the history. Plain numpy equivalents live in :mod:`nrtool.emulate.reference`; tests
and ``nrtool bench emulate`` check that both agree bit for bit.

**Numba's on-disk cache** (the one description for every kernel of nrtool outside ``snn``: these,
the AEDAT 4 / libcaer decoders of :mod:`nrtool.io.codecs`, the EVT decoders of :mod:`nrtool.io.evt`
and the Prophesee decoders of :mod:`nrtool.io.prophesee`). Every kernel is ``njit(cache=True)``
without a signature: nothing is compiled when a module is imported; the first call with a new
argument type compiles that specialisation (~0.5-5 s) and writes it to disk, and every later process
loads it instead. So kernels are compiled once per machine, on first use; ``make setup`` needs no
compile step.
Checked against numba 0.68 (``numba/core/caching.py``):

- **Where.** The first of: ``$NUMBA_CACHE_DIR/<folder>_<sha1 of the source folder>/`` when that
  variable is set; ``__pycache__/`` next to the source file when it is writable (an editable
  install, a checkout); else the user-wide ``~/.cache/numba/<folder>_<sha1>/``
  (``$XDG_CACHE_HOME/numba`` where that is set), e.g. for a read-only site-packages. Each
  function has an index ``<module>.<function>-<line>.py311.nbi`` and one ``….<k>.nbc`` per
  compiled signature. ``PYTHONDONTWRITEBYTECODE`` does not affect it.
- **When it is stale.** The index records a sha256 of the whole source file: editing the file
  recompiles its kernels on their next call (a reinstall of identical sources does not). Entries
  are keyed by signature, the function's bytecode and the CPU (target triple, CPU name and
  features), and the index by numba's version: a cache copied to another kind of machine, or
  left by another numba, is ignored (and rewritten), not misused.
- **What a cached start still costs.** Importing numba (~0.2 s) and, at the first kernel call of
  the process, numba's target initialisation and the cache load (~0.25 s on the 2-core
  development machine); ``nrtool bench startup`` measures the whole command. Modules that only
  sometimes need a kernel import numba inside the function that compiles it (``io``), so
  commands that never call one do not pay for it.

Per-channel codes: for channel value ``x`` (current) and ``y`` (previous), code bit 0 means
"this channel says ON" and bit 1 "this channel says OFF". A pixel's label is the AND of the codes
of its ``nch`` channels (the multi-channel "all channels" rule of ``algorithms.md`` §2.2); with
``nch = 1`` it is the code itself.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "blur_diff_pooled",
    "codes_affine",
    "codes_int",
    "codes_table",
    "diff_affine_pooled",
    "diff_int_pooled",
    "diff_table_pooled",
    "emit_pooled",
    "fold_codes",
    "or_pool",
    "pool_masks",
]


@njit(cache=True, nogil=True)
def _combine(s: np.ndarray, nch: int, on_val: np.int8, off_val: np.int8, out: np.ndarray) -> None:
    n = out.size
    if nch == 1:
        for i in range(n):
            m = s[i]
            out[i] = on_val if m == 1 else (off_val if m == 2 else np.int8(0))
    else:
        for i in range(n):
            m = s[3 * i] & s[3 * i + 1] & s[3 * i + 2]
            out[i] = on_val if m == 1 else (off_val if m == 2 else np.int8(0))


@njit(cache=True, nogil=True)
def codes_int(
    cur: np.ndarray,
    prev: np.ndarray,
    th: np.uint8,
    nch: int,
    on_val: np.int8,
    off_val: np.int8,
    out: np.ndarray,
) -> None:
    """Integer difference rule ``cur − prev > th`` (ON) / ``prev − cur > th`` (OFF) per channel.

    Args:
        cur: uint8, shape (n·nch,), current frame, flattened.
        prev: uint8, shape (n·nch,), previous frame, flattened.
        th: integer threshold 0…255 (``floor(θ)``: exact for integer differences).
        nch: 1 (gray) or 3 (all three channels must agree).
        on_val: label written for ON (1, or 0 when dropped).
        off_val: label written for OFF (−1, 1 for off_as_on, 0 when record_off is False).
        out: int8, shape (n,), written.
    """
    s = np.empty(cur.size, np.uint8)
    for k in range(cur.size):
        x = cur[k]
        y = prev[k]
        # Unsigned arithmetic only where it cannot wrap: this loop vectorises to byte lanes.
        up = (x > y) & (np.uint8(x - y) > th)
        dn = (y > x) & (np.uint8(y - x) > th)
        s[k] = np.uint8(up) | (np.uint8(dn) << np.uint8(1))
    _combine(s, nch, on_val, off_val, out)


@njit(cache=True, nogil=True)
def codes_affine(
    cur: np.ndarray,
    prev: np.ndarray,
    a_on: np.float32,
    b_on: np.float32,
    a_off: np.float32,
    b_off: np.float32,
    nch: int,
    on_val: np.int8,
    off_val: np.int8,
    out: np.ndarray,
) -> None:
    """Monotone rule ``cur > a_on·prev + b_on`` (ON) / ``cur < a_off·prev + b_off`` (OFF).

    A log-difference rule ``ln(c + 10) − ln(p + 10) > θ`` is ``c > e^θ (p + 10) − 10``; the caller
    verifies on all 256 × 256 value pairs that this float32 form decides exactly like the float64
    logarithms before using it (:func:`nrtool.emulate.frame_diff.LogRule`).
    """
    s = np.empty(cur.size, np.uint8)
    for k in range(cur.size):
        x = np.float32(cur[k])
        y = np.float32(prev[k])
        up = x > a_on * y + b_on
        dn = x < a_off * y + b_off
        s[k] = np.uint8(up) | (np.uint8(dn) << np.uint8(1))
    _combine(s, nch, on_val, off_val, out)


@njit(cache=True, nogil=True)
def codes_table(
    cur: np.ndarray,
    prev: np.ndarray,
    on_thr: np.ndarray,
    off_thr: np.ndarray,
    nch: int,
    on_val: np.int8,
    off_val: np.int8,
    out: np.ndarray,
) -> None:
    """Table rule ``cur >= on_thr[prev]`` (ON) / ``cur <= off_thr[prev]`` (OFF); the exact fallback.

    Args:
        cur: uint8, shape (n·nch,), current frame, flattened.
        prev: uint8, shape (n·nch,), previous frame, flattened.
        on_thr: int16, shape (256,), smallest current value that is ON (256: never).
        off_thr: int16, shape (256,), largest current value that is OFF (−1: never).
        nch: 1 or 3 channels.
        on_val: label written for ON.
        off_val: label written for OFF.
        out: int8, shape (n,), written.
    """
    s = np.empty(cur.size, np.uint8)
    for k in range(cur.size):
        x = np.int16(cur[k])
        y = prev[k]
        up = x >= on_thr[y]
        dn = x <= off_thr[y]
        s[k] = np.uint8(up) | (np.uint8(dn) << np.uint8(1))
    _combine(s, nch, on_val, off_val, out)


@njit(cache=True, nogil=True)
def or_pool(img: np.ndarray, fy: int, fx: int, out: np.ndarray) -> None:
    """OR-pooling by integer factors (``algorithms.md`` §4, ``resize = "max"``): ON wins.

    Args:
        img: int8, shape (H·fy, W·fx), labels −1/0/+1.
        fy: row factor.
        fx: column factor.
        out: int8, shape (H, W), written.
    """
    h, w = out.shape
    wi = img.shape[1]
    mx = np.empty(wi, np.int8)
    mn = np.empty(wi, np.int8)
    for i in range(h):
        r0 = img[i * fy]
        for c in range(wi):
            mx[c] = r0[c]
            mn[c] = r0[c]
        for u in range(1, fy):
            r = img[i * fy + u]
            for c in range(wi):
                x = r[c]
                mx[c] = max(mx[c], x)
                mn[c] = min(mn[c], x)
        for j in range(w):
            a = mx[j * fx]
            b = mn[j * fx]
            for v in range(1, fx):
                a = max(a, mx[j * fx + v])
                b = min(b, mn[j * fx + v])
            out[i, j] = 1 if a > 0 else (-1 if b < 0 else 0)


# --------------------------------------------------------------------------------------------
# Fused "emulate + OR-pool" kernels (stage E then stage P without the full-resolution image).
#
# Row by row, the per-channel codes of the kernels above are folded into a row accumulator
# ``acc`` (uint8, one byte per channel value of a row): ``acc[k] |= s[k] & s[k+1] & s[k+2]``
# for three channels, whose bytes at ``k = 3·c`` are the pixel codes of the all-channels rule
# (the other bytes mix neighbouring pixels and are never read). OR over the ``fy`` rows of a
# block, then over the ``fx`` pixels of each output cell, gives bit 0 = "some pixel is ON" and
# bit 1 = "some pixel is OFF"; ``pm``/``nm`` say which of those bits produce a +1 / −1 label
# under ``record_off``/``off_as_on`` and the cell is +1 if any positive label, else −1 if any
# negative one: OR-pooling with ON wins (:func:`or_pool`). With ``fy = fx = 1`` the output is
# the full-resolution event image itself. Every access is contiguous except the final read of
# one byte per output cell, so the passes vectorise; nothing of frame size is allocated.
# --------------------------------------------------------------------------------------------


def pool_masks(on_val: np.int8, off_val: np.int8) -> tuple[np.uint8, np.uint8]:
    """Return ``(pm, nm)``: code bits that give a +1 / −1 label (bit 0 ON, bit 1 OFF)."""
    pm = (1 if on_val > 0 else 0) | (2 if off_val > 0 else 0)
    nm = (1 if on_val < 0 else 0) | (2 if off_val < 0 else 0)
    return np.uint8(pm), np.uint8(nm)


@njit(cache=True, nogil=True, inline="always")
def fold_codes(s: np.ndarray, rw: int, nch: int, acc: np.ndarray) -> None:
    """OR one row's codes ``s`` (uint8, ``rw`` channel values) into ``acc`` (AND over channels)."""
    if nch == 1:
        for k in range(rw):
            acc[k] |= s[k]
    else:
        for k in range(rw - 2):
            acc[k] |= s[k] & s[k + 1] & s[k + 2]


@njit(cache=True, nogil=True, inline="always")
def emit_pooled(
    acc: np.ndarray, nch: int, fx: int, pm: np.uint8, nm: np.uint8, out_row: np.ndarray
) -> None:
    """Write one output row (int8) from the folded row ``acc``: OR over ``fx`` pixels, ON wins."""
    step = fx * nch
    if fx == 1:
        # Full resolution: one code per pixel, a loop without the inner reduction vectorises.
        for j in range(out_row.size):
            a = acc[j * nch]
            pos = (a & pm) != 0
            neg = (a & nm) != 0
            out_row[j] = np.int8(pos) - np.int8(neg & ~pos)
        return
    for j in range(out_row.size):
        b = j * step
        a = acc[b]
        for v in range(1, fx):
            a = a | acc[b + v * nch]
        pos = (a & pm) != 0
        neg = (a & nm) != 0
        out_row[j] = np.int8(pos) - np.int8(neg & ~pos)


@njit(cache=True, nogil=True)
def diff_int_pooled(
    cur: np.ndarray,
    prev: np.ndarray,
    w: int,
    th: np.uint8,
    nch: int,
    pm: np.uint8,
    nm: np.uint8,
    fy: int,
    fx: int,
    out: np.ndarray,
) -> None:
    """:func:`codes_int` fused with OR-pooling by ``(fy, fx)``.

    Args:
        cur: uint8, shape (H·W·nch,), current frame (or its gray/blurred version), flattened.
        prev: uint8, same shape, previous frame.
        w: frame width W in pixels.
        th: integer threshold (``floor(θ)``).
        nch: 1 or 3 channels.
        pm: code bits labelled +1 (:func:`pool_masks`).
        nm: code bits labelled −1.
        fy: row factor (H = out rows · fy).
        fx: column factor (W = out cols · fx).
        out: int8, shape (H / fy, W / fx), written.
    """
    rw = w * nch
    s = np.empty(rw, np.uint8)
    acc = np.empty(rw, np.uint8)
    for i in range(out.shape[0]):
        acc[:] = 0
        for u in range(fy):
            base = (i * fy + u) * rw
            c = cur[base : base + rw]
            p = prev[base : base + rw]
            for k in range(rw):
                x = c[k]
                y = p[k]
                up = (x > y) & (np.uint8(x - y) > th)
                dn = (y > x) & (np.uint8(y - x) > th)
                s[k] = np.uint8(up) | (np.uint8(dn) << np.uint8(1))
            fold_codes(s, rw, nch, acc)
        emit_pooled(acc, nch, fx, pm, nm, out[i])


@njit(cache=True, nogil=True)
def diff_affine_pooled(
    cur: np.ndarray,
    prev: np.ndarray,
    w: int,
    a_on: np.float32,
    b_on: np.float32,
    a_off: np.float32,
    b_off: np.float32,
    nch: int,
    pm: np.uint8,
    nm: np.uint8,
    fy: int,
    fx: int,
    out: np.ndarray,
) -> None:
    """:func:`codes_affine` fused with OR-pooling (arguments as :func:`diff_int_pooled`)."""
    rw = w * nch
    s = np.empty(rw, np.uint8)
    acc = np.empty(rw, np.uint8)
    for i in range(out.shape[0]):
        acc[:] = 0
        for u in range(fy):
            base = (i * fy + u) * rw
            c = cur[base : base + rw]
            p = prev[base : base + rw]
            for k in range(rw):
                x = np.float32(c[k])
                y = np.float32(p[k])
                up = x > a_on * y + b_on
                dn = x < a_off * y + b_off
                s[k] = np.uint8(up) | (np.uint8(dn) << np.uint8(1))
            fold_codes(s, rw, nch, acc)
        emit_pooled(acc, nch, fx, pm, nm, out[i])


@njit(cache=True, nogil=True)
def diff_table_pooled(
    cur: np.ndarray,
    prev: np.ndarray,
    w: int,
    on_thr: np.ndarray,
    off_thr: np.ndarray,
    nch: int,
    pm: np.uint8,
    nm: np.uint8,
    fy: int,
    fx: int,
    out: np.ndarray,
) -> None:
    """:func:`codes_table` fused with OR-pooling (arguments as :func:`diff_int_pooled`)."""
    rw = w * nch
    s = np.empty(rw, np.uint8)
    acc = np.empty(rw, np.uint8)
    for i in range(out.shape[0]):
        acc[:] = 0
        for u in range(fy):
            base = (i * fy + u) * rw
            for k in range(rw):
                x = np.int16(cur[base + k])
                y = prev[base + k]
                up = x >= on_thr[y]
                dn = x <= off_thr[y]
                s[k] = np.uint8(up) | (np.uint8(dn) << np.uint8(1))
            fold_codes(s, rw, nch, acc)
        emit_pooled(acc, nch, fx, pm, nm, out[i])


@njit(cache=True, nogil=True)
def blur_diff_pooled(
    cur: np.ndarray,
    prev_blur: np.ndarray,
    h: int,
    w: int,
    r: int,
    div_mul: int,
    div_shift: int,
    th: np.uint8,
    pm: np.uint8,
    nm: np.uint8,
    fy: int,
    fx: int,
    cur_blur: np.ndarray,
    out: np.ndarray,
) -> None:
    """M2: normalised box blur of ``cur`` (``cv2.blur`` semantics), M1 rule, OR-pooling, fused.

    The box of side ``k = 2r + 1`` is a running sum: per row, the column sums (uint16,
    ``k²·255 < 2^16``) gain the entering row and lose the leaving one, rows and columns
    outside the frame are mirrored without repeating the edge (``BORDER_REFLECT_101``, valid
    while ``r < H`` and ``r < W``), and the k horizontal neighbours of the same channel are
    added. The mean is rounded as OpenCV rounds it, ``round(S / k²) = ⌊(S + (k² − 1)/2) / k²⌋``
    (k² is odd, so there are no ties), computed as ``((S + (k² − 1)/2) · div_mul) >> div_shift``;
    the caller checks both against ``cv2.blur`` (:class:`nrtool.emulate.frame_diff.BoxBlur`).

    Args:
        cur: uint8, shape (H·W·3,), BGR, current frame, flattened.
        prev_blur: uint8, same shape, the blurred previous frame.
        h: frame height H.
        w: frame width W.
        r: box radius (k = 2r + 1).
        div_mul: magic multiplier of the division by k².
        div_shift: its shift.
        th: integer threshold ``floor(θ)``.
        pm: code bits labelled +1 (:func:`pool_masks`).
        nm: code bits labelled −1.
        fy: row factor.
        fx: column factor.
        cur_blur: uint8, shape (H·W·3,), written with the blurred current frame.
        out: int8, shape (H / fy, W / fx), written.
    """
    rw = w * 3
    off = r * 3
    col = np.zeros((w + 2 * r) * 3, np.uint16)
    s = np.empty(rw, np.uint8)
    acc = np.empty(rw, np.uint8)
    half = np.uint16(((2 * r + 1) * (2 * r + 1)) // 2)
    mul = np.uint64(div_mul)
    sh = np.uint64(div_shift)
    for y in range(h):
        c = col[off : off + rw]
        if y == 0:
            for dy in range(-r, r + 1):
                b = (-dy if dy < 0 else dy) * rw
                src = cur[b : b + rw]
                for k in range(rw):
                    c[k] = np.uint16(c[k] + np.uint16(src[k]))
        else:
            ya = y + r
            ya = 2 * (h - 1) - ya if ya >= h else ya
            yr = y - 1 - r
            yr = -yr if yr < 0 else yr
            a = cur[ya * rw : ya * rw + rw]
            b2 = cur[yr * rw : yr * rw + rw]
            for k in range(rw):
                c[k] = np.uint16(c[k] + np.uint16(a[k]) - np.uint16(b2[k]))
        for p in range(1, r + 1):
            for ch in range(3):
                col[(r - p) * 3 + ch] = col[(r + p) * 3 + ch]
                col[(r + w - 1 + p) * 3 + ch] = col[(r + w - 1 - p) * 3 + ch]
        o = cur_blur[y * rw : y * rw + rw]
        pv = prev_blur[y * rw : y * rw + rw]
        if r == 2:
            # The paper's 5×5 box: taps unrolled (the general loop below gives the same sums).
            for k in range(rw):
                sv = np.uint16(col[k] + col[k + 3] + col[k + 6] + col[k + 9] + col[k + 12])
                # ⌊(S + 12) / 25⌋ with constants, so that LLVM keeps 32-bit lanes.
                o[k] = np.uint8(((sv + np.uint16(12)) * 5243) >> 17)
        else:
            for k in range(rw):
                sv = col[k]
                for d in range(1, 2 * r + 1):
                    sv = np.uint16(sv + col[k + 3 * d])
                o[k] = np.uint8((np.uint64(sv + half) * mul) >> sh)
        u = y % fy
        if u == 0:
            acc[:] = 0
        for k in range(rw):
            x = o[k]
            yv = pv[k]
            up = (x > yv) & (np.uint8(x - yv) > th)
            dn = (yv > x) & (np.uint8(yv - x) > th)
            s[k] = np.uint8(up) | (np.uint8(dn) << np.uint8(1))
        fold_codes(s, rw, 3, acc)
        if u == fy - 1:
            emit_pooled(acc, 3, fx, pm, nm, out[y // fy])
