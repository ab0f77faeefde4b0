r"""Prophesee / Metavision files: RAW (EVT 2.0 and EVT 3.0) and DAT, streamed with bounded memory.

**RAW** (``.raw``): an ASCII header of ``%`` lines — ``% evt 2.0`` / ``% evt 3.0`` (Metavision
2.x) or ``% format EVT3;height=720;width=1280`` (3.x and later, which also ends the header with
``% end``), the serial number, the plugin (camera) name — followed by the sensor's raw words,
little-endian:

- **EVT 2.0** (Prophesee "EVT 2.0 Format"): 32-bit words, type in bits 31..28. ``CD_OFF`` 0x0
  and ``CD_ON`` 0x1: time-low bits 27..22 (6 bits), x bits 21..11, y bits 10..0 (11 bits each);
  ``EVT_TIME_HIGH`` 0x8: bits 27..0, the time bits 33..6; ``EXT_TRIGGER`` 0xA: time-low 27..22,
  id bits 12..8, value bit 0; ``OTHERS`` 0xE and ``CONTINUED`` 0xF are skipped. The 34-bit
  time (4.77 h) is unwrapped.
- **EVT 3.0** (``formats.md`` §7, event_camera_msgs ``evt3``): 16-bit words, type in bits
  15..12; ``ADDR_Y``, ``ADDR_X``, ``VECT_BASE_X``, ``VECT_12``, ``VECT_8``, ``TIME_LOW``,
  ``TIME_HIGH``, ``EXT_TRIGGER``. Time is 24 bits and **wraps every 16.777 s**: a TIME_HIGH
  more than half its range below the previous one adds 2²⁴ µs (the rule of
  :func:`nrtool.io.messages.decode_evt3`).

Both are decoded by compiled numba state machines (compiled on first use, cached on disk as
described in :mod:`nrtool.emulate._kernels`) that resume at any word, so the file is read in
blocks of ``_BLOCK_BYTES``: memory is bounded by the block and the chunk size,
never by the file. A whole-stream read decodes each block in one pass straight into the chunk
buffer, and the same pass proves the chunk time-ordered and inside the sensor, so it is built
without re-validation; a chunk it cannot prove is dropped-outside / re-sorted / clamped exactly
as the shared :class:`~nrtool.io._chunks.EventChunker` does (same chunks, same warnings). A
time window goes through the chunker itself, which also stops reading past the window.
(Blocks are read with ``readinto`` into one buffer rather than memory-mapped: a map of a
many-GB file would count against an address-space limit.) Events before the first TIME_HIGH
have no time base and are dropped, as Metavision's decoders do; words of reserved types are
skipped; a trailing partial word is ignored. Each repair is one
:class:`~nrtool.io._chunks.ReaderWarning`.

**DAT** (Prophesee "DAT File Format"): ``%`` header lines (``% Version 2``, ``% Width 640``,
``% Height 480``), then one byte of event type (0x00 Event2d, 0x0C EventCD; 0x0E external
triggers is refused) and one byte of event size (8), then 8-byte records: uint32 t µs and a
uint32 with x in bits 13..0, y in bits 27..14 and the polarity in bits 31..28 (> 0 is ON).
The uint32 time is unwrapped (+2³² after a backward jump of more than 2³¹ µs). Decoded with
numpy, block by block.

**Geometry**: the header's ``format`` ``width``/``height``, ``% geometry WxH`` or DAT
``Width``/``Height``; else the camera (``plugin_name`` / ``sensor_generation``: Gen3 640×480,
Gen4/IMX636 1280×720, GenX320 320×320); else one pass over the data gives max + 1, with a
warning. A header geometry outside the format's address space (2048×2048 for EVT, 16384×16384
for DAT) is ignored with a warning. Timestamps are the sensor's µs since camera start.
"""

from __future__ import annotations

import stat
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, warn_reader
from nrtool.io.base import Recording, StreamInfo
from nrtool.io.detect import PercentHeader, parse_percent_header

__all__ = [
    "TRIGGER_DTYPE",
    "PropheseeDatRecording",
    "PropheseeRawRecording",
    "decode_evt2_words",
    "decode_evt3_words",
]

_BLOCK_BYTES = 1 << 20  # 1 MiB per read: 256 Ki EVT 2.0 words, 512 Ki EVT 3.0 words
_PIECE = 1 << 18  # events per piece for the internal passes (geometry, first time, triggers)
_TRIG_CAP = 1 << 14  # triggers per decode call
_MAX_HEADER = 1 << 20  # real headers are < 4 kB; a MiB of '%' lines is not a Prophesee file
_FIRST_READ = 1 << 16  # the header is parsed from this much, read further only if it is longer
_EVT_MAX_SIDE = 2048  # 11-bit addresses
_DAT_MAX_SIDE = 16384  # 14-bit addresses

#: External triggers: t (int64 µs), value (uint8, 1 = rising), id (uint8 channel).
TRIGGER_DTYPE = np.dtype([("t", np.int64), ("value", np.uint8), ("id", np.uint8)])

U16 = NDArray[np.uint16]
I64 = NDArray[np.int64]
U8 = NDArray[np.uint8]


