"""Event and image messages → arrays: the converters shared by the ROS bag and MCAP readers.

``formats.md`` §5–§7. Every decoder works on the **serialised bytes** of a message (ROS1 or CDR)
and returns numpy arrays that are views over, or single vectorised passes through, those
bytes; no per-event Python loop runs on the fast paths:

- ``dvs_msgs/EventArray`` and its field-for-field aliases (``prophesee_event_msgs``,
  ``dv_ros_msgs``, ``dv_ros2_msgs``): ROS1 packs every event in 13 bytes, so one structured dtype
  reads the whole array; in CDR element 0 takes 14 bytes and every later element 16 (its start
  is 2 mod 4), so element 0 is read apart and the rest with one 16-byte dtype.
- ``event_camera_msgs/EventPacket`` (and the legacy ``event_array_msgs/EventArray``): the
  ``events`` byte array is a view; encodings ``evt3`` and ``libcaer_cmp`` are decoded by
  compiled numba state machines (compiled on first use, cached on disk as described in
  :mod:`nrtool.emulate._kernels`), ``libcaer`` and ``mono`` by numpy. EVT 3.0 is stateful
  across messages (24-bit time, unwrapped) and carries external triggers, counted separately.
- ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8, mono16, 8UC1/3/4, 16UC1, bayer_*8/16,
  yuv422) with ``step`` padding; ``sensor_msgs/CompressedImage`` via ``cv2.imdecode`` (the
  ``format`` string is not trusted).

**Stored definitions first.** A message type is decoded with a fast path only when the
definition stored in the file (ROS1 connection record, MCAP schema: ``ros1msg``, ``ros2msg`` or
``ros2idl``) has exactly the field layout of the built-in one; any other layout (e.g. the
pre-2015 ``dvs_msgs/Event`` with ``uint64 time``) goes through rosbags' generic deserialiser
built from that stored definition. The built-in definitions are the fallback when a file stores
none (old ROS2 sqlite bags).

Times: ROS stamps and event times are ns → µs by floor division (``core.units.ns_to_us``);
EVT 3.0 and libcaer_cmp times are µs; ``mono`` is ns after ``time_base``.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import ColorOrder, FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, FrameBatcher, warn_reader
from nrtool.io.base import Recording, StreamInfo

__all__ = [
    "BUILTIN_MSGDEFS",
    "COMPRESSED_IMAGE_TYPES",
    "EVENT_ARRAY_TYPES",
    "EVENT_PACKET_TYPES",
    "IMAGE_TYPES",
    "IMU_TYPES",
    "POSE_TYPES",
    "MessageRecording",
    "PacketDecoder",
    "TopicDecoder",
    "TopicInfo",
    "add_builtin_types",
    "builtin_typestore",
    "decode_aedat4_events",
    "decode_compressed_image",
    "decode_event_array",
    "decode_evt3",
    "decode_image",
    "decode_libcaer",
    "decode_libcaer_cmp",
    "decode_mono",
    "new_typestore",
    "normalize_msgtype",
    "parse_event_packet",
    "register_schema",
    "stamp_path",
    "stream_kind",
]

Serialization = Literal["ros1", "cdr"]
Ints = NDArray[np.int64]

EVENT_ARRAY_TYPES = frozenset(
    {
        "dvs_msgs/msg/EventArray",
        "prophesee_event_msgs/msg/EventArray",
        "dv_ros_msgs/msg/EventArray",
        "dv_ros2_msgs/msg/EventArray",
    }
)
EVENT_PACKET_TYPES = frozenset(
    {"event_camera_msgs/msg/EventPacket", "event_array_msgs/msg/EventArray"}
)
IMAGE_TYPES = frozenset({"sensor_msgs/msg/Image"})
#: message types whose position :meth:`MessageRecording.read_positions` reads
POSE_TYPES = frozenset(
    {
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "geometry_msgs/msg/TransformStamped",
        "geometry_msgs/msg/PointStamped",
        "nav_msgs/msg/Odometry",
        "tf2_msgs/msg/TFMessage",
    }
)
COMPRESSED_IMAGE_TYPES = frozenset({"sensor_msgs/msg/CompressedImage"})
IMU_TYPES = frozenset({"sensor_msgs/msg/Imu", "dv_ros2_msgs/msg/Imu"})
TRIGGER_TYPES = frozenset({"dv_ros2_msgs/msg/Trigger", "dv_ros_msgs/msg/Trigger"})

_EVENT_MSG = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
_PACKET_MSG = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\n"
    "string encoding\nbool is_bigendian\nuint8[] events\n"
)
#: Built-in message definitions (``.msg`` text), used when a file stores none and as the
#: reference layout of the fast decoders.
BUILTIN_MSGDEFS: dict[str, str] = {
    **{
        f"{pkg}/msg/Event": _EVENT_MSG
        for pkg in ("dvs_msgs", "prophesee_event_msgs", "dv_ros_msgs", "dv_ros2_msgs")
    },
    **{
        f"{pkg}/msg/EventArray": (
            f"std_msgs/Header header\nuint32 height\nuint32 width\n{pkg}/Event[] events\n"
        )
        for pkg in ("dvs_msgs", "prophesee_event_msgs", "dv_ros_msgs", "dv_ros2_msgs")
    },
    "event_camera_msgs/msg/EventPacket": _PACKET_MSG,
    "event_array_msgs/msg/EventArray": _PACKET_MSG,
}


def normalize_msgtype(name: str) -> str:
    """Return the ROS2 form ``pkg/msg/Type`` of a ROS1 ``pkg/Type`` name."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


def stream_kind(msgtype: str) -> Literal["events", "frames", "imu", "triggers", "other"]:
    """Classify a (normalised) message type."""
    t = normalize_msgtype(msgtype)
    if t in EVENT_ARRAY_TYPES or t in EVENT_PACKET_TYPES:
        return "events"
    if t in IMAGE_TYPES or t in COMPRESSED_IMAGE_TYPES:
        return "frames"
    if t in IMU_TYPES:
        return "imu"
    if t in TRIGGER_TYPES:
        return "triggers"
    return "other"


# ================================================================== typestores and layouts
_REFERENCE: Any = None
_PARSED: dict[str, Any] | None = None


def new_typestore(*, builtins: bool = True) -> Any:
    """A fresh rosbags typestore with ROS2 Humble's types (and the built-in event types).

    Each reader gets its own store, since readers register the definitions stored in a file.
    """
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    if builtins:
        add_builtin_types(ts)
    return ts


