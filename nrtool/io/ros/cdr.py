"""Reading and writing the serialised bytes of ROS messages: ROS 1 (packed) and CDR (ROS 2).

``formats.md`` §6. :class:`ByteCursor` walks the fields of a message in order, checking every
length against the buffer; CDR aligns each primitive to its size (capped at 8, or at 4 in
XCDR2) counted from the end of the 4-byte encapsulation header. :func:`cdr_header` writes the
start of a CDR message (encapsulation and ``std_msgs/Header``).
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.io.ros.msgtypes import Serialization

__all__ = ["ByteCursor", "cdr_header", "pad4"]


class ByteCursor:
    """Cursor over ROS1 (packed) or CDR (aligned, little-endian) bytes.

    Every read raises ``ValueError`` (naming the byte offsets) when the message is too short.

    Args:
        buf: the serialised message.
        ser: its serialisation.

    Raises:
        ValueError: a CDR message without a little-endian plain CDR encapsulation header.
    """

    __slots__ = ("align8", "buf", "cdr", "pos")

    def __init__(self, buf: bytes | memoryview, ser: Serialization) -> None:
        self.buf = buf
        self.cdr = ser == "cdr"
        self.align8 = 8
        if self.cdr:
            if len(buf) < 4:
                msg = "CDR message shorter than its 4-byte encapsulation header"
                raise ValueError(msg)
            kind = buf[1]
            if buf[0] != 0 or kind not in (0x01, 0x07):
                enc = bytes(buf[:2]).hex()
                msg = f"unsupported CDR encapsulation {enc} (need little-endian plain CDR)"
                raise ValueError(msg)
            if kind == 0x07:
                self.align8 = 4  # XCDR2 caps alignment at 4
            self.pos = 4
        else:
            self.pos = 0

    def _align(self, n: int) -> None:
        if self.cdr:
            n = min(n, self.align8)
            self.pos += -(self.pos - 4) % n

    def _take(self, fmt: str, size: int) -> Any:
        self._align(size)
        if self.pos + size > len(self.buf):
            end = self.pos + size
            msg = f"message ends at byte {len(self.buf)}, a field needs bytes {self.pos}..{end}"
            raise ValueError(msg)
        v = struct.unpack_from(fmt, self.buf, self.pos)[0]
        self.pos += size
        return v

    def u8(self) -> int:
        """Read a uint8 (or bool)."""
        v: int = self._take("<B", 1)
        return v

    def u32(self) -> int:
        """Read a uint32."""
        v: int = self._take("<I", 4)
        return v

    def i32(self) -> int:
        """Read an int32."""
        v: int = self._take("<i", 4)
        return v

    def u64(self) -> int:
        """Read a uint64."""
        v: int = self._take("<Q", 8)
        return v

    def string(self) -> str:
        """Read a string (uint32 length, bytes; a trailing NUL is dropped)."""
        n = self.u32()
        if self.pos + n > len(self.buf):
            msg = f"string of {n} bytes at {self.pos} runs past the {len(self.buf)}-byte message"
            raise ValueError(msg)
        s = bytes(self.buf[self.pos : self.pos + n])
        self.pos += n
        return s.rstrip(b"\x00").decode("utf-8", "replace")

    def header(self) -> int:
        """Read a std_msgs/Header; return its stamp in ns."""
        if not self.cdr:
            self.u32()  # seq
            sec, nsec = self.u32(), self.u32()
        else:
            sec, nsec = self.i32(), self.u32()
        self.string()
        return sec * 1_000_000_000 + nsec

    def bytes_seq(self) -> NDArray[np.uint8]:
        """Read a ``uint8[]`` as a uint8 (n,) view of the buffer (no copy)."""
        n = self.u32()
        if self.pos + n > len(self.buf):
            msg = (
                f"byte array of {n} bytes at {self.pos} runs past the {len(self.buf)}-byte message"
            )
            raise ValueError(msg)
        out = np.frombuffer(self.buf, np.uint8, count=n, offset=self.pos)
        self.pos += n
        return out


def pad4(b: bytes) -> bytes:
    """``b`` (a CDR message so far) padded with zeros to 4-byte alignment after the header."""
    return b + b"\x00" * (-(len(b) - 4) % 4)


def cdr_header(stamp_ns: int, frame_id: str) -> bytes:
    """The encapsulation header and a ``std_msgs/Header`` of a CDR message, 4-aligned.

    Args:
        stamp_ns: the header stamp [ns].
        frame_id: the header frame id.
    """
    fid = frame_id.encode() + b"\x00"
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return pad4(b"\x00\x01\x00\x00" + struct.pack("<iII", sec, nsec, len(fid)) + fid)
