"""Compiled hot loops of the emulators (numba, single-threaded, one pass over the pixels).

Every kernel writes the canonical int8 labels directly (``on_val``/``off_val`` already carry the
``record_off``/``off_as_on`` mapping, so no second pass is needed) and allocates nothing that
scales with the history. Plain numpy equivalents live in :mod:`nrtool.emulate.reference`; tests
and ``nrtool bench emulate`` check that both agree bit for bit.

**Numba's on-disk cache** (the one description for every kernel of nrtool outside ``snn``: these,
the AEDAT 4 / EVT decoders of :mod:`nrtool.io.messages` and the Prophesee decoders of
:mod:`nrtool.io.prophesee`). Every kernel is ``njit(cache=True)`` without a signature: nothing is
compiled when a module is imported; the first call with a new argument type compiles that
specialisation (~0.5-5 s) and writes it to disk, and every later process loads it instead. So
kernels are compiled once per machine, on first use; ``make setup`` needs no compile step.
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
    "dvs_interval",
    "luma1000",
    "luma_log",
    "luma_log_pooled",
    "or_pool",
    "pool_masks",
    "pydvs_pooled",
    "pydvs_step",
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


@njit(cache=True, nogil=True)
def dvs_interval(
    d0: np.ndarray,
    d1: np.ndarray,
    th_on: np.ndarray,
    th_off: np.ndarray,
    t_mem: np.ndarray,
    t_prev: int,
    t_cur: int,
    refractory_us: int,
    timestamps: int,
    shot_idx: np.ndarray,
    shot_t: np.ndarray,
    shot_pol: np.ndarray,
    on_val: np.int8,
    off_val: np.int8,
    shift_out: np.ndarray,
    image: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """DVS pixel model over one frame interval ``(t_prev, t_cur]`` (see :mod:`nrtool.emulate.dvs`).

    The residual ``e(t) = L(t) − B(t)`` of each pixel (log intensity minus memorised reference,
    leak included) moves linearly from ``d0`` at ``t_prev`` to ``d1`` at ``t_cur``. Events are
    emitted in time order: the next ON event when ``e − shift ≥ θ_on``, OFF when
    ``e − shift ≤ −θ_off`` (``shift = n_on·θ_on − n_off·θ_off`` of this interval), stamped where
    the line crosses the level (``timestamps = 0``), at ``k / n_max`` of the interval
    (``1``, v2e's spreading) or at ``t_cur`` (``2``). An event inside the refractory period of the
    pixel's previous event is delayed to its end, or left pending (the reference is not moved)
    when that end is after ``t_cur``. Shot-noise events (sorted by pixel) are merged in time
    order; they obey and restart the refractory period but do not move the reference.

    Args:
        d0: float64, shape (n,), residual at ``t_prev`` (ln units).
        d1: float64, shape (n,), residual at ``t_cur``.
        th_on: float64, shape (n,), per-pixel ON thresholds.
        th_off: float64, shape (n,), per-pixel OFF thresholds.
        t_mem: int64 µs, shape (n,), time of each pixel's last event; updated in place.
        t_prev: previous frame time, µs.
        t_cur: current frame time, µs.
        refractory_us: refractory period, µs.
        timestamps: 0 linear, 1 uniform (v2e), 2 frame.
        shot_idx: int64, shape (k,), pixel of each shot-noise event, non-decreasing.
        shot_t: int64 µs, shape (k,), its time in ``(t_prev, t_cur]``.
        shot_pol: int8, shape (k,), ±1.
        on_val: event-image label of ON.
        off_val: event-image label of OFF.
        shift_out: float64, shape (n,), written: net reference change of this interval.
        image: int8, shape (n,), written: ON if any ON event, else OFF if any OFF (on_wins).

    Returns:
        ``(t, idx, pol)``: int64 µs, int64 pixel index, int8 ±1 of the emitted events, in pixel
        order and per pixel in time order (the caller sorts by time).
    """
    n = d0.size
    dt = t_cur - t_prev
    cap = max(1024, n // 8)
    out_t = np.empty(cap, np.int64)
    out_i = np.empty(cap, np.int64)
    out_p = np.empty(cap, np.int8)
    count = 0
    sp = 0
    ks = shot_idx.size
    # v2e's uniform spreading divides the interval by the largest event count of any pixel.
    n_max = 1
    if timestamps == 1:
        for i in range(n):
            a = d1[i] / th_on[i] if d1[i] > 0 else -d1[i] / th_off[i]
            n_max = max(n_max, int(a))
    for i in range(n):
        a0 = d0[i]
        a1 = d1[i]
        on_t = th_on[i]
        off_t = th_off[i]
        n_on = 0
        n_off = 0
        tm = t_mem[i]
        any_on = False
        any_off = False
        while sp < ks and shot_idx[sp] < i:
            sp += 1
        if -off_t < a1 < on_t and not (sp < ks and shot_idx[sp] == i):
            # The common case: no level reached and no shot event; nothing to do.
            shift_out[i] = 0.0
            image[i] = 0
            continue
        guard = 0
        while guard < 100000:
            guard += 1
            shift = n_on * on_t - n_off * off_t
            r1 = a1 - shift
            pol = 0
            level = 0.0
            if r1 >= on_t:
                pol = 1
                level = shift + on_t
            elif r1 <= -off_t:
                pol = -1
                level = shift - off_t
            t_ev = t_cur
            if pol != 0:
                if timestamps == 0:
                    f = (level - a0) / (a1 - a0) if a1 != a0 else 0.0
                    f = min(max(f, 0.0), 1.0)
                    t_ev = t_prev + int(np.floor(f * dt + 0.5))
                elif timestamps == 1:
                    k = n_on + n_off + 1
                    t_ev = t_prev + (dt * min(k, n_max)) // n_max
                if dt > 0:
                    t_ev = min(max(t_ev, t_prev + 1), t_cur)
                t_ev = max(t_ev, tm + refractory_us)
                if t_ev > t_cur:
                    pol = 0  # still in the refractory period at t_cur: pending
            if sp < ks and shot_idx[sp] == i and (pol == 0 or shot_t[sp] < t_ev):
                ts = shot_t[sp]
                sgn = shot_pol[sp]
                sp += 1
                if ts - tm >= refractory_us:
                    if count == out_t.size:
                        out_t = np.concatenate((out_t, np.empty(out_t.size, np.int64)))
                        out_i = np.concatenate((out_i, np.empty(out_i.size, np.int64)))
                        out_p = np.concatenate((out_p, np.empty(out_p.size, np.int8)))
                    out_t[count] = ts
                    out_i[count] = i
                    out_p[count] = sgn
                    count += 1
                    tm = ts
                    # Noise events leave the reference alone (v2e labels them as noise).
                    if sgn > 0:
                        any_on = True
                    else:
                        any_off = True
                continue
            if pol == 0:
                break
            if count == out_t.size:
                out_t = np.concatenate((out_t, np.empty(out_t.size, np.int64)))
                out_i = np.concatenate((out_i, np.empty(out_i.size, np.int64)))
                out_p = np.concatenate((out_p, np.empty(out_p.size, np.int8)))
            out_t[count] = t_ev
            out_i[count] = i
            out_p[count] = np.int8(pol)
            count += 1
            tm = t_ev
            if pol > 0:
                n_on += 1
                any_on = True
            else:
                n_off += 1
                any_off = True
        t_mem[i] = tm
        shift_out[i] = n_on * on_t - n_off * off_t
        image[i] = on_val if any_on else (off_val if any_off else np.int8(0))
    return out_t[:count], out_i[:count], out_p[:count]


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
def _fold(s: np.ndarray, rw: int, nch: int, acc: np.ndarray) -> None:
    if nch == 1:
        for k in range(rw):
            acc[k] |= s[k]
    else:
        for k in range(rw - 2):
            acc[k] |= s[k] & s[k + 1] & s[k + 2]


@njit(cache=True, nogil=True, inline="always")
def _emit(
    acc: np.ndarray, nch: int, fx: int, pm: np.uint8, nm: np.uint8, out_row: np.ndarray
) -> None:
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
            _fold(s, rw, nch, acc)
        _emit(acc, nch, fx, pm, nm, out[i])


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
            _fold(s, rw, nch, acc)
        _emit(acc, nch, fx, pm, nm, out[i])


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
            _fold(s, rw, nch, acc)
        _emit(acc, nch, fx, pm, nm, out[i])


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
            _fold(s, w, 1, acc)
        _emit(acc, 1, fx, pm, nm, out[i])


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
            _fold(s, w, 1, acc)
        _emit(acc, 1, fx, pm, nm, out[i])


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
        _fold(s, rw, 3, acc)
        if u == fy - 1:
            _emit(acc, 3, fx, pm, nm, out[y // fy])