def add_builtin_types(ts: Any) -> None:
    """Register the built-in event message types that ``ts`` does not define yet."""
    global _PARSED
    if _PARSED is None:
        from rosbags.typesys import get_types_from_msg

        _PARSED = {}
        for name, text in BUILTIN_MSGDEFS.items():
            _PARSED.update(get_types_from_msg(text, name))
    ts.register({k: v for k, v in _PARSED.items() if k not in ts.fielddefs})


def builtin_typestore() -> Any:
    """The reference store (Humble + built-in event types); compare layouts, never register."""
    global _REFERENCE
    if _REFERENCE is None:
        _REFERENCE = new_typestore()
    return _REFERENCE


_IDL_ANNOTATION = re.compile(r'@verbatim\s*\((?:[^()"]|"(?:[^"\\]|\\.)*")*\)')


def register_schema(typestore: Any, name: str, encoding: str, text: str) -> bool:
    """Register a stored definition (``ros1msg``, ``ros2msg`` or ``ros2idl``) on a typestore.

    ``ros2idl`` schemas (as written by rosbag2's MCAP storage) are concatenations of IDL files
    with ``@verbatim`` comment annotations and ``#include`` lines that rosbags 0.11 cannot
    parse; they are split at the ``====`` separators and stripped of those first.

    Returns:
        True when the definition was parsed and registered.
    """
    from rosbags.typesys import TypesysError, get_types_from_idl, get_types_from_msg

    try:
        if encoding in ("ros2msg", "ros1msg", "msg", ""):
            types = get_types_from_msg(text, normalize_msgtype(name))
        elif encoding == "ros2idl":
            types = {}
            for part in re.split(r"^=+\s*$", text, flags=re.MULTILINE):
                body = "\n".join(
                    ln for ln in part.strip().splitlines() if not ln.startswith("IDL:")
                )
                body = _IDL_ANNOTATION.sub("", body)
                body = re.sub(r"^\s*#include.*$", "", body, flags=re.MULTILINE)
                body = re.sub(r"//.*$", "", body, flags=re.MULTILINE)
                if body.strip():
                    types.update(get_types_from_idl(body))
        else:
            return False
        # Never override types the store already has (Header, Time, …) with a file's copy.
        typestore.register({k: v for k, v in types.items() if k not in typestore.fielddefs})
    except (TypesysError, ValueError, KeyError, IndexError):
        return False
    return normalize_msgtype(name) in typestore.fielddefs


def _shape(ts: Any, name: str, depth: int = 0) -> Any:
    """Structural signature of a type: field names and base types, nested types expanded."""
    if name in (
        "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time",
        "builtin_interfaces/msg/Duration",
    ):
        return name.rsplit("/", 1)[-1]
    if depth > 4 or name not in ts.fielddefs:
        return None
    out = []
    for fname, (node, spec) in ts.fielddefs[name][1]:
        out.append((fname, _spec_shape(ts, int(node), spec, depth)))
    return tuple(out)


def _spec_shape(ts: Any, node: int, spec: Any, depth: int) -> Any:
    if node == 1:  # BASE
        return spec[0] if isinstance(spec, tuple) else spec
    if node == 2:  # NAME
        return _shape(ts, spec, depth + 1)
    inner, count = spec  # ARRAY (3) / SEQUENCE (4)
    return (
        "seq" if node == 4 else f"array{count}",
        _spec_shape(ts, int(inner[0]), inner[1], depth),
    )


def _layout_matches(ts: Any, msgtype: str) -> bool:
    """True when ``ts``' definition of ``msgtype`` has the built-in (fast-path) layout."""
    ref = builtin_typestore()
    ref_name = msgtype
    if msgtype in EVENT_ARRAY_TYPES:
        ref_name = "dvs_msgs/msg/EventArray"
    elif msgtype in EVENT_PACKET_TYPES:
        ref_name = "event_camera_msgs/msg/EventPacket"
    if ts is None or msgtype not in ts.fielddefs:
        return True  # no stored definition: the built-in one is the only one there is
    mine = _shape(ts, msgtype)
    return mine is not None and mine == _shape(ref, ref_name)


# ================================================================== byte readers
class _Buf:
    """Cursor over ROS1 (packed) or CDR (aligned, little-endian) bytes."""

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
        v: int = self._take("<B", 1)
        return v

    def u32(self) -> int:
        v: int = self._take("<I", 4)
        return v

    def i32(self) -> int:
        v: int = self._take("<i", 4)
        return v

    def u64(self) -> int:
        v: int = self._take("<Q", 8)
        return v

    def string(self) -> str:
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
        n = self.u32()
        if self.pos + n > len(self.buf):
            msg = (
                f"byte array of {n} bytes at {self.pos} runs past the {len(self.buf)}-byte message"
            )
            raise ValueError(msg)
        out = np.frombuffer(self.buf, np.uint8, count=n, offset=self.pos)
        self.pos += n
        return out


# ================================================================== dvs_msgs / aliases
_ROS1_EVENT = np.dtype(
    {
        "names": ["x", "y", "sec", "nsec", "p"],
        "formats": ["<u2", "<u2", "<u4", "<u4", "u1"],
        "offsets": [0, 2, 4, 8, 12],
        "itemsize": 13,
    }
)
_CDR_EVENT_REST = np.dtype(
    {
        "names": ["x", "y", "sec", "nsec", "p"],
        "formats": ["<u2", "<u2", "<i4", "<u4", "u1"],
        "offsets": [0, 2, 6, 10, 14],
        "itemsize": 16,
    }
)


@dataclass
class EventBlock:
    """Events decoded from one message (int64 columns; t in µs).

    Attributes:
        x: column, int64 (n,).
        y: row, int64 (n,).
        t: µs, int64 (n,).
        p: 1 = ON, int64 (n,).
        width: declared sensor width (0 when the message does not say).
        height: declared sensor height.
        stamp_ns: the message header stamp (ns).
        n_triggers: external-trigger words seen (EVT 3.0).
    """

    x: NDArray[Any]
    y: NDArray[Any]
    t: Ints
    p: NDArray[Any]
    width: int = 0
    height: int = 0
    stamp_ns: int = 0
    n_triggers: int = 0