# ================================================================== compiled decoders
# Each encoding has a *count* kernel (how many events and triggers the words [i, j) hold, with
# j chosen so that the events fit ``lim``) and a *decode* kernel that writes exactly those
# into caller-provided arrays (the chunk buffer itself: no intermediate copy). Both resume at
# any word; the decode kernel carries the stream state in ``st``.


def _evt2_count_py(w: Any, i: int, have: int, lim: int, tlim: int) -> Any:  # pragma: no cover
    n = w.shape[0]
    if have:
        # the usual case, the rest of the block fits: a branch-free pass (SIMD)
        k = 0
        m = 0
        for q in range(i, n):
            typ = w[q] >> 28
            k += typ <= 1
            m += typ == 0xA
        if k <= lim and m <= tlim:
            return n, k, m
    k = 0
    m = 0
    while i < n:
        typ = w[i] >> 28
        if typ <= 1:
            if have:
                if k == lim:
                    break
                k += 1
        elif typ == 0x8:
            have = 1
        elif typ == 0xA and have:
            if m == tlim:
                break
            m += 1
        i += 1
    return i, k, m


def _evt2_py(
    w: Any, i: int, j: int, st: Any, x: Any, y: Any, t: Any, p: Any, tt: Any, tv: Any, tid: Any
) -> Any:  # pragma: no cover - compiled by numba
    # st: 0 time base (µs, bits 33..6 incl. wraps), 1 last raw TIME_HIGH, 2 wrap offset (in
    #     TIME_HIGH units), 3 have TIME_HIGH, 4 unknown words, 5 events before TIME_HIGH
    tb = st[0]
    last = st[1]
    wrap = st[2]
    have = st[3]
    unk = st[4]
    before = st[5]
    cap = x.shape[0]
    tcap = tt.shape[0]
    k = 0
    m = 0
    if have:
        # the usual case, the time base is known: no per-word check of it
        for q in range(i, j):
            v = w[q]
            typ = v >> 28
            if typ <= 1:
                if k == cap:  # never with the count kernel's j; a guard, not a path
                    break
                x[k] = (v >> 11) & 0x7FF
                y[k] = v & 0x7FF
                t[k] = tb + ((v >> 22) & 0x3F)
                p[k] = typ
                k += 1
            elif typ == 0x8:
                raw = np.int64(v & 0xFFFFFFF)
                if raw < last and last - raw > (1 << 27):
                    wrap += 1 << 28  # the 34-bit time wrapped (every 4.77 h)
                last = raw
                tb = (wrap + raw) << 6
            elif typ == 0xA:
                if m < tcap:
                    tt[m] = tb + ((v >> 22) & 0x3F)
                    tv[m] = v & 1
                    tid[m] = (v >> 8) & 0x1F
                    m += 1
            elif typ != 0xE and typ != 0xF:
                unk += 1
        i = j
    while i < j:
        v = w[i]
        i += 1
        typ = v >> 28
        if typ <= 1:
            if have:
                if k == cap:  # never with the count kernel's j; a guard, not a path
                    break
                x[k] = (v >> 11) & 0x7FF
                y[k] = v & 0x7FF
                t[k] = tb + ((v >> 22) & 0x3F)
                p[k] = typ
                k += 1
            else:
                before += 1
        elif typ == 0x8:
            raw = np.int64(v & 0xFFFFFFF)
            if have and raw < last and last - raw > (1 << 27):
                wrap += 1 << 28  # the 34-bit time wrapped (every 4.77 h)
            last = raw
            have = 1
            tb = (wrap + raw) << 6
        elif typ == 0xA:
            if have and m < tcap:
                tt[m] = tb + ((v >> 22) & 0x3F)
                tv[m] = v & 1
                tid[m] = (v >> 8) & 0x1F
                m += 1
        elif typ != 0xE and typ != 0xF:
            unk += 1
    st[0] = tb
    st[1] = last
    st[2] = wrap
    st[3] = have
    st[4] = unk
    st[5] = before
    return k, m


def _evt3_count_py(w: Any, i: int, have: int, lim: int, tlim: int) -> Any:  # pragma: no cover
    k = 0
    m = 0
    n = w.shape[0]
    while i < n:
        v = w[i]
        typ = v >> 12
        if typ == 0x2:
            if have:
                if k >= lim:
                    break
                k += 1
        elif typ == 0x4 or typ == 0x5:
            if have:
                msk = v & (0xFFF if typ == 0x4 else 0xFF)
                c = 0
                while msk:
                    msk &= msk - 1
                    c += 1
                # a vector is never split: the first word of a call always goes in
                if k and k + c > lim:
                    break
                k += c
        elif typ == 0x8:
            have = 1
        elif typ == 0xA and have:
            if m == tlim:
                break
            m += 1
        i += 1
    return i, k, m


