"""Compiled kernel of the DVS pixel model (:mod:`nrtool.emulate.dvs`): one frame interval.

Conventions and numba's on-disk cache: :mod:`nrtool.emulate._kernels`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["dvs_interval"]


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