def decode_event_array(raw: bytes | memoryview, ser: Serialization) -> EventBlock:
    """Decode a ``dvs_msgs/EventArray`` (or alias) from its serialised bytes.

    Raises:
        ValueError: the bytes do not hold the layout (the message says where).
    """
    b = _Buf(raw, ser)
    stamp = b.header()
    height, width = b.u32(), b.u32()
    n = b.u32()
    o = b.pos
    if ser == "ros1":
        need = 13 * n
        first, stride, off0, offk, signed = 13, 13, (0, 2, 4, 8, 12), (0, 2, 4, 8, 12), False
    else:
        need = 13 + 16 * (n - 1) - 1 if n > 1 else 13 * n
        first, stride, off0, offk, signed = 14, 16, (0, 2, 4, 8, 12), (0, 2, 6, 10, 14), True
    if o + need > len(raw):
        msg = f"{n} events need {need} bytes at {o}, the message has {len(raw) - o}"
        raise ValueError(msg)
    out_x = np.empty(n, np.uint16)
    out_y = np.empty(n, np.uint16)
    out_t = np.empty(n, np.int64)
    out_p = np.empty(n, np.uint8)
    if n:
        buf = np.frombuffer(raw, np.uint8)
        _jit("dvs_decode")(buf, o, n, first, stride, off0, offk, signed, out_x, out_y, out_t, out_p)
    return EventBlock(out_x, out_y, out_t, out_p, width, height, stamp)


def _event_array_from_object(msg: Any) -> EventBlock:
    """Generic path: a rosbags message object with ``events`` (any stored layout)."""
    evs = msg.events
    n = len(evs)
    x = np.fromiter((e.x for e in evs), np.int64, n)
    y = np.fromiter((e.y for e in evs), np.int64, n)
    p = np.fromiter((bool(e.polarity) for e in evs), np.int64, n)

    def t_of(e: Any) -> int:
        ts: Any = getattr(e, "ts", None)
        if ts is None:
            ts = getattr(e, "time", 0)
        if hasattr(ts, "sec"):
            return int(ts.sec) * 1_000_000 + int(ts.nanosec) // 1000
        return int(ts) // 1000  # a plain integer time is taken as ns

    t = np.fromiter((t_of(e) for e in evs), np.int64, n)
    stamp = msg.header.stamp
    return EventBlock(
        x,
        y,
        t,
        p,
        int(getattr(msg, "width", 0)),
        int(getattr(msg, "height", 0)),
        int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
    )


# ================================================================== EventPacket
@dataclass
class EventPacket:
    """The fields of an ``event_camera_msgs/EventPacket`` (events as a uint8 view)."""

    stamp_ns: int
    height: int
    width: int
    seq: int
    time_base: int
    encoding: str
    is_bigendian: bool
    events: NDArray[np.uint8]


def parse_event_packet(raw: bytes | memoryview, ser: Serialization) -> EventPacket:
    """Parse an EventPacket (or legacy ``event_array_msgs/EventArray``) without copying events.

    Raises:
        ValueError: the bytes do not hold the layout.
    """
    b = _Buf(raw, ser)
    stamp = b.header()
    height, width = b.u32(), b.u32()
    seq, time_base = b.u64(), b.u64()
    enc = b.string()
    big = bool(b.u8())
    return EventPacket(stamp, height, width, seq, time_base, enc, big, b.bytes_seq())


def _packet_from_object(msg: Any) -> EventPacket:
    stamp = msg.header.stamp
    ev = np.asarray(msg.events, dtype=np.uint8)
    return EventPacket(
        int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec),
        int(msg.height),
        int(msg.width),
        int(msg.seq),
        int(msg.time_base),
        str(msg.encoding),
        bool(msg.is_bigendian),
        ev,
    )


def _njit(fn: Any) -> Any:
    import numba

    return numba.njit(cache=True, nogil=True)(fn)


def _evt3_count_py(w: Any) -> Any:  # pragma: no cover - compiled by numba
    n_ev = 0
    n_tr = 0
    for i in range(w.shape[0]):
        v = w[i]
        typ = v >> 12
        if typ == 0x2:
            n_ev += 1
        elif typ == 0x4:
            m = v & 0xFFF
            while m:
                m &= m - 1
                n_ev += 1
        elif typ == 0x5:
            m = v & 0xFF
            while m:
                m &= m - 1
                n_ev += 1
        elif typ == 0xA:
            n_tr += 1
    return n_ev, n_tr


def _evt3_decode_py(
    w: Any, st: Any, x: Any, y: Any, t: Any, p: Any, tt: Any, tv: Any, tid: Any
) -> Any:  # pragma: no cover - compiled by numba
    # st: 0 y, 1 base_x, 2 pol, 3 time_high (12 bit), 4 time_low, 5 wrap offset (µs),
    #     6 have_time_high
    yy = st[0]
    bx = st[1]
    pol = st[2]
    th = st[3]
    tl = st[4]
    wrap = st[5]
    have = st[6]
    k = 0
    m_tr = 0
    for i in range(w.shape[0]):
        v = np.int64(w[i])
        typ = v >> 12
        if typ == 0x0:
            yy = v & 0x7FF
        elif typ == 0x2:
            x[k] = v & 0x7FF
            y[k] = yy
            p[k] = (v >> 11) & 1
            t[k] = wrap + (th << 12) + tl
            k += 1
        elif typ == 0x3:
            bx = v & 0x7FF
            pol = (v >> 11) & 1
        elif typ == 0x4 or typ == 0x5:
            nb = 12 if typ == 0x4 else 8
            m = v & ((1 << nb) - 1)
            tnow = wrap + (th << 12) + tl
            for b in range(nb):
                if (m >> b) & 1:
                    x[k] = bx + b
                    y[k] = yy
                    p[k] = pol
                    t[k] = tnow
                    k += 1
            bx += nb
        elif typ == 0x6:
            tl = v & 0xFFF
        elif typ == 0x8:
            nth = v & 0xFFF
            if have == 1 and nth < th and th - nth > 2048:
                wrap += 1 << 24  # the 24-bit sensor time wrapped (every 16.777 s)
            th = nth
            have = 1
        elif typ == 0xA:
            tt[m_tr] = wrap + (th << 12) + tl
            tv[m_tr] = v & 1
            tid[m_tr] = (v >> 8) & 0xF
            m_tr += 1
    st[0] = yy
    st[1] = bx
    st[2] = pol
    st[3] = th
    st[4] = tl
    st[5] = wrap
    st[6] = have
    return k, m_tr