def _evt3_py(
    w: Any, i: int, j: int, st: Any, x: Any, y: Any, t: Any, p: Any, tt: Any, tv: Any, tid: Any
) -> Any:  # pragma: no cover - compiled by numba
    # st: 0 y, 1 base x, 2 vector polarity, 3 TIME_HIGH (12 bits), 4 TIME_LOW, 5 wrap offset
    #     (µs), 6 have TIME_HIGH, 7 unknown words, 8 events before TIME_HIGH
    yy = st[0]
    bx = st[1]
    pol = st[2]
    th = st[3]
    tl = st[4]
    wrap = st[5]
    have = st[6]
    unk = st[7]
    before = st[8]
    tb = wrap + (th << 12)
    cap = x.shape[0]
    tcap = tt.shape[0]
    k = 0
    m = 0
    while i < j:
        v = np.int64(w[i])
        i += 1
        typ = v >> 12
        if typ == 0x2:
            if have:
                if k == cap:  # guard only (see the count kernel)
                    break
                x[k] = v & 0x7FF
                y[k] = yy
                p[k] = (v >> 11) & 1
                t[k] = tb + tl
                k += 1
            else:
                before += 1
        elif typ == 0x0:
            yy = v & 0x7FF
        elif typ == 0x4 or typ == 0x5:
            nb = 12 if typ == 0x4 else 8
            msk = v & ((1 << nb) - 1)
            if have:
                tnow = tb + tl
                b = 0
                while msk and k < cap:
                    if msk & 1:
                        x[k] = bx + b
                        y[k] = yy
                        p[k] = pol
                        t[k] = tnow
                        k += 1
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
            if have and m < tcap:
                tt[m] = tb + tl
                tv[m] = v & 1
                tid[m] = (v >> 8) & 0xF
                m += 1
        elif typ != 0x7 and typ != 0xE and typ != 0xF:
            unk += 1
    st[0] = yy
    st[1] = bx
    st[2] = pol
    st[3] = th
    st[4] = tl
    st[5] = wrap
    st[6] = have
    st[7] = unk
    st[8] = before
    return k, m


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


_KERNELS: dict[str, Any] = {}
_KERNEL_PY = {
    "evt 2.0": (_evt2_count_py, _evt2_py),
    "evt 3.0": (_evt3_count_py, _evt3_py),
}
_STATE_LEN = {"evt 2.0": 6, "evt 3.0": 9}
_WORD: dict[str, np.dtype[Any]] = {"evt 2.0": np.dtype("<u4"), "evt 3.0": np.dtype("<u2")}
_HAVE = {"evt 2.0": 3, "evt 3.0": 6}  # state index of "a TIME_HIGH was seen"
_UNKNOWN = {"evt 2.0": 4, "evt 3.0": 7}  # state index of the unknown-word count
_BEFORE = {"evt 2.0": 5, "evt 3.0": 8}  # state index of the events before TIME_HIGH
_FAST_PY = {"evt 2.0": _evt2_fast_py, "evt 3.0": _evt3_fast_py}
_FAST_KERNELS: dict[str, Any] = {}
_FAST_STATE_LEN = {"evt 2.0": 8, "evt 3.0": 11}
_PER_WORD = {"evt 2.0": 1, "evt 3.0": 12}  # at most this many events per word (a vector)


def _kernels(encoding: str) -> tuple[Any, Any]:
    """The compiled (count, decode) kernels of ``encoding`` (numba, cached on disk)."""
    fns = _KERNELS.get(encoding)
    if fns is None:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        fns = tuple(jit(f) for f in _KERNEL_PY[encoding])
        _KERNELS[encoding] = fns
    return fns[0], fns[1]


def _fast_kernel(encoding: str) -> Any:
    """The compiled one-pass kernel of ``encoding`` (numba, cached on disk)."""
    fn = _FAST_KERNELS.get(encoding)
    if fn is None:
        import numba

        fn = numba.njit(cache=True, nogil=True)(_FAST_PY[encoding])
        _FAST_KERNELS[encoding] = fn
    return fn


def _decode_words(
    encoding: str, words: NDArray[Any], state: I64 | None
) -> tuple[U16, U16, I64, U8, NDArray[np.void], I64]:
    st = np.zeros(_STATE_LEN[encoding], np.int64) if state is None else state
    count, decode = _kernels(encoding)
    big = np.iinfo(np.int64).max
    _j, n, m = count(words, 0, int(st[_HAVE[encoding]]), big, big)
    x, y = np.empty(n, np.uint16), np.empty(n, np.uint16)
    t, p = np.empty(n, np.int64), np.empty(n, np.uint8)
    tt, tv, tid = np.empty(m, np.int64), np.empty(m, np.uint8), np.empty(m, np.uint8)
    k, mm = decode(words, 0, len(words), st, x, y, t, p, tt, tv, tid)
    return x[:k], y[:k], t[:k], p[:k], _triggers(tt[:mm], tv[:mm], tid[:mm]), st


def decode_evt2_words(
    words: NDArray[np.uint32], state: I64 | None = None
) -> tuple[U16, U16, I64, U8, NDArray[np.void], I64]:
    """Decode EVT 2.0 words in one call (stateful across calls through ``state``).

    Args:
        words: little-endian 32-bit words, shape (n,).
        state: int64 (6,) decoder state returned by the previous call, or None.

    Returns:
        x, y (uint16), t (int64 µs, unwrapped), p (uint8, 1 = ON), each (k,); the triggers
        (:data:`TRIGGER_DTYPE`, (m,)); and the state to pass to the next call.
    """
    return _decode_words("evt 2.0", np.asarray(words, "<u4"), state)


