"""Compiled decoders of packed event words and records (numba), in an explicit registry.

Shared by the ROS event messages (:mod:`nrtool.io.ros.events`) and AEDAT 4
(:mod:`nrtool.io.aedat.v4_read`); EVT 2/3 words have their own module, :mod:`nrtool.io.evt`.

``formats.md`` §6–§7 and §3 (AEDAT 4). The kernels are plain Python functions listed by name
in :data:`KERNELS`; :func:`compiled` compiles one with numba on first use (``cache=True``: the
machine code is cached on disk, as described in :mod:`nrtool.emulate._kernels`) and keeps it.
The wrappers below allocate the outputs (a count pass sizes them where the words do not say)
and return numpy arrays:

- :func:`decode_dvs_elements`: serialised ``dvs_msgs/Event`` elements (ROS 1 or CDR).
- :func:`decode_cmp_words`: libcaer's compressed ``libcaer_cmp`` words.
- :func:`decode_aedat4_events`: AEDAT 4 ``Event`` structs (16 bytes each).

EVT 3.0 words are decoded by the shared :mod:`nrtool.io.evt`. numba is imported on first use,
not with this module.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "KERNELS",
    "compiled",
    "decode_aedat4_events",
    "decode_cmp_words",
    "decode_dvs_elements",
]

I64 = NDArray[np.int64]


def _cmp_count_py(w: Any) -> Any:  # pragma: no cover - compiled by numba
    # events in libcaer_cmp words: code 3 holds one, code 5 an 8-bit mask of them
    n = 0
    for i in range(w.shape[0]):
        v = w[i]
        code = v >> 12
        if code == 3:
            n += 1
        elif code == 5:
            m = v & 0xFF
            while m:
                m &= m - 1
                n += 1
    return n


def _cmp_decode_py(
    w: Any, st: Any, base_us: Any, x: Any, y: Any, t: Any, p: Any
) -> Any:  # pragma: no cover - compiled by numba
    # st: 0 time_high, 1 time_low, 2 x, 3 y-base, 4 polarity
    th, tl, xx, by, pol = st[0], st[1], st[2], st[3], st[4]
    k = 0
    for i in range(w.shape[0]):
        v = np.int64(w[i])
        code = v >> 12
        if code == 0:
            th = (v & 0xFFF) << 12
        elif code == 1:
            tl = v & 0xFFF
        elif code == 2:
            xx = v & 0x7FF
        elif code == 3:
            x[k] = xx
            y[k] = v & 0x7FF
            p[k] = (v >> 11) & 1
            t[k] = base_us + (th | tl)
            k += 1
        elif code == 4:
            by = v & 0x7FF
            pol = (v >> 11) & 1
        elif code == 5:
            m = v & 0xFF
            tnow = base_us + (th | tl)
            for b in range(8):
                if (m >> b) & 1:
                    x[k] = xx
                    y[k] = by + b
                    p[k] = pol
                    t[k] = tnow
                    k += 1
            by += 8
    st[0], st[1], st[2], st[3], st[4] = th, tl, xx, by, pol
    return k


def _dvs_decode_py(
    b: Any,
    o: Any,
    n: Any,
    first: Any,
    stride: Any,
    off0: Any,
    offk: Any,
    signed: Any,
    x: Any,
    y: Any,
    t: Any,
    p: Any,
) -> None:  # pragma: no cover
    # One pass over the serialised events: element 0 at o with field offsets off0, element
    # k >= 1 at o + first + stride*(k-1) with offsets offk (x, y, sec, nsec, polarity).
    for k in range(n):
        if k == 0:
            e = o
            f = off0
        else:
            e = o + first + stride * (k - 1)
            f = offk
        q = e + f[0]
        x[k] = np.uint16(b[q]) | (np.uint16(b[q + 1]) << np.uint16(8))
        q = e + f[1]
        y[k] = np.uint16(b[q]) | (np.uint16(b[q + 1]) << np.uint16(8))
        q = e + f[2]
        sec = (
            np.int64(b[q])
            | (np.int64(b[q + 1]) << 8)
            | (np.int64(b[q + 2]) << 16)
            | (np.int64(b[q + 3]) << 24)
        )
        if signed and sec >= 2147483648:
            sec -= 4294967296
        q = e + f[3]
        nsec = (
            np.int64(b[q])
            | (np.int64(b[q + 1]) << 8)
            | (np.int64(b[q + 2]) << 16)
            | (np.int64(b[q + 3]) << 24)
        )
        t[k] = sec * 1000000 + nsec // 1000
        p[k] = 1 if b[e + f[4]] != 0 else 0


def _a4_decode_py(
    t64: Any, i16: Any, u8: Any, n: Any, x: Any, y: Any, t: Any, p: Any
) -> Any:  # pragma: no cover
    # AEDAT 4 Event structs (16 bytes: int64 t, int16 x, int16 y, uint8 p) read through int64,
    # int16 and uint8 views of the same bytes; negative coordinates become 65535, i.e.
    # outside any sensor, so the chunker drops them.
    bad = 0
    for k in range(n):
        t[k] = t64[2 * k]
        xx = i16[8 * k + 4]
        yy = i16[8 * k + 5]
        if xx < 0 or yy < 0:
            bad += 1
            xx = 65535 if xx < 0 else xx
            yy = 65535 if yy < 0 else yy
        x[k] = xx
        y[k] = yy
        p[k] = 1 if u8[16 * k + 12] != 0 else 0
    return bad


#: The kernels by name, as plain Python (what ``NUMBA_DISABLE_JIT=1`` runs).
KERNELS: dict[str, Callable[..., Any]] = {
    "cmp_count": _cmp_count_py,
    "cmp_decode": _cmp_decode_py,
    "dvs_decode": _dvs_decode_py,
    "a4_decode": _a4_decode_py,
}
_COMPILED: dict[str, Callable[..., Any]] = {}


def compiled(name: str) -> Callable[..., Any]:
    """The numba-compiled kernel ``name`` of :data:`KERNELS` (compiled once, cached on disk).

    Raises:
        KeyError: ``name`` is not a kernel.
    """
    fn = _COMPILED.get(name)
    if fn is None:
        import numba

        fn = numba.njit(cache=True, nogil=True)(KERNELS[name])
        _COMPILED[name] = fn
    return fn


def decode_dvs_elements(
    buf: NDArray[np.uint8],
    offset: int,
    n: int,
    layout: tuple[int, int, tuple[int, ...], tuple[int, ...], bool],
) -> tuple[NDArray[np.uint16], NDArray[np.uint16], I64, NDArray[np.uint8]]:
    """Decode ``n`` serialised ``dvs_msgs/Event`` elements in one compiled pass.

    Args:
        buf: the message bytes (uint8).
        offset: byte offset of element 0.
        n: number of elements (the caller checked that they fit).
        layout: ``(first, stride, off0, offk, signed)``: size of element 0, stride of the
            later ones, the byte offsets of x, y, sec, nsec and polarity in element 0 and in
            the later ones, and whether ``sec`` is signed (CDR's int32).

    Returns:
        x, y (uint16), t (int64 µs), p (uint8, 1 = ON), each (n,).
    """
    first, stride, off0, offk, signed = layout
    x = np.empty(n, np.uint16)
    y = np.empty(n, np.uint16)
    t = np.empty(n, np.int64)
    p = np.empty(n, np.uint8)
    if n:
        compiled("dvs_decode")(buf, offset, n, first, stride, off0, offk, signed, x, y, t, p)
    return x, y, t, p


def decode_cmp_words(
    words: NDArray[np.uint16], state: I64, base_us: int
) -> tuple[I64, I64, I64, I64]:
    """Decode ``libcaer_cmp`` words; t µs = ``base_us`` + (time_high | time_low).

    Args:
        words: the 16-bit words, shape (n,).
        state: int64 (5,) decoder state, updated in place.
        base_us: the packet's time base [µs].

    Returns:
        x, y, t (µs), p (1 = ON), each int64 (k,).
    """
    n = compiled("cmp_count")(words)
    x, y, t, p = (np.empty(n, np.int64) for _ in range(4))
    k = compiled("cmp_decode")(words, state, np.int64(base_us), x, y, t, p)
    return x[:k], y[:k], t[:k], p[:k]


def decode_aedat4_events(
    buf: bytes | memoryview,
    offset: int,
    n: int,
    out: tuple[NDArray[np.uint16], NDArray[np.uint16], I64, NDArray[np.uint8]] | None = None,
) -> tuple[NDArray[np.uint16], NDArray[np.uint16], I64, NDArray[np.uint8], int]:
    """Decode ``n`` AEDAT 4 Event structs at ``offset`` in one compiled pass.

    Args:
        buf: the decompressed packet.
        offset: byte offset of the first 16-byte Event struct.
        n: number of events.
        out: arrays to write into (x, y uint16; t int64; p uint8; each (n,)), or None.

    Returns:
        x, y (uint16), t (int64 µs), p (uint8 1 = ON), each (n,), and the number of events
        with negative coordinates (their x/y are set to 65535).
    """
    if out is None:
        out = (
            np.empty(n, np.uint16),
            np.empty(n, np.uint16),
            np.empty(n, np.int64),
            np.empty(n, np.uint8),
        )
    x, y, t, p = out
    if not n:
        return x, y, t, p, 0
    seg = np.frombuffer(buf, np.uint8, count=16 * n, offset=offset)
    if offset % 8:  # FlatBuffers aligns the vector; copy in the odd case it is not
        seg = seg.copy()
    bad = compiled("a4_decode")(seg.view("<i8"), seg.view("<i2"), seg, n, x, y, t, p)
    return x, y, t, p, int(bad)