def _cmp_count_py(w: Any) -> Any:  # pragma: no cover - compiled by numba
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
    th = st[0]
    tl = st[1]
    xx = st[2]
    by = st[3]
    pol = st[4]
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
    st[0] = th
    st[1] = tl
    st[2] = xx
    st[3] = by
    st[4] = pol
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


_JIT: dict[str, Any] = {}


def _jit(name: str) -> Any:
    fn = _JIT.get(name)
    if fn is None:
        fn = _njit(globals()[f"_{name}_py"])
        _JIT[name] = fn
    return fn


def decode_aedat4_events(
    buf: bytes | memoryview,
    offset: int,
    n: int,
    out: tuple[NDArray[np.uint16], NDArray[np.uint16], NDArray[np.int64], NDArray[np.uint8]]
    | None = None,
) -> tuple[NDArray[np.uint16], NDArray[np.uint16], NDArray[np.int64], NDArray[np.uint8], int]:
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
    bad = _jit("a4_decode")(seg.view("<i8"), seg.view("<i2"), seg, n, x, y, t, p)
    return x, y, t, p, int(bad)


def _words16(data: NDArray[np.uint8], big: bool) -> NDArray[np.uint16]:
    n = len(data) // 2
    return np.frombuffer(data, ">u2" if big else "<u2", count=n).astype(np.uint16, copy=False)


def decode_evt3(
    data: NDArray[np.uint8], state: NDArray[np.int64] | None = None, big: bool = False
) -> tuple[EventBlock, NDArray[np.int64]]:
    """Decode EVT 3.0 words (stateful across calls through ``state``).

    Args:
        data: the packet's ``events`` bytes (uint8, even length).
        state: int64 (7,) decoder state from the previous packet of the stream, or None.
        big: is_bigendian.

    Returns:
        The events (t in sensor µs, unwrapped) and the external triggers as an int64 (m, 3)
        array of ``(t µs, value, id)``.
    """
    st = np.zeros(7, np.int64) if state is None else state
    w = _words16(data, big)
    n, m = _jit("evt3_count")(w)
    x, y, t, p = (np.empty(n, np.int64) for _ in range(4))
    tt, tv, tid = (np.empty(m, np.int64) for _ in range(3))
    k, mm = _jit("evt3_decode")(w, st, x, y, t, p, tt, tv, tid)
    trig = np.stack([tt[:mm], tv[:mm], tid[:mm]], axis=1)
    return EventBlock(x[:k], y[:k], t[:k], p[:k], n_triggers=int(mm)), trig