def decode_evt3_words(
    words: NDArray[np.uint16], state: I64 | None = None
) -> tuple[U16, U16, I64, U8, NDArray[np.void], I64]:
    """Decode EVT 3.0 words in one call (stateful across calls through ``state``).

    Args:
        words: little-endian 16-bit words, shape (n,).
        state: int64 (9,) decoder state returned by the previous call, or None.

    Returns:
        As :func:`decode_evt2_words` (times unwrapped across the 24-bit wrap).
    """
    return _decode_words("evt 3.0", np.asarray(words, "<u2"), state)


def _triggers(tt: I64, tv: U8, tid: U8) -> NDArray[np.void]:
    out = np.empty(len(tt), TRIGGER_DTYPE)
    out["t"], out["value"], out["id"] = tt, tv, tid
    return out


def _trusted_events(x: U16, y: U16, t: I64, p: U8, sensor: SensorGeometry) -> EventArray:
    """An :class:`EventArray` of columns the one-pass kernel proved valid, not re-validated.

    The kernel wrote the dtypes, p in {0, 1}, x < width, y < height and t non-decreasing
    (also across chunks), so :meth:`EventArray.trusted` skips the constructor's checks (one
    pass over t and three over x, y, p per chunk).
    """
    return EventArray.trusted(x, y, t, p, sensor)


def _repair_chunk(
    x: U16, y: U16, t: I64, p: U8, last_t: int | None
) -> tuple[U16, U16, I64, U8, int, int]:
    """The chunker's repairs of one chunk (:meth:`EventChunker._emit`), exactly.

    A stable sort when the chunk is out of time order, then clamping the events behind the
    previous chunk's last time ``last_t``. Returns the columns and the events re-sorted and
    clamped (the chunker's counts).
    """
    n_sorted = n_clamped = 0
    if len(t) > 1 and bool(np.any(t[1:] < t[:-1])):
        n_sorted = int(np.count_nonzero(t < np.maximum.accumulate(t)))
        order = np.argsort(t, kind="stable")
        x, y, t, p = x[order], y[order], t[order], p[order]
    if last_t is not None and len(t) and int(t[0]) < last_t:
        n_clamped = int(np.count_nonzero(t < last_t))
        np.maximum(t, last_t, out=t)
    return x, y, t, p, n_sorted, n_clamped


# ================================================================== header and geometry
def _read_header(path: Path) -> tuple[PercentHeader, int]:
    """Parse the ``%`` header of ``path``; return it and the file size."""
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):
            msg = f"{path}: not a regular file; expected a Prophesee RAW or DAT file"
            raise ReaderError(msg)
        with path.open("rb") as fh:
            buf = fh.read(_FIRST_READ)
            hdr = parse_percent_header(buf)
            # the parse looks at most 4 kB past a line start: one that ended further from
            # the end of this first read is the parse of the whole file
            if len(buf) == _FIRST_READ and hdr.data_start + 4096 >= len(buf):
                buf += fh.read(_MAX_HEADER - len(buf))
                hdr = parse_percent_header(buf)
    except OSError as err:
        msg = f"{path}: cannot read ({err.strerror or err})"
        raise ReaderError(msg) from err
    if not hdr.lines:
        msg = f"{path}: no '%' header (expected a Prophesee RAW or DAT file)"
        raise ReaderError(msg)
    if not hdr.complete:
        if len(buf) < st.st_size:
            msg = f"{path}: '%' header longer than {_MAX_HEADER >> 20} MiB: not a Prophesee file"
            raise ReaderError(msg)
        warn_reader(f"{path}: the file ends inside its header (no event data)")
        hdr.data_start = len(buf)
    return hdr, st.st_size


def _side(value: str | None) -> int | None:
    if value is None:
        return None
    try:
        return int(value.strip())
    except ValueError:
        return None


#: Camera name fragments (``plugin_name``) → pixel array, first match wins.
_PLUGIN_GEOMETRY = (
    ("gen3", SensorGeometry(640, 480)),  # Gen3 / Gen3.1 VGA (hal_plugin_gen3_fx3, gen31_*)
    ("gen4", SensorGeometry(1280, 720)),  # Gen4 / Gen4.1 HD
    ("imx636", SensorGeometry(1280, 720)),
    ("genx320", SensorGeometry(320, 320)),
)
_GENERATION_GEOMETRY = {
    "3.0": SensorGeometry(640, 480),
    "3.1": SensorGeometry(640, 480),
    "4.0": SensorGeometry(1280, 720),
    "4.1": SensorGeometry(1280, 720),
    "4.2": SensorGeometry(1280, 720),
}


