"""The FlatBuffers of AEDAT 4 (``formats.md`` §4), read and written by hand.

No FlatBuffers dependency: :class:`FlatBufferReader` is a minimal bounds-checked little-endian
reader (every offset is checked against the buffer, so a hostile file raises
:class:`CorruptError`, never reads out of range), and the writer side lays out the four tables
nrtool writes byte by byte: the ``IOHE`` IOHeader, an ``EVTS`` event packet, an ``FRME`` frame
and the ``FTAB`` FileDataTable. Packet FlatBuffers are size-prefixed (root offset at byte 4).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "A4_ELEMENT_SIZE",
    "A4_IMU_DTYPE",
    "A4_TRIG_DTYPE",
    "AEDAT4_EVENT_DTYPE",
    "A4Packet",
    "CorruptError",
    "FlatBufferReader",
    "build_data_table",
    "build_event_packet",
    "build_frame",
    "build_io_header",
    "frame_time",
    "read_data_table",
    "read_io_header",
]

#: The 16-byte AEDAT 4 ``Event`` struct: int64 t (µs), int16 x, int16 y, uint8 p (1 = ON).
AEDAT4_EVENT_DTYPE = np.dtype(
    {
        "names": ["t", "x", "y", "p"],
        "formats": ["<i8", "<i2", "<i2", "u1"],
        "offsets": [0, 8, 10, 12],
        "itemsize": 16,
    }
)
#: The 48-byte ``IMU`` struct: t (µs), temperature (°C), accelerometer (g), gyroscope (°/s),
#: magnetometer.
A4_IMU_DTYPE = np.dtype(
    {
        "names": ["t", "temperature", "ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"],
        "formats": ["<i8"] + ["<f4"] * 10,
        "offsets": [0, 8, 12, 16, 20, 24, 28, 32, 36, 40, 44],
        "itemsize": 48,
    }
)
#: The 16-byte ``Trigger`` struct: t (µs), type.
A4_TRIG_DTYPE = np.dtype(
    {"names": ["t", "type"], "formats": ["<i8", "i1"], "offsets": [0, 8], "itemsize": 16}
)
#: Bytes per element of the packet types whose field 0 is a vector of structs.
A4_ELEMENT_SIZE = {
    "EVTS": AEDAT4_EVENT_DTYPE.itemsize,
    "IMUS": A4_IMU_DTYPE.itemsize,
    "TRIG": A4_TRIG_DTYPE.itemsize,
}


class CorruptError(Exception):
    """A FlatBuffer or compressed packet body does not decode (the message says why).

    Internal to the AEDAT 4 reader, which turns it into a warning or a ``ReaderError``.
    """


class FlatBufferReader:
    """Minimal bounds-checked FlatBuffer reader (little-endian) over ``buf[base:]``.

    Args:
        buf: the whole buffer.
        base: offset of the FlatBuffer in it (4 for a size-prefixed packet).
    """

    def __init__(self, buf: bytes, base: int = 0) -> None:
        self.buf = buf
        self.base = base
        self.n = len(buf)

    def scalar(self, fmt: str, pos: int) -> int:
        """The ``struct`` scalar ``fmt`` at absolute ``pos``.

        Raises:
            CorruptError: it would read past the buffer.
        """
        size = struct.calcsize(fmt)
        if pos < 0 or pos + size > self.n:
            msg = f"FlatBuffer offset {pos} out of range ({self.n} bytes)"
            raise CorruptError(msg)
        v: int = struct.unpack_from(fmt, self.buf, pos)[0]
        return v

    def root(self) -> int:
        """Absolute position of the root table."""
        return self.base + self.scalar("<I", self.base)

    def ident(self) -> bytes:
        """The 4-byte file identifier (``EVTS``, ``FTAB`` …)."""
        return bytes(self.buf[self.base + 4 : self.base + 8])

    def fields(self, table: int) -> list[int]:
        """Absolute position of each field of ``table`` (0 = absent)."""
        vt = table - self.scalar("<i", table)
        vsize = self.scalar("<H", vt)
        if vsize < 4 or vsize % 2:
            msg = f"bad FlatBuffer vtable size {vsize} at {vt}"
            raise CorruptError(msg)
        offs = [self.scalar("<H", vt + 4 + 2 * i) for i in range((vsize - 4) // 2)]
        return [table + o if o else 0 for o in offs]

    def get(self, fields: list[int], i: int, fmt: str, default: int) -> int:
        """Scalar field ``i`` (``default`` when absent)."""
        return default if i >= len(fields) or not fields[i] else self.scalar(fmt, fields[i])

    def vector(self, fields: list[int], i: int, elem: int) -> tuple[int, int]:
        """(start of elements, length) of vector field ``i`` with ``elem``-byte elements."""
        if i >= len(fields) or not fields[i]:
            return 0, 0
        v = fields[i] + self.scalar("<I", fields[i])
        n = self.scalar("<I", v)
        if v + 4 + n * elem > self.n:
            msg = f"FlatBuffer vector of {n}x{elem} bytes at {v} overruns the {self.n}-byte buffer"
            raise CorruptError(msg)
        return v + 4, n

    def string(self, fields: list[int], i: int) -> str:
        """String field ``i`` (UTF-8, undecodable bytes replaced)."""
        start, n = self.vector(fields, i, 1)
        return bytes(self.buf[start : start + n]).decode("utf-8", "replace")


@dataclass
class A4Packet:
    """One packet of an AEDAT 4 file (a FileDataTable entry, or found by a scan).

    Attributes:
        stream: the stream id.
        offset: byte offset of the packet body (after the 8-byte packet header).
        size: compressed body size in bytes.
        n: element count (from the FileDataTable; None after a scan).
        t0: first timestamp, µs (table only).
        t1: last timestamp, µs (table only).
    """

    stream: int
    offset: int
    size: int
    n: int | None = None
    t0: int | None = None
    t1: int | None = None


# ================================================================== reading
def read_io_header(buf: bytes) -> tuple[int, int, str]:
    """Decode an IOHeader (the bytes after its length prefix).

    Returns:
        ``(compression code, dataTablePosition (-1: none), infoNode XML)``.

    Raises:
        CorruptError: it does not decode.
    """
    fb = FlatBufferReader(buf)
    f = fb.fields(fb.root())
    return fb.get(f, 0, "<i", 0), fb.get(f, 1, "<q", -1), fb.string(f, 2)


def read_data_table(raw: bytes) -> list[A4Packet]:
    """Decode a decompressed, size-prefixed FileDataTable into its entries (file order).

    Raises:
        CorruptError: not an ``FTAB`` FlatBuffer, or it does not decode.
    """
    fb = FlatBufferReader(raw, 4)
    if fb.ident() != b"FTAB":
        msg = f"identifier {fb.ident()!r} is not b'FTAB'"
        raise CorruptError(msg)
    f = fb.fields(fb.root())
    start, n = fb.vector(f, 0, 4)
    out: list[A4Packet] = []
    for k in range(n):
        e = start + 4 * k
        tab = e + fb.scalar("<I", e)
        ef = fb.fields(tab)
        # field 1 is the PacketHeader struct (int32 stream id, int32 size)
        sid = fb.get(ef, 1, "<i", 0) if len(ef) > 1 and ef[1] else 0
        size = fb.scalar("<i", ef[1] + 4) if len(ef) > 1 and ef[1] else 0
        out.append(
            A4Packet(
                sid,
                fb.get(ef, 0, "<q", 0),
                size,
                fb.get(ef, 2, "<q", 0),
                fb.get(ef, 3, "<q", 0),
                fb.get(ef, 4, "<q", 0),
            )
        )
    return out


def frame_time(fb: FlatBufferReader, f: list[int]) -> int:
    """A ``FRME`` table's time (µs): start of exposure when set, else ``timestamp``."""
    # The (older) schema's start of exposure when the file has it, else the timestamp
    # (dv-processing's Frame.timestamp follows the same rule).
    soe = fb.get(f, 3, "<q", 0)
    return soe if soe else fb.get(f, 0, "<q", 0)


