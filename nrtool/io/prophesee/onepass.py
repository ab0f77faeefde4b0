"""One-pass EVT decode kernels for a whole-stream read of a Prophesee RAW file.

Each kernel decodes straight into the chunk buffer and proves the chunk valid in the same pass
(see the comment below); :class:`nrtool.io.prophesee.raw.PropheseeRawRecording` uses them when
no time window is asked for. The resumable count/decode pair of :mod:`nrtool.io.evt` serves
windows and internal passes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["FAST_STATE_LEN", "fast_kernel"]

#: length of a one-pass kernel's state: the stream state of :data:`nrtool.io.evt.EVT_ENCODINGS`
#: (6 / 9 values), then the previous event's t and the repair flag
FAST_STATE_LEN = {"evt 2.0": 8, "evt 3.0": 11}


# ---------------------------------------------------------------- one-pass (fast) kernels
# The whole-stream read (no time window) decodes in one pass, straight into the chunk buffer:
# no count pass. The kernel stops *before* an event word once ``lim`` events are in the
# buffer (an EVT 3.0 vector is never split, so the buffer holds ``lim + 11``) or before a
# trigger once the trigger buffer is full, and returns where it stopped; ``st`` resumes it
# there. In the same pass it gathers what the chunker and EventArray would check afterwards:
# the max x and y it wrote (the caller drops events outside the sensor only when one is out)
# and a "repair" flag raised by any event earlier than the one before it, so a chunk whose
# flag is clear is proven time-ordered and is built without re-validation. (Dropping in the
# kernel or tracking a running max costs twice as much as these branch-free tracks.)
# Indices are unsigned: numba then emits no negative-index wraparound on each access, which
# costs a third of the loop. Fast state: the stream state above (6 / 9 values), then the
# previous event's t (µs; times are >= 0, so 0 before the first) and the repair flag.


def _evt2_fast_py(
    w: Any,
    i: Any,
    st: Any,
    x: Any,
    y: Any,
    t: Any,
    p: Any,
    k: Any,
    lim: Any,
    tt: Any,
    tv: Any,
    tid: Any,
) -> Any:  # pragma: no cover - compiled by numba
    tb = st[0]
    last = st[1]
    wrap = st[2]
    have = st[3]
    unk = st[4]
    before = st[5]
    tp = st[6]
    bad = st[7] != 0
    one = np.uint64(1)
    i = np.uint64(i)
    k = np.uint64(k)
    lim = np.uint64(lim)
    # a word holds at most one event: stopping after lim - k words keeps the buffer check
    # out of the loop
    n = min(np.uint64(w.shape[0]), i + (lim - k))
    tcap = tt.shape[0]
    m = 0
    acc = 0  # OR of the steps t - previous t: negative when one stepped back
    xm = 0
    ym = 0
    while i < n and not have:
        # before the first TIME_HIGH: no time base, events and triggers are dropped
        v = w[i]
        typ = v >> 28
        if typ <= 1:
            before += 1
        elif typ == 0x8:
            last = np.int64(v & 0xFFFFFFF)
            have = 1
            tb = last << 6
        elif typ != 0xA and typ != 0xE and typ != 0xF:
            unk += 1
        i += one
    stop: Any = n  # where the loop ends: n, or a trigger that did not fit
    # (a for loop: LLVM compiles it 15-30% faster than the equivalent while loop)
    for q in range(i, n):  # the time base is known: no per-word check of it
        v = w[q]
        typ = v >> 28
        if typ <= 1:
            xx = (v >> 11) & 0x7FF
            yy = v & 0x7FF
            tk = tb + ((v >> 22) & 0x3F)
            x[k] = xx
            y[k] = yy
            t[k] = tk
            p[k] = typ
            k += one
            acc |= tk - tp
            tp = tk
            xm = max(xm, xx)
            ym = max(ym, yy)
        elif typ == 0x8:
            raw = np.int64(v & 0xFFFFFFF)
            if raw < last and last - raw > (1 << 27):
                wrap += 1 << 28  # the 34-bit time wrapped (every 4.77 h)
            last = raw
            tb = (wrap + raw) << 6
        elif typ == 0xA:
            if m == tcap:
                stop = q
                break
            tt[m] = tb + ((v >> 22) & 0x3F)
            tv[m] = v & 1
            tid[m] = (v >> 8) & 0x1F
            m += 1
        elif typ != 0xE and typ != 0xF:
            unk += 1
    i = stop
    st[0] = tb
    st[1] = last
    st[2] = wrap
    st[3] = have
    st[4] = unk
    st[5] = before
    st[6] = tp
    st[7] = bad or acc < 0
    return np.int64(i), np.int64(k), m, xm, ym


def _evt3_fast_py(
    w: Any,
    i: Any,
    st: Any,
    x: Any,
    y: Any,
    t: Any,
    p: Any,
    k: Any,
    lim: Any,
    tt: Any,
    tv: Any,
    tid: Any,
) -> Any:  # pragma: no cover - compiled by numba
    yy = st[0]
    bx = st[1]
    pol = st[2]
    th = st[3]
    tl = st[4]
    wrap = st[5]
    have = st[6]
    unk = st[7]
    before = st[8]
    tp = st[9]
    bad = st[10] != 0
    tb = wrap + (th << 12)
    one = np.uint64(1)
    i = np.uint64(i)
    k = np.uint64(k)
    lim = np.uint64(lim)
    n = np.uint64(w.shape[0])
    tcap = tt.shape[0]
    m = 0
    acc = 0  # as in the EVT 2.0 kernel
    xm: Any = 0
    ym: Any = 0
    stop: Any = n  # where the loop ends: n, or an event or trigger that did not fit
    for q in range(i, n):  # a for loop (see the EVT 2.0 kernel)
        v = np.int64(w[q])
        typ = v >> 12
        if typ == 0x2:
            if k >= lim:
                stop = q
                break
            if have:
                xx = v & 0x7FF
                tk = tb + tl
                x[k] = xx
                y[k] = yy
                p[k] = (v >> 11) & 1
                t[k] = tk
                k += one
                acc |= tk - tp
                tp = tk
                xm = max(xm, xx)
                ym = max(ym, yy)
            else:
                before += 1
        elif typ == 0x0:
            yy = v & 0x7FF
        elif typ == 0x4 or typ == 0x5:
            nb = 12 if typ == 0x4 else 8
            msk = v & ((1 << nb) - 1)
            if have:
                if msk:
                    if k >= lim:  # the whole vector goes in the next chunk (never split)
                        stop = q
                        break
                    tk = tb + tl
                    acc |= tk - tp
                    tp = tk
                    ym = max(ym, yy)
                    b = 0
                    while msk:
                        if msk & 1:
                            x[k] = bx + b
                            y[k] = yy
                            p[k] = pol
                            t[k] = tk
                            k += one
                            xm = max(xm, bx + b)
                        msk >>= 1
                        b += 1
            else:
                while msk:
                    msk &= msk - 1
                    before += 1
            bx += nb
        elif typ == 0x3:
            bx = v & 0x7FF
            pol = (v >> 11) & 1
        elif typ == 0x6:
            tl = v & 0xFFF
        elif typ == 0x8:
            nth = v & 0xFFF
            if have and nth < th and th - nth > 2048:
                wrap += 1 << 24  # the 24-bit sensor time wrapped (every 16.777 s)
            th = nth
            have = 1
            tb = wrap + (th << 12)
        elif typ == 0xA:
            if have:
                if m == tcap:
                    stop = q
                    break
                tt[m] = tb + tl
                tv[m] = v & 1
                tid[m] = (v >> 8) & 0xF
                m += 1
        elif typ != 0x7 and typ != 0xE and typ != 0xF:
            unk += 1
    i = stop
    st[0] = yy
    st[1] = bx
    st[2] = pol
    st[3] = th
    st[4] = tl
    st[5] = wrap
    st[6] = have
    st[7] = unk
    st[8] = before
    st[9] = tp
    st[10] = bad or acc < 0
    return np.int64(i), np.int64(k), m, xm, ym


_FAST_PY = {"evt 2.0": _evt2_fast_py, "evt 3.0": _evt3_fast_py}
_FAST_KERNELS: dict[str, Any] = {}


def fast_kernel(encoding: str) -> Any:
    """The compiled one-pass kernel of ``encoding`` (numba, cached on disk)."""
    fn = _FAST_KERNELS.get(encoding)
    if fn is None:
        import numba

        fn = numba.njit(cache=True, nogil=True)(_FAST_PY[encoding])
        _FAST_KERNELS[encoding] = fn
    return fn