def _header_geometry(
    path: Path, hdr: PercentHeader, max_side: int, label: str
) -> tuple[SensorGeometry | None, str]:
    """The geometry the header states (or implies), and where it came from."""
    params = hdr.format_params()
    cands: list[tuple[int | None, int | None, str]] = [
        (_side(params.get("width")), _side(params.get("height")), "% format"),
    ]
    geom = hdr.fields.get("geometry", "")
    if "x" in geom.lower():
        gw, _, gh = geom.lower().partition("x")
        cands.append((_side(gw), _side(gh.split()[0] if gh.split() else None), "% geometry"))
    cands.append((_side(hdr.fields.get("width")), _side(hdr.fields.get("height")), "% Width"))
    for w, h, where in cands:
        if w is None or h is None:
            continue
        if 1 <= w <= max_side and 1 <= h <= max_side:
            return SensorGeometry(w, h), where
        warn_reader(
            f"{path}: header geometry {w}x{h} ({where}) is outside {label}'s "
            f"{max_side}x{max_side} address space; ignored"
        )
    plugin = hdr.fields.get("plugin_name", "").lower()
    for frag, g in _PLUGIN_GEOMETRY:
        if frag in plugin:
            return g, f"plugin_name {plugin}"
    gen = hdr.fields.get("sensor_generation", hdr.fields.get("generation", "")).strip()
    if gen in _GENERATION_GEOMETRY:
        return _GENERATION_GEOMETRY[gen], f"sensor_generation {gen}"
    return None, ""


# ================================================================== recordings
#: ``fill(x, y, t, p)`` decodes the next ``n`` events into the given (n,) views.
Fill = Callable[[U16, U16, I64, U8], None]