def decode_libcaer_cmp(
    data: NDArray[np.uint8],
    time_base_ns: int,
    state: NDArray[np.int64] | None = None,
    big: bool = False,
) -> EventBlock:
    """Decode ``libcaer_cmp`` words; t µs = time_base/1000 + (time_high | time_low).

    The time words are relative to the packet's ``time_base`` and start from 0 in every packet
    (verified on the real DAVIS346 bag: Σ(t − t0) matches the upstream test), so ``state`` is
    normally None.
    """
    st = np.zeros(5, np.int64) if state is None else state
    w = _words16(data, big)
    n = _jit("cmp_count")(w)
    x, y, t, p = (np.empty(n, np.int64) for _ in range(4))
    k = _jit("cmp_decode")(w, st, np.int64(time_base_ns // 1000), x, y, t, p)
    return EventBlock(x[:k], y[:k], t[:k], p[:k])


def decode_libcaer(data: NDArray[np.uint8], time_base_ns: int, big: bool = False) -> EventBlock:
    """Decode ``libcaer`` polarity events (8 bytes: uint32 data, int32 ts µs).

    t_ns = time_base + ts·1000, plus 2³¹ µs for each decrease of ts inside the packet; invalid
    events (valid bit 0 clear) are skipped.
    """
    n = len(data) // 8
    rec = np.frombuffer(data, ">u4" if big else "<u4", count=2 * n).reshape(n, 2)
    d = rec[:, 0].astype(np.int64)
    ts = rec[:, 1].astype(np.int64) & 0x7FFFFFFF
    wraps = np.zeros(n, np.int64)
    if n > 1:
        wraps[1:] = np.cumsum(ts[1:] < ts[:-1])
    t = (time_base_ns + ts * 1000) // 1000 + (wraps << 31)
    ok = (d & 1) == 1
    return EventBlock((d >> 17)[ok], ((d >> 2) & 0x7FFF)[ok], t[ok], ((d >> 1) & 1)[ok])


def decode_mono(data: NDArray[np.uint8], time_base_ns: int, big: bool = False) -> EventBlock:
    """Decode ``mono`` 64-bit words: bit 63 polarity, 62..48 y, 47..32 x, 31..0 dt ns."""
    n = len(data) // 8
    w = np.frombuffer(data, ">u8" if big else "<u8", count=n)
    p = (w >> np.uint64(63)).astype(np.int64)
    y = ((w >> np.uint64(48)) & np.uint64(0x7FFF)).astype(np.int64)
    x = ((w >> np.uint64(32)) & np.uint64(0xFFFF)).astype(np.int64)
    dt = (w & np.uint64(0xFFFFFFFF)).astype(np.int64)
    return EventBlock(x, y, (time_base_ns + dt) // 1000, p)


class PacketDecoder:
    """Stateful decoder of one EventPacket stream (evt3 carries state across messages)."""

    SUPPORTED = ("evt3", "libcaer", "libcaer_cmp", "mono", "trigger")

    def __init__(self, source: str = "") -> None:
        self.source = source
        self._evt3 = np.zeros(7, np.int64)
        self.n_triggers = 0
        self.triggers: list[NDArray[np.int64]] = []
        self.keep_triggers = False
        #: first and last external-trigger time [µs] (EVT 3.0), None before the first trigger
        self.trigger_t_first: int | None = None
        self.trigger_t_last: int | None = None

    def decode(self, pkt: EventPacket) -> EventBlock:
        """Decode one packet.

        Raises:
            ReaderError: an encoding nrtool does not know.
        """
        enc = pkt.encoding
        if enc == "evt3":
            blk, trig = decode_evt3(pkt.events, self._evt3, pkt.is_bigendian)
            self.n_triggers += len(trig)
            if len(trig):
                lo, hi = int(trig[:, 0].min()), int(trig[:, 0].max())
                if self.trigger_t_first is None or lo < self.trigger_t_first:
                    self.trigger_t_first = lo
                if self.trigger_t_last is None or hi > self.trigger_t_last:
                    self.trigger_t_last = hi
            if self.keep_triggers and len(trig):
                self.triggers.append(trig)
        elif enc == "libcaer_cmp":
            # Each packet's time is relative to its own time_base: the state starts afresh.
            blk = decode_libcaer_cmp(pkt.events, pkt.time_base, None, pkt.is_bigendian)
        elif enc == "libcaer":
            blk = decode_libcaer(pkt.events, pkt.time_base, pkt.is_bigendian)
        elif enc == "mono":
            blk = decode_mono(pkt.events, pkt.time_base, pkt.is_bigendian)
        elif enc == "trigger":
            n = len(pkt.events) // 8
            self.n_triggers += n
            empty = np.empty(0, np.int64)
            blk = EventBlock(empty, empty, empty, empty)
        else:
            msg = (
                f"{self.source}: EventPacket encoding {enc!r} is not supported "
                f"(known: {', '.join(self.SUPPORTED)})"
            )
            raise ReaderError(msg)
        blk.width, blk.height, blk.stamp_ns = pkt.width, pkt.height, pkt.stamp_ns
        return blk


# ================================================================== images
_BAYER = {
    # ROS encoding → OpenCV conversion (cv_bridge's mapping: OpenCV names the second row)
    "bayer_rggb": "COLOR_BayerBG2BGR",
    "bayer_bggr": "COLOR_BayerRG2BGR",
    "bayer_gbrg": "COLOR_BayerGR2BGR",
    "bayer_grbg": "COLOR_BayerGB2BGR",
}


def _image_array(
    data: NDArray[np.uint8], height: int, width: int, step: int, encoding: str, big: bool
) -> tuple[NDArray[np.uint8], ColorOrder]:
    enc = encoding.lower()
    chans_bytes = {
        "rgb8": (3, 1),
        "bgr8": (3, 1),
        "rgba8": (4, 1),
        "bgra8": (4, 1),
        "mono8": (1, 1),
        "8uc1": (1, 1),
        "8uc3": (3, 1),
        "8uc4": (4, 1),
        "mono16": (1, 2),
        "16uc1": (1, 2),
        "rgb16": (3, 2),
        "bgr16": (3, 2),
        "yuv422": (2, 1),
        "yuv422_yuy2": (2, 1),
        "uyvy": (2, 1),
        "yuyv": (2, 1),
    }
    bayer = next((k for k in _BAYER if enc.startswith(k)), None)
    if bayer is not None:
        chans_bytes[enc] = (1, 2 if enc.endswith("16") else 1)
    if enc not in chans_bytes:
        msg = f"image encoding {encoding!r} is not supported"
        raise ValueError(msg)
    ch, bpc = chans_bytes[enc]
    row = width * ch * bpc
    step = step or row
    if step < row or height * step > len(data) + (step - row):
        msg = (
            f"image {width}x{height} {encoding} with step {step} needs more than {len(data)} bytes"
        )
        raise ValueError(msg)
    buf = data
    if len(buf) < height * step:  # the last row may omit its padding
        buf = np.concatenate([buf, np.zeros(height * step - len(buf), np.uint8)])
    rows = buf[: height * step].reshape(height, step)[:, :row]
    if bpc == 2:
        px: NDArray[np.uint16] = np.ascontiguousarray(rows).view(">u2" if big else "<u2")
        arr = np.right_shift(px, 8).astype(np.uint8)
    else:
        arr = rows
    arr = arr.reshape(height, width, ch) if ch > 1 else arr.reshape(height, width)
    if bayer is not None:
        import cv2

        return np.ascontiguousarray(
            cv2.cvtColor(np.ascontiguousarray(arr), getattr(cv2, _BAYER[bayer]))
        ), "bgr"
    if enc in ("yuv422", "uyvy", "yuv422_yuy2", "yuyv"):
        import cv2

        code = cv2.COLOR_YUV2BGR_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2BGR_YUY2
        return np.ascontiguousarray(cv2.cvtColor(np.ascontiguousarray(arr), code)), "bgr"
    if ch == 1:
        return np.ascontiguousarray(arr), "gray"
    if enc.startswith("rgb"):
        return np.ascontiguousarray(arr[..., :3]), "rgb"
    return np.ascontiguousarray(arr[..., :3]), "bgr"


def decode_image(
    raw: bytes | memoryview, ser: Serialization
) -> tuple[NDArray[np.uint8], ColorOrder, int]:
    """Decode a ``sensor_msgs/Image``; return (uint8 (H, W[, 3]), colour order, stamp ns).

    Raises:
        ValueError: malformed bytes or an unsupported encoding.
    """
    b = _Buf(raw, ser)
    stamp = b.header()
    height, width = b.u32(), b.u32()
    enc = b.string()
    big = bool(b.u8())
    step = b.u32()
    data = b.bytes_seq()
    img, color = _image_array(data, height, width, step, enc, big)
    return img, color, stamp


def decode_compressed_image(
    raw: bytes | memoryview, ser: Serialization
) -> tuple[NDArray[np.uint8], ColorOrder, int]:
    """Decode a ``sensor_msgs/CompressedImage`` with OpenCV (jpeg, png, …).

    Raises:
        ValueError: malformed bytes or data OpenCV cannot decode.
    """
    import cv2

    b = _Buf(raw, ser)
    stamp = b.header()
    fmt = b.string()
    data = b.bytes_seq()
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if len(data) else None
    if img is None:
        msg = f"compressed image ({fmt!r}, {len(data)} bytes) does not decode"
        raise ValueError(msg)
    if img.dtype == np.uint16:
        img = np.right_shift(img, 8).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    return np.ascontiguousarray(img, np.uint8), ("gray" if img.ndim == 2 else "bgr"), stamp


# ================================================================== stamps
_HEADER = "std_msgs/msg/Header"
_TIME = "builtin_interfaces/msg/Time"


def stamp_path(ts: Any, msgtype: str) -> str | None:
    """Where a message type keeps its time stamp, from its (stored) definition.

    Returns:
        ``"<field>.stamp"`` for a top-level ``std_msgs/Header``; ``"stamp"`` for a top-level
        ``builtin_interfaces/Time`` named ``stamp`` (ROS 2 ``rcl_interfaces/Log``);
        ``"<field>[].header.stamp"`` for a message that is one sequence of stamped messages
        (``tf/tfMessage``, ``tf2_msgs/TFMessage``); None when it has no stamp.
    """
    if ts is None or msgtype not in ts.fielddefs:
        return None
    fields = ts.fielddefs[msgtype][1]
    for name, (node, spec) in fields:
        if int(node) == 2 and spec == _HEADER:
            return f"{name}.stamp"
    for name, (node, spec) in fields:
        if int(node) == 2 and spec == _TIME and name == "stamp":
            return "stamp"
    if len(fields) == 1:
        name, (node, spec) = fields[0]
        if int(node) == 4 and int(spec[0][0]) == 2:
            inner = ts.fielddefs.get(spec[0][1])
            if inner and inner[1] and int(inner[1][0][1][0]) == 2 and inner[1][0][1][1] == _HEADER:
                return f"{name}[].header.stamp"
    return None


def _time_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _first_of(
    gen: Iterator[tuple[bytes | memoryview, int]],
) -> tuple[bytes | memoryview, int] | None:
    """First item of a message generator, which is then closed (its file handles freed)."""
    try:
        return next(gen, None)
    finally:
        getattr(gen, "close", lambda: None)()


# ================================================================== per-topic decoding
@dataclass
class TopicInfo:
    """One topic of a bag or MCAP file.

    Attributes:
        name: topic name.
        msgtype: normalised type name (``pkg/msg/Type``).
        count: message count (None when unknown without a scan).
        serialization: ``"ros1"`` or ``"cdr"``.
        fast: the stored definition has the built-in layout (fast decoders apply).
        schema_note: why the generic path is used, when it is.
    """

    name: str
    msgtype: str
    count: int | None
    serialization: Serialization
    fast: bool = True
    schema_note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


class TopicDecoder:
    """Decode the messages of one topic into event blocks or frames."""

    def __init__(self, topic: TopicInfo, typestore: Any, source: str) -> None:
        self.topic = topic
        self.typestore = typestore
        self.source = f"{source}:{topic.name}"
        self.msgtype = topic.msgtype
        self.packets = PacketDecoder(self.source)

    def _generic(self, raw: bytes | memoryview) -> Any:
        ts = self.typestore
        if ts is None or self.msgtype not in ts.fielddefs:
            msg = f"{self.source}: no definition of {self.msgtype} to decode it"
            raise ReaderError(msg)
        try:
            if self.topic.serialization == "ros1":
                return ts.deserialize_ros1(bytes(raw), self.msgtype)
            return ts.deserialize_cdr(bytes(raw), self.msgtype)
        except Exception as err:  # rosbags' SerdeError and the codec errors underneath it
            msg = (
                f"{self.source}: message does not deserialise with its stored {self.msgtype} "
                f"definition: {str(err).splitlines()[0] if str(err) else type(err).__name__}"
            )
            raise ReaderError(msg) from None

    def events(self, raw: bytes | memoryview, log_ns: int) -> EventBlock:
        """Decode one event message (EventArray family or EventPacket)."""
        ser = self.topic.serialization
        try:
            if self.msgtype in EVENT_PACKET_TYPES:
                pkt = (
                    parse_event_packet(raw, ser)
                    if self.topic.fast
                    else _packet_from_object(self._generic(raw))
                )
                return self.packets.decode(pkt)
            if self.topic.fast:
                return decode_event_array(raw, ser)
            return _event_array_from_object(self._generic(raw))
        except ValueError as err:
            msg = (
                f"{self.source}: message at t={log_ns} ns does not decode as {self.msgtype}: {err}"
            )
            raise ReaderError(msg) from None

    def frame(
        self, raw: bytes | memoryview, log_ns: int
    ) -> tuple[NDArray[np.uint8], ColorOrder, int]:
        """Decode one image message; return (image, colour order, t µs)."""
        ser = self.topic.serialization
        try:
            if self.msgtype in COMPRESSED_IMAGE_TYPES:
                img, color, stamp = decode_compressed_image(raw, ser)
            else:
                img, color, stamp = decode_image(raw, ser)
        except ValueError as err:
            msg = (
                f"{self.source}: message at t={log_ns} ns does not decode as {self.msgtype}: {err}"
            )
            raise ReaderError(msg) from None
        t_ns = stamp if stamp > 0 else log_ns  # an unset header stamp: use the receive time
        return img, color, t_ns // 1000


# ================================================================== the bag-like Recording
class MessageRecording(Recording):
    """Base of topic-based recordings (ROS1/ROS2 bags, MCAP): streams are topics.

    Subclasses provide :meth:`_topics` and :meth:`_raw_messages`; this class turns event topics
    into ``EventArray`` chunks and image topics into ``FrameStream`` chunks.
    """

    format = "messages"

    def __init__(self, path: Any) -> None:
        super().__init__(path)
        self._streams: list[StreamInfo] | None = None
        self._sensor_cache: dict[str, SensorGeometry | None] = {}
        #: external-trigger counts of event topics, filled by a complete read
        self.trigger_counts: dict[str, int] = {}
        #: first and last external-trigger time [µs] of event topics, filled by a complete read
        self.trigger_ranges: dict[str, tuple[int, int]] = {}
        #: set when this is one file of a split ROS 2 bag: which piece of which bag
        self.piece_note = ""

    # -- subclass interface -------------------------------------------------------------------
    def _topics(self) -> list[TopicInfo]:
        raise NotImplementedError

    def _typestore(self) -> Any:
        raise NotImplementedError

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[bytes | memoryview, int]]:
        """Yield (serialised bytes, log time ns) of one topic in log-time order."""
        raise NotImplementedError

    def _log_range(self, topic: str) -> tuple[int, int] | None:
        """First and last log (receive) time [ns] of a topic from the file's index, no payload.

        None when the format keeps no such index (then no time range is reported cheaply).
        """
        return None

    def _edge_messages(
        self, topic: str
    ) -> tuple[tuple[bytes | memoryview, int], tuple[bytes | memoryview, int]] | None:
        """The first and the last message (bytes, log time ns) of a topic, or None if empty.

        The last one is reached by seeking to the indexed last log time, so only the edge
        messages are read.
        """
        rng = self._log_range(topic)
        if rng is None:
            return None
        first = _first_of(self._raw_messages(topic))
        if first is None:
            return None
        last = first
        gen = self._raw_messages(topic, rng[1], None)
        try:
            for item in gen:  # normally one message (several only when they share the time)
                last = item
        finally:
            getattr(gen, "close", lambda: None)()  # free the reader's cursor/file handle
        return first, last

    def _time_range(self, t: TopicInfo) -> tuple[int, int, str, str] | None:
        """Time range of a topic without a scan: ``(t_start_us, t_end_us, source, note)``.

        ``source`` is the stamp path (``"header.stamp"``, ``"stamp"``,
        ``"transforms[].header.stamp"``) when the type carries stamps and the first and last
        messages have them set, otherwise ``"log_time"`` (the bag's receive time, from its
        index); ``note`` says why stamps were not used, when they were expected.
        """
        edges = self._edge_messages(t.name)
        if edges is None:
            return None
        (r0, l0), (r1, l1) = edges
        note = ""
        path = stamp_path(self._typestore(), t.msgtype)
        if path is not None:
            try:
                s0 = self._stamps(t, path, r0)
                s1 = self._stamps(t, path, r1)
            except (ReaderError, ValueError, AttributeError, TypeError) as err:
                note = f"{path} unreadable ({str(err).splitlines()[0] if str(err) else err!r})"
            else:
                if s0 is not None and s1 is not None and s0[0] > 0 and s1[0] > 0:
                    lo, hi = min(s0[0], s1[0]), max(s0[1], s1[1])
                    return lo // 1000, hi // 1000, path, ""
                note = f"{path} unset (0) in the first or last message"
        return min(l0, l1) // 1000, max(l0, l1) // 1000, "log_time", note

    def _stamps(self, t: TopicInfo, path: str, raw: bytes | memoryview) -> tuple[int, int] | None:
        """Smallest and largest stamp [ns] in one message (several for TF), None if it has none.

        A ``std_msgs/Header`` in first position is read straight from the bytes (frames and
        event messages can be megabytes); any other placement goes through the generic
        deserialiser, which is fine for the two small messages read.
        """
        ts = self._typestore()
        first = ts.fielddefs[t.msgtype][1][0]
        if path == f"{first[0]}.stamp" and int(first[1][0]) == 2 and first[1][1] == _HEADER:
            ns = _Buf(raw, t.serialization).header()
            return ns, ns
        msg = TopicDecoder(t, ts, str(self.path))._generic(raw)
        if path.endswith("[].header.stamp"):
            items = getattr(msg, path.split("[", 1)[0])
            vals = [_time_ns(x.header.stamp) for x in items]
            return (min(vals), max(vals)) if vals else None
        obj = msg
        for part in path.split("."):
            obj = getattr(obj, part)
        ns = _time_ns(obj)
        return ns, ns

    # -- pose topics ---------------------------------------------------------------------------
    def pose_topics(self) -> list[str]:
        """Names of the topics whose type carries a position (:data:`POSE_TYPES`)."""
        return [t.name for t in self._topics() if t.msgtype in POSE_TYPES]

    def read_positions(
        self, topic: str, child_frame: str | None = None
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Read the positions of a pose topic.

        Pose messages are small and few (tens of Hz), so they are deserialised one by one with
        the recording's typestore (no fast path needed).

        Args:
            topic: a topic of a :data:`POSE_TYPES` type.
            child_frame: for ``tf2_msgs/TFMessage`` topics, the ``child_frame_id`` to follow
                (required there, ignored otherwise).

        Returns:
            ``(t_us, xyz)``: int64 (n,) header stamps [µs] (the log time when a stamp is unset)
            and float64 (n, 3) positions [m], in log-time order.

        Raises:
            ReaderError: unknown topic, a type without a position, no definition to decode it,
                a TF topic without (or without messages for) ``child_frame``.
        """
        t = self._topic(topic)
        if t.msgtype not in POSE_TYPES:
            known = ", ".join(sorted(POSE_TYPES))
            msg = f"{self.path}: topic {topic!r} is {t.msgtype}, expected one of {known}"
            raise ReaderError(msg)
        if t.msgtype == "tf2_msgs/msg/TFMessage" and not child_frame:
            msg = f"{self.path}: topic {topic!r} is a TF stream: name the child frame to follow"
            raise ReaderError(msg)
        dec = TopicDecoder(t, self._typestore(), str(self.path))
        stamps: list[int] = []
        rows: list[tuple[float, float, float]] = []
        for raw, log_ns in self._raw_messages(t.name):
            m = dec._generic(raw)
            if t.msgtype == "tf2_msgs/msg/TFMessage":
                items = [(x.header, x.transform.translation) for x in m.transforms
                         if x.child_frame_id == child_frame]  # fmt: skip
            elif t.msgtype == "geometry_msgs/msg/PoseStamped":
                items = [(m.header, m.pose.position)]
            elif t.msgtype == "geometry_msgs/msg/TransformStamped":
                items = [(m.header, m.transform.translation)]
            elif t.msgtype == "geometry_msgs/msg/PointStamped":
                items = [(m.header, m.point)]
            else:  # PoseWithCovarianceStamped, Odometry
                items = [(m.header, m.pose.pose.position)]
            for header, p in items:
                ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
                stamps.append((ns if ns > 0 else log_ns) // 1000)
                rows.append((float(p.x), float(p.y), float(p.z)))
        if not rows:
            what = f" for child frame {child_frame!r}" if child_frame else ""
            msg = f"{self.path}: topic {topic!r} has no pose messages{what}"
            raise ReaderError(msg)
        return np.asarray(stamps, np.int64), np.asarray(rows, np.float64).reshape(-1, 3)

    # -- streams ------------------------------------------------------------------------------
    def _topic(self, name: str) -> TopicInfo:
        for t in self._topics():
            if t.name == name:
                return t
        msg = f"{self.path}: no topic {name!r}"
        raise ReaderError(msg)

    def _first_sensor(self, t: TopicInfo) -> SensorGeometry | None:
        if t.name in self._sensor_cache:
            return self._sensor_cache[t.name]
        dec = TopicDecoder(t, self._typestore(), str(self.path))
        sensor = None
        for raw, log_ns in self._raw_messages(t.name):
            kind = stream_kind(t.msgtype)
            if kind == "events":
                if t.msgtype in EVENT_PACKET_TYPES and t.fast:
                    try:
                        pk = parse_event_packet(raw, t.serialization)
                    except ValueError as err:
                        msg = f"{self.path}:{t.name}: first message does not decode: {err}"
                        raise ReaderError(msg) from None
                    w, h = pk.width, pk.height
                else:
                    blk = dec.events(raw, log_ns)
                    w, h = blk.width, blk.height
                sensor = SensorGeometry(int(w), int(h)) if w and h else self._extent(t)
            else:
                img, _, _ = dec.frame(raw, log_ns)
                sensor = SensorGeometry(int(img.shape[1]), int(img.shape[0]))
            break
        self._sensor_cache[t.name] = sensor
        return sensor

    def _extent(self, t: TopicInfo) -> SensorGeometry | None:
        """Sensor size from the largest coordinates, for messages that do not state it."""
        dec = TopicDecoder(t, self._typestore(), str(self.path))
        mx = my = -1
        for raw, log_ns in self._raw_messages(t.name):
            blk = dec.events(raw, log_ns)
            if len(blk.x):
                mx, my = max(mx, int(blk.x.max())), max(my, int(blk.y.max()))
        if mx < 0:
            return None
        size = SensorGeometry(mx + 1, my + 1)
        warn_reader(
            f"{self.path}:{t.name}: messages give no width/height; using {size} from the data"
        )
        return size

    @property
    def streams(self) -> list[StreamInfo]:
        """One stream per topic; event counts are filled in by a scan (``inspect``)."""
        if self._streams is None:
            out = []
            for t in self._topics():
                kind = stream_kind(t.msgtype)
                sensor = (
                    self._first_sensor(t) if kind in ("events", "frames") and t.count != 0 else None
                )
                extra = {"messages": t.count, "serialization": t.serialization, **t.extra}
                if not t.fast:
                    extra["decoder"] = "generic (stored definition differs from the built-in)"
                if self.piece_note:
                    extra["bag_piece"] = self.piece_note
                t0 = t1 = None
                if t.count != 0:
                    t0, t1 = self._stream_times(t, kind, extra)
                out.append(
                    StreamInfo(
                        t.name,
                        kind,
                        count=t.count if kind != "events" else (0 if t.count == 0 else None),
                        sensor=sensor,
                        t_start_us=t0,
                        t_end_us=t1,
                        msg_type=t.msgtype,
                        extra=extra,
                    )
                )
            self._streams = out
        return self._streams

    def _stream_times(
        self, t: TopicInfo, kind: str, extra: dict[str, Any]
    ) -> tuple[int | None, int | None]:
        """t_start_us/t_end_us of a stream; fills ``extra`` with where they come from.

        ``extra["log_time_range_us"]``: first/last receive time [µs] from the index (every
        stream). Event streams keep t_start/t_end None here: their times are the events' own
        (sensor clock for EVT 3.0, unrelated to stamps), filled by the counting pass of
        ``inspect`` (``time_source = "events"``). Other streams: from the stamps of their first
        and last message, else the receive times (``time_source`` says which).
        """
        rng = self._log_range(t.name)
        if rng is not None:
            extra["log_time_range_us"] = [rng[0] // 1000, rng[1] // 1000]
        if kind == "events":
            extra["time_source"] = "events"
            return None, None
        try:
            tr = self._time_range(t)
        except ReaderError as err:  # edge message unreadable: say so, keep the receive times
            extra["time_note"] = str(err)
            tr = None if rng is None else (rng[0] // 1000, rng[1] // 1000, "log_time", "")
        if tr is None:
            return None, None
        extra["time_source"] = tr[2]
        if tr[3]:
            extra["time_note"] = tr[3]
        return tr[0], tr[1]

    # -- payload ------------------------------------------------------------------------------
    def _iter_events(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[EventArray]:
        t = self._topic(info.name)
        dec = TopicDecoder(t, self._typestore(), str(self.path))
        sensor = info.sensor
        if sensor is None:
            if info.count == 0:
                return
            msg = (
                f"{self.path}:{info.name}: cannot tell the sensor size (no width/height, no events)"
            )
            raise ReaderError(msg)
        ch = EventChunker(sensor, chunk_size, start_us, stop_us, f"{self.path}:{info.name}")
        start_ns = self._seek_ns(t, start_us)
        for raw, log_ns in self._raw_messages(t.name, start_ns, None):
            blk = dec.events(raw, log_ns)
            yield from ch.push(blk.x, blk.y, blk.t, blk.p)
            if ch.past_stop:
                break
        if start_us is None and stop_us is None:
            self.trigger_counts[info.name] = dec.packets.n_triggers
            pk = dec.packets
            if pk.trigger_t_first is not None and pk.trigger_t_last is not None:
                self.trigger_ranges[info.name] = (pk.trigger_t_first, pk.trigger_t_last)
        yield from ch.finish()

    def _seek_ns(self, t: TopicInfo, start_us: int | None) -> int | None:
        """Log-time seek bound for a window start, when event times follow the log time.

        Event times are stamped before a message is recorded, so a message logged before
        ``start`` holds no event at or after ``start`` — if event and log times share a clock.
        That is checked on the first message (within 1 s); EVT 3.0 sensor time never seeks.
        """
        if start_us is None:
            return None
        for raw, log_ns in self._raw_messages(t.name):
            dec = TopicDecoder(t, self._typestore(), str(self.path))
            blk = dec.events(raw, log_ns)
            if not len(blk.t):
                return None
            if abs(int(blk.t[0]) * 1000 - log_ns) < 1_000_000_000:
                return max(0, start_us * 1000 - 1_000_000_000)
            return None
        return None

    def _iter_frames(
        self, info: StreamInfo, start_us: int | None, stop_us: int | None, chunk_size: int
    ) -> Iterator[FrameStream]:
        t = self._topic(info.name)
        dec = TopicDecoder(t, self._typestore(), str(self.path))
        batch = FrameBatcher(chunk_size)
        last = None
        for raw, log_ns in self._raw_messages(t.name):
            img, c, tu = dec.frame(raw, log_ns)
            if (start_us is not None and tu < start_us) or (stop_us is not None and tu >= stop_us):
                continue
            if last is not None and tu < last:
                warn_reader(f"{self.path}:{info.name}: frame stamps go back in time; clamped")
                tu = last
            last = tu
            yield from batch.push(img, tu, c)
        yield from batch.finish()