# ================================================================== writing
def _pad8(b: bytes) -> bytes:
    return b + b"\x00" * (-len(b) % 8)


def _size_prefixed(body: bytes) -> bytes:
    """``body`` (whose first 4 bytes are a placeholder) with its size prefix, 8-padded."""
    body = _pad8(body)
    return struct.pack("<I", len(body) - 4) + body[4:]


def build_event_packet(ev: NDArray[Any]) -> bytes:
    """Size-prefixed ``EVTS`` FlatBuffer of a structured event array (AEDAT4_EVENT_DTYPE)."""
    n = len(ev)
    head = struct.pack(
        "<II4sHHH2xiII",
        0,
        16,
        b"EVTS",  # size (patched), root offset, identifier
        6,
        8,
        4,  # vtable: size 6, table size 8, field 0 at +4
        8,  # table at 20: soffset back to the vtable at 12
        4,  # field 0: vector at 24 + 4 = 28
        n,  # vector length at 28, elements at 32 (8-aligned)
    )
    return _size_prefixed(head + ev.tobytes())


def build_frame(t_us: int, img: NDArray[np.uint8], fmt: int, exposure_us: int) -> bytes:
    """Size-prefixed ``FRME`` FlatBuffer of one frame (fields 0, 5, 6, 7, 10, 11, 12).

    Args:
        t_us: timestamp and start of exposure, µs.
        img: uint8 pixels, (H, W) gray or (H, W, 3) BGR.
        fmt: the ``FrameFormat`` code (0 gray, 16 BGR).
        exposure_us: exposure duration, µs.
    """
    h, w = img.shape[:2]
    vt = struct.pack("<15H", 30, 32, 4, 0, 0, 0, 0, 28, 24, 26, 0, 0, 20, 12, 29)
    head = struct.pack("<II4s", 0, 40, b"FRME") + vt + b"\x00\x00"  # table at 44
    table = struct.pack("<iqqIhhbb2x", 32, t_us, exposure_us, 12, w, h, fmt, 1)
    pix = np.ascontiguousarray(img).tobytes()
    return _size_prefixed(head + table + struct.pack("<I", len(pix)) + pix)