class _PropheseeRecording(Recording):
    """Shared plumbing: header, geometry (header or a data pass), block reading, the stream.

    Subclasses implement :meth:`_fills`, the decoder driver: it yields ``(n, fill)`` pairs in
    file order, and the consumer must call ``fill`` once (it decodes the next ``n`` events
    into arrays the consumer gives) before asking for the next pair, because the words live
    in a reused read buffer. The events pass hands ``fill`` straight to
    :meth:`EventChunker.push_into`, so events are decoded into the chunk buffer itself.
    """

    format = "prophesee"
    _label: ClassVar[str] = "Prophesee"
    _max_side: ClassVar[int] = _EVT_MAX_SIDE

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        self.header, self.size = _read_header(self.path)
        self.data_start = self.header.data_start
        self._sensor: SensorGeometry | None = None
        self._geometry_source = ""
        self._t_first: int | None = None
        self._first_done = False
        #: external triggers per stream, known after a full pass over the events
        self.trigger_counts: dict[str, int] = {}
        #: first and last trigger time per stream (µs), known after a full pass
        self.trigger_ranges: dict[str, tuple[int, int]] = {}

    # ------------------------------------------------------------------ hooks
    def _fills(
        self,
        capacity: int,
        *,
        triggers: list[NDArray[np.void]] | None = None,
        quiet: bool = False,
    ) -> Generator[tuple[int, Fill], None, None]:
        """Yield ``(n, fill)`` pairs (see the class docstring).

        Args:
            capacity: the consumer's chunk size: each ``n`` fills at most what is left of
                the current chunk, so a chunk buffer is written in place.
            triggers: a list to append the external triggers to, or None.
            quiet: emit no repair warnings (internal passes).
        """
        raise NotImplementedError  # pragma: no cover

    def _pieces(
        self, *, triggers: list[NDArray[np.void]] | None = None, piece: int = _PIECE
    ) -> Generator[tuple[U16, U16, I64, U8], None, None]:
        """Yield decoded pieces of about ``piece`` events.

        The pieces are views of reused buffers, valid until the next piece.
        """
        x, y = np.empty(piece + 12, np.uint16), np.empty(piece + 12, np.uint16)
        t, p = np.empty(piece + 12, np.int64), np.empty(piece + 12, np.uint8)
        for n, fill in self._fills(piece, triggers=triggers, quiet=True):
            if n > len(x):  # pragma: no cover - n <= capacity + 11 by construction
                x, y = np.empty(n, np.uint16), np.empty(n, np.uint16)
                t, p = np.empty(n, np.int64), np.empty(n, np.uint8)
            views = (x[:n], y[:n], t[:n], p[:n])
            fill(*views)
            yield views

    # ------------------------------------------------------------------ blocks
    def _blocks(self, start: int, align: int) -> Iterator[NDArray[np.uint8]]:
        """Yield the data from ``start`` in blocks whose length is a multiple of ``align``.

        One buffer is reused (a block is valid until the next one is asked for). A trailing
        partial record is reported once (ReaderWarning) and ignored.
        """
        block = (_BLOCK_BYTES // align) * align
        raw = bytearray(block)
        buf = np.frombuffer(raw, np.uint8)
        view = memoryview(raw)
        try:
            with self.path.open("rb") as fh:
                fh.seek(start)
                keep = 0
                while True:
                    got = fh.readinto(view[keep:])
                    n = keep + (got or 0)
                    if not got:
                        if n:
                            warn_reader(
                                f"{self.path}: truncated: the last {n} bytes are not a whole "
                                f"{align}-byte word; ignored"
                            )
                        return
                    whole = (n // align) * align
                    if whole:
                        yield buf[:whole]
                    keep = n - whole
                    if keep:
                        buf[:keep] = buf[whole:n]
        except OSError as err:
            msg = f"{self.path}: cannot read ({err.strerror or err})"
            raise ReaderError(msg) from err

    # ------------------------------------------------------------------ metadata
    @property
    def sensor(self) -> SensorGeometry:
        """The header's geometry; without one, max x/y + 1 of the data (one pass, warned)."""
        if self._sensor is None:
            g, where = _header_geometry(self.path, self.header, self._max_side, self._label)
            if g is None:
                mx = my = -1
                for x, y, _t, _p in self._pieces():
                    if len(x):
                        mx, my = max(mx, int(x.max())), max(my, int(y.max()))
                g = SensorGeometry(
                    min(max(mx + 1, 1), self._max_side), min(max(my + 1, 1), self._max_side)
                )
                where = "data (max x, y + 1)"
                warn_reader(
                    f"{self.path}: no sensor geometry in the header; using {g} from {where}"
                )
            self._sensor, self._geometry_source = g, where
        return self._sensor

    def _first_time(self) -> int | None:
        if not self._first_done:
            self._first_done = True
            gen = self._pieces(piece=1024)  # the first events only: cheap metadata
            try:
                for _x, _y, t, _p in gen:
                    if len(t):
                        self._t_first = int(t[0])
                        break
            finally:
                gen.close()
        return self._t_first

    def _encoding_label(self) -> str:
        return self._label

    @property
    def streams(self) -> list[StreamInfo]:
        """One ``events`` stream (count and ON/OFF known after a pass)."""
        return [
            StreamInfo(
                "events",
                "events",
                count=None,
                sensor=self.sensor,
                t_start_us=self._first_time(),
                t_end_us=None,
                msg_type=self._encoding_label(),
                extra={
                    "serial": self.header.fields.get("serial_number"),
                    "geometry_from": self._geometry_source,
                },
            )
        ]

    @property
    def metadata(self) -> dict[str, Any]:
        """Header fields (``%`` keyword → value), data offset, geometry and where it came from."""
        return {
            "header": dict(self.header.fields),
            "data_start": self.data_start,
            "sensor": str(self.sensor),
            "geometry_from": self._geometry_source,
            "serial": self.header.fields.get("serial_number"),
        }

    # ------------------------------------------------------------------ payload
    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        ch = EventChunker(self.sensor, chunk_size, start_us, stop_us, str(self.path))
        trig: list[NDArray[np.void]] = []
        complete = True
        gen = self._fills(chunk_size, triggers=trig)
        try:
            for n, fill in gen:
                yield from ch.push_into(n, fill)
                if ch.past_stop:
                    complete = False
                    break
        finally:
            gen.close()
        if complete:
            self._note_triggers(info.name, trig)
        yield from ch.finish()

    def _note_triggers(self, name: str, trig: list[NDArray[np.void]]) -> None:
        self.trigger_counts[name] = int(sum(len(a) for a in trig))
        ts = [a["t"] for a in trig if len(a)]
        if ts:
            self.trigger_ranges[name] = (
                int(min(t.min() for t in ts)),
                int(max(t.max() for t in ts)),
            )

    def read_triggers(self) -> NDArray[np.void]:
        """All external triggers of the file (:data:`TRIGGER_DTYPE`, shape (m,), time order)."""
        trig: list[NDArray[np.void]] = []
        for _ in self._pieces(triggers=trig):
            pass
        self._note_triggers("events", trig)
        return np.concatenate(trig) if trig else np.empty(0, TRIGGER_DTYPE)


class PropheseeRawRecording(_PropheseeRecording):
    """A Prophesee RAW file, EVT 2.0 or EVT 3.0 (module docstring).

    Attributes:
        encoding: ``"evt 2.0"`` or ``"evt 3.0"``.

    Raises:
        ReaderError: no ``%`` header, or an encoding other than EVT 2.0 / 3.0 (named).
    """

    format = "prophesee-raw"
    _label = "Prophesee RAW"
    _max_side = _EVT_MAX_SIDE

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        enc = self.header.encoding()
        if enc not in _KERNEL_PY:
            what = (
                "names no event encoding"
                if enc is None
                else f"is {enc.upper() if enc.startswith('evt') else enc}, which is not supported"
            )
            msg = f"{self.path}: Prophesee RAW {what} (nrtool reads EVT 2.0 and EVT 3.0)"
            raise ReaderError(msg)
        self.encoding: str = enc
        #: what ``inspect`` calls the trigger stream
        self.trigger_msg_type = f"{enc.upper()} EXT_TRIGGER"  # e.g. "EVT 2.0 EXT_TRIGGER"

    def _encoding_label(self) -> str:
        return f"Prophesee RAW {self.encoding.upper()}"

    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        if start_us is None and stop_us is None:
            yield from self._iter_all(info, chunk_size)
        else:  # a window: the chunker applies it and stops reading past ``stop_us``
            yield from super()._iter_events(info, start_us, stop_us, chunk_size)

    def _iter_all(self, info: StreamInfo, chunk_size: int) -> Iterator[EventArray]:
        """The whole stream in one pass of the one-pass kernel (see the kernels' comment).

        The chunks, the warnings and the repairs are those of the chunker path: chunks of
        exactly ``chunk_size`` events (the last may be shorter), events outside the sensor
        dropped, a chunk the kernel flagged re-sorted and clamped as
        :meth:`EventChunker._emit` does (:func:`_repair_chunk`); an unflagged chunk is proven
        valid and built without re-validation (:func:`_trusted_events`).
        """
        if chunk_size < 1:
            msg = f"chunk_size must be >= 1, got {chunk_size}"
            raise ValueError(msg)
        enc = self.encoding
        fast = _fast_kernel(enc)
        sensor = self.sensor
        width, height = sensor.width, sensor.height
        prev, flag = _STATE_LEN[enc], _STATE_LEN[enc] + 1  # fast state: previous t, flag
        st = np.zeros(_FAST_STATE_LEN[enc], np.int64)
        pad = _PER_WORD[enc] - 1  # a vector that starts below chunk_size may end past it
        dtype = _WORD[enc]
        tt, tv, tid = (
            np.empty(_TRIG_CAP, np.int64),
            np.empty(_TRIG_CAP, np.uint8),
            np.empty(_TRIG_CAP, np.uint8),
        )
        trig: list[NDArray[np.void]] = []
        last_t: int | None = None
        n_sorted = n_clamped = n_dropped = 0
        n_words = 0

        def alloc() -> tuple[U16, U16, I64, U8]:
            c = chunk_size + pad
            return (
                np.empty(c, np.uint16),
                np.empty(c, np.uint16),
                np.empty(c, np.int64),
                np.empty(c, np.uint8),
            )

        def emit(cols: tuple[U16, U16, I64, U8], count: int, flagged: bool) -> EventArray:
            nonlocal last_t, n_sorted, n_clamped
            x, y, t, p = cols[0][:count], cols[1][:count], cols[2][:count], cols[3][:count]
            if count < chunk_size // 4:
                # a short last chunk: copy it so the full-size buffer is not kept alive
                x, y, t, p = x.copy(), y.copy(), t.copy(), p.copy()
            if flagged:
                x, y, t, p, ns, nc = _repair_chunk(x, y, t, p, last_t)
                n_sorted += ns
                n_clamped += nc
                ev = EventArray(x, y, t, p, sensor)  # validated: the repair is the chunker's
            else:
                ev = _trusted_events(x, y, t, p, sensor)
            if count:
                last_t = int(t[-1])
            return ev

        buf = alloc()
        k = 0
        for block in self._blocks(self.data_start, dtype.itemsize):
            words = block.view(dtype)
            n_words += len(words)
            i = 0
            while i < len(words):
                k0 = k
                i, k, m, xm, ym = fast(words, i, st, *buf, k, chunk_size, tt, tv, tid)
                if m:
                    trig.append(_triggers(tt[:m], tv[:m], tid[:m]))
                if xm >= width or ym >= height:
                    # drop the events outside the sensor, as the chunker does with each piece
                    keep = (buf[0][k0:k] < width) & (buf[1][k0:k] < height)
                    kept = int(np.count_nonzero(keep))
                    for col in buf:
                        col[k0 : k0 + kept] = col[k0:k][keep]
                    n_dropped += k - k0 - kept
                    k = k0 + kept
                if k >= chunk_size:
                    full, buf = buf, alloc()
                    carry = k - chunk_size  # the end of an EVT 3.0 vector (< 12 events)
                    flagged = bool(st[flag])
                    if carry:
                        # carried events were checked against their predecessors: keep the flag
                        buf[0][:carry] = full[0][chunk_size:k]
                        buf[1][:carry] = full[1][chunk_size:k]
                        buf[2][:carry] = full[2][chunk_size:k]
                        buf[3][:carry] = full[3][chunk_size:k]
                    k = carry
                    ev = emit(full, chunk_size, flagged)
                    if flagged and not carry and last_t is not None:
                        # the next chunk must not step back behind this repaired one
                        st[flag] = 0
                        st[prev] = max(int(st[prev]), last_t)
                    yield ev
        self._repair_warnings(int(st[_UNKNOWN[enc]]), int(st[_BEFORE[enc]]), n_words)
        self._note_triggers(info.name, trig)
        if k:
            yield emit(buf, k, bool(st[flag]))
        where = f"{self.path}: "
        if n_dropped:
            warn_reader(f"{where}dropped {n_dropped} events outside the {sensor} sensor")
        if n_sorted:
            warn_reader(f"{where}{n_sorted} events out of time order were re-sorted")
        if n_clamped:
            warn_reader(
                f"{where}{n_clamped} events stepped back in time across chunks; "
                "their timestamps were clamped to keep the stream ordered"
            )

    def _repair_warnings(self, unk: int, before: int, n_words: int) -> None:
        label = self.encoding.upper()
        if unk:
            share = f"{100 * unk / max(n_words, 1):.1f}%"
            warn_reader(
                f"{self.path}: skipped {unk} words of reserved types ({share} of the data): "
                f"corrupt data, or not {label}"
            )
        if before:
            warn_reader(
                f"{self.path}: dropped {before} events before the first TIME_HIGH word "
                "(no time base yet)"
            )

    def _fills(
        self,
        capacity: int,
        *,
        triggers: list[NDArray[np.void]] | None = None,
        quiet: bool = False,
    ) -> Generator[tuple[int, Fill], None, None]:
        count, decode = _kernels(self.encoding)
        enc = self.encoding
        st = np.zeros(_STATE_LEN[enc], np.int64)
        have = _HAVE[enc]
        tt, tv, tid = (
            np.empty(_TRIG_CAP, np.int64),
            np.empty(_TRIG_CAP, np.uint8),
            np.empty(_TRIG_CAP, np.uint8),
        )
        none16, none64, none8 = np.empty(0, np.uint16), np.empty(0, np.int64), np.empty(0, np.uint8)
        dtype = _WORD[enc]
        used = 0
        n_words = 0

        def run(words: NDArray[Any], i: int, j: int, x: U16, y: U16, t: I64, p: U8) -> None:
            _k, m = decode(words, i, j, st, x, y, t, p, tt, tv, tid)
            if triggers is not None and m:
                triggers.append(_triggers(tt[:m], tv[:m], tid[:m]))

        for block in self._blocks(self.data_start, dtype.itemsize):
            words = block.view(dtype)
            n_words += len(words)
            i = 0
            while i < len(words):
                room = capacity - used % capacity
                j, n, _m = count(words, i, int(st[have]), room, _TRIG_CAP)
                if n == 0:  # time, address or trigger words only: advance the state
                    run(words, i, j, none16, none16, none64, none8)
                else:

                    def fill(
                        x: U16, y: U16, t: I64, p: U8, words: Any = words, i: int = i, j: int = j
                    ) -> None:
                        run(words, i, j, x, y, t, p)

                    yield n, fill
                    used += n
                i = j
        if not quiet:
            self._repair_warnings(int(st[_UNKNOWN[enc]]), int(st[_BEFORE[enc]]), n_words)


_DAT_RECORD = np.dtype([("t", "<u4"), ("w", "<u4")])
_DAT_TYPES = {0x00: "Event2d", 0x0C: "EventCD"}
_DAT_OTHER_TYPES = {0x0E: "EventExtTrigger (external triggers)", 0x10: "EventOpticalFlow"}


class PropheseeDatRecording(_PropheseeRecording):
    """A Prophesee DAT file of CD events (module docstring).

    Attributes:
        event_type: the type byte (0x00 Event2d or 0x0C EventCD).

    Raises:
        ReaderError: a type other than CD events, an event size other than 8, or no type bytes.
    """

    format = "prophesee-dat"
    _label = "Prophesee DAT"
    _max_side = _DAT_MAX_SIDE

    def __init__(self, path: str | Path) -> None:
        super().__init__(path)
        pos = self.data_start
        if self.size - pos < 2:
            msg = f"{self.path}: DAT file ends after its header (no event type/size bytes)"
            raise ReaderError(msg)
        with self.path.open("rb") as fh:
            fh.seek(pos)
            typ, size = fh.read(2)
        if typ not in _DAT_TYPES:
            name = _DAT_OTHER_TYPES.get(typ, f"type 0x{typ:02X}")
            msg = f"{self.path}: DAT events of {name} are not supported (nrtool reads CD events)"
            raise ReaderError(msg)
        if size != 8:
            msg = f"{self.path}: DAT event size {size} bytes, expected 8"
            raise ReaderError(msg)
        self.event_type = typ
        self.data_start = pos + 2

    def _encoding_label(self) -> str:
        return f"Prophesee DAT {_DAT_TYPES[self.event_type]}"

    def _fills(
        self,
        capacity: int,
        *,
        triggers: list[NDArray[np.void]] | None = None,
        quiet: bool = False,
    ) -> Generator[tuple[int, Fill], None, None]:
        # unwrap state: [wraps added so far (µs), last raw uint32 time (-1: none yet)]
        st = [0, -1]
        used = 0

        def run(rec: NDArray[np.void], x: U16, y: U16, t: I64, p: U8) -> None:
            t[:] = rec["t"]
            back = np.empty(len(t), np.bool_)
            back[0] = st[1] >= 0 and st[1] - int(t[0]) > (1 << 31)
            np.greater(t[:-1] - t[1:], 1 << 31, out=back[1:])
            last_raw = int(t[-1])
            if bool(back.any()):
                t += np.cumsum(back, dtype=np.int64) << 32
            if st[0]:
                t += st[0]
            st[0], st[1] = int(t[-1]) - last_raw, last_raw
            w = rec["w"]
            np.bitwise_and(w, 0x3FFF, out=x, casting="unsafe")
            y[:] = (w >> 14) & 0x3FFF
            np.not_equal(w >> 28, 0, out=p, casting="unsafe")

        for block in self._blocks(self.data_start, 8):
            recs = block.view(_DAT_RECORD)
            a = 0
            while a < len(recs):
                b = min(len(recs), a + capacity - used % capacity)

                def fill(x: U16, y: U16, t: I64, p: U8, part: Any = recs[a:b]) -> None:
                    run(part, x, y, t, p)

                yield b - a, fill
                used += b - a
                a = b
