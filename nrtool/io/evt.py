r"""Prophesee EVT 2.0 and EVT 3.0 word decoders: resumable numba state machines.

- **EVT 2.0** (Prophesee "EVT 2.0 Format"): 32-bit words, type in bits 31..28. ``CD_OFF`` 0x0
  and ``CD_ON`` 0x1: time-low bits 27..22 (6 bits), x bits 21..11, y bits 10..0 (11 bits each);
  ``EVT_TIME_HIGH`` 0x8: bits 27..0, the time bits 33..6; ``EXT_TRIGGER`` 0xA: time-low 27..22,
  id bits 12..8, value bit 0; ``OTHERS`` 0xE and ``CONTINUED`` 0xF are skipped. The 34-bit
  time (4.77 h) is unwrapped.
- **EVT 3.0** (``formats.md`` §7, event_camera_msgs ``evt3``): 16-bit words, type in bits
  15..12; ``ADDR_Y``, ``ADDR_X``, ``VECT_BASE_X``, ``VECT_12``, ``VECT_8``, ``TIME_LOW``,
  ``TIME_HIGH``, ``EXT_TRIGGER``. Time is 24 bits and **wraps every 16.777 s**: a TIME_HIGH
  more than half its range below the previous one adds 2²⁴ µs.

The kernels are compiled on first use and cached on disk (:mod:`nrtool.emulate._kernels`).
Decoding is stateful: the state array returned by one call resumes the stream in the next, so
words can come in blocks of any size (a file read in blocks, or one ROS ``EventPacket`` after
another). Events before the first TIME_HIGH have no time base and are dropped (as Metavision's
decoders do) unless the state says the time base is known
(``new_evt_state(enc, time_base_known=True)``: times then start from TIME_HIGH 0). Words of
reserved types are counted in the state (:attr:`EvtSpec.unknown`) and skipped.

:func:`decode_evt2` and :func:`decode_evt3` decode a whole word array in one call;
:func:`evt_kernels` gives the resumable (count, decode) kernel pair that
:class:`nrtool.io.prophesee.raw.PropheseeRawRecording` drives block by block.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "EVT_ENCODINGS",
    "I64",
    "TRIGGER_DTYPE",
    "U8",
    "U16",
    "EvtSpec",
    "decode_evt2",
    "decode_evt3",
    "evt_kernels",
    "new_evt_state",
    "trigger_array",
]

#: External triggers: t (int64 µs), value (uint8, 1 = rising), id (uint8 channel).
TRIGGER_DTYPE = np.dtype([("t", np.int64), ("value", np.uint8), ("id", np.uint8)])

U16 = NDArray[np.uint16]
I64 = NDArray[np.int64]
U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class EvtSpec:
    """The layout of one encoding's words and decoder state.

    Attributes:
        word: the little-endian word dtype (``<u4`` for EVT 2.0, ``<u2`` for EVT 3.0).
        state_len: length of the int64 decoder state.
        have: state index of "a TIME_HIGH was seen" (the time base is known).
        unknown: state index of the count of words of reserved types.
        before: state index of the count of events dropped before the first TIME_HIGH.
        per_word: the most events one word yields (an EVT 3.0 vector: 12).
    """

    word: np.dtype[Any]
    state_len: int
    have: int
    unknown: int
    before: int
    per_word: int


#: Encoding name (as :meth:`nrtool.io.prophesee.header.PercentHeader.encoding` spells it) →
#: its word and state layout.
EVT_ENCODINGS: dict[str, EvtSpec] = {
    "evt 2.0": EvtSpec(np.dtype("<u4"), state_len=6, have=3, unknown=4, before=5, per_word=1),
    "evt 3.0": EvtSpec(np.dtype("<u2"), state_len=9, have=6, unknown=7, before=8, per_word=12),
}


def new_evt_state(encoding: str, *, time_base_known: bool = False) -> I64:
    """A fresh decoder state for ``encoding`` (int64, shape (``state_len``,)).

    Args:
        encoding: ``"evt 2.0"`` or ``"evt 3.0"``.
        time_base_known: decode the events before the first TIME_HIGH (times from TIME_HIGH
            0) instead of dropping them; for packets cut from a stream whose time base the
            sender already applied.
    """
    spec = EVT_ENCODINGS[encoding]
    st = np.zeros(spec.state_len, np.int64)
    st[spec.have] = int(time_base_known)
    return st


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


_KERNEL_PY = {
    "evt 2.0": (_evt2_count_py, _evt2_py),
    "evt 3.0": (_evt3_count_py, _evt3_py),
}
_KERNELS: dict[str, Any] = {}


def evt_kernels(encoding: str) -> tuple[Any, Any]:
    """The compiled (count, decode) kernels of ``encoding`` (numba, cached on disk)."""
    fns = _KERNELS.get(encoding)
    if fns is None:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        fns = tuple(jit(f) for f in _KERNEL_PY[encoding])
        _KERNELS[encoding] = fns
    return fns[0], fns[1]


def _decode_words(
    encoding: str, words: NDArray[Any], state: I64 | None
) -> tuple[U16, U16, I64, U8, NDArray[np.void], I64]:
    st = new_evt_state(encoding) if state is None else state
    count, decode = evt_kernels(encoding)
    big = np.iinfo(np.int64).max
    _j, n, m = count(words, 0, int(st[EVT_ENCODINGS[encoding].have]), big, big)
    x, y = np.empty(n, np.uint16), np.empty(n, np.uint16)
    t, p = np.empty(n, np.int64), np.empty(n, np.uint8)
    tt, tv, tid = np.empty(m, np.int64), np.empty(m, np.uint8), np.empty(m, np.uint8)
    k, mm = decode(words, 0, len(words), st, x, y, t, p, tt, tv, tid)
    return x[:k], y[:k], t[:k], p[:k], trigger_array(tt[:mm], tv[:mm], tid[:mm]), st


def decode_evt2(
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


def decode_evt3(
    words: NDArray[np.uint16], state: I64 | None = None
) -> tuple[U16, U16, I64, U8, NDArray[np.void], I64]:
    """Decode EVT 3.0 words in one call (stateful across calls through ``state``).

    Args:
        words: little-endian 16-bit words, shape (n,).
        state: int64 (9,) decoder state returned by the previous call, or None.

    Returns:
        As :func:`decode_evt2` (times unwrapped across the 24-bit wrap).
    """
    return _decode_words("evt 3.0", np.asarray(words, "<u2"), state)


def trigger_array(tt: I64, tv: U8, tid: U8) -> NDArray[np.void]:
    """Pack trigger columns (t µs, value, id), each (m,), into a :data:`TRIGGER_DTYPE` array."""
    out = np.empty(len(tt), TRIGGER_DTYPE)
    out["t"], out["value"], out["id"] = tt, tv, tid
    return out