def build_data_table(entries: list[A4Packet]) -> bytes:
    """Size-prefixed ``FTAB`` FlatBuffer (FileDataDefinition tables share one vtable)."""
    n = len(entries)
    head = struct.pack("<II4sHHH2xiI", 0, 16, b"FTAB", 6, 8, 4, 8, 20)  # root table at 20
    evt = struct.pack("<7H2x", 14, 44, 4, 36, 12, 20, 28)  # entry vtable at 28 (+pad to 44)
    vec_pos = 44
    e0 = vec_pos + 4 + 4 * n
    if e0 % 8 != 4:
        e0 += 4
    offs = b"".join(struct.pack("<I", e0 + 48 * k - (vec_pos + 4 + 4 * k)) for k in range(n))
    pad = b"\x00" * (e0 - (vec_pos + 4 + 4 * n))
    tabs = b"".join(
        struct.pack(
            "<iqqqqii4x",
            e0 + 48 * k - 28,
            p.offset,
            p.n or 0,
            p.t0 or 0,
            p.t1 or 0,
            p.stream,
            p.size,
        )
        for k, p in enumerate(entries)
    )
    return _size_prefixed(head + evt + struct.pack("<I", n) + offs + pad + tabs)


def build_io_header(compression: int, table_pos: int, info: str) -> tuple[bytes, int]:
    """Length-prefixed ``IOHE`` FlatBuffer and the byte offset of its dataTablePosition."""
    s = info.encode()
    head = struct.pack("<II4s5H6x", 0, 24, b"IOHE", 10, 20, 12, 4, 16)
    table = struct.pack("<iqiI", 16, table_pos, compression, 4)  # table at 28
    return _size_prefixed(head + table + struct.pack("<I", len(s)) + s + b"\x00"), 32
