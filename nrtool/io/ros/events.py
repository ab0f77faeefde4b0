"""Event messages → event columns: ``dvs_msgs/EventArray`` and ``event_camera_msgs/EventPacket``.

``formats.md`` §6–§7. Every decoder works on the **serialised bytes** of a message (ROS1 or CDR)
and returns numpy arrays that are views over, or single vectorised passes through, those
bytes; no per-event Python loop runs on the fast paths:

- ``dvs_msgs/EventArray`` and its field-for-field aliases (``prophesee_event_msgs``,
  ``dv_ros_msgs``, ``dv_ros2_msgs``): ROS1 packs every event in 13 bytes; in CDR element 0
  takes 14 bytes and every later element 16 (its start is 2 mod 4), so element 0 is read apart
  from the rest (:func:`~nrtool.io.codecs.decode_dvs_elements`).
- ``event_camera_msgs/EventPacket`` (and the legacy ``event_array_msgs/EventArray``): the
  ``events`` byte array is a view; encodings ``evt3`` (:mod:`nrtool.io.evt`) and
  ``libcaer_cmp`` (:mod:`nrtool.io.codecs`) are decoded by compiled kernels, ``libcaer`` and
  ``mono`` by numpy. EVT 3.0
  is stateful across messages (24-bit time, unwrapped) and carries external triggers, counted
  separately (:class:`PacketDecoder`).

Times: event times are ns → µs by floor division; EVT 3.0 and libcaer_cmp times are µs;
``mono`` is ns after ``time_base``. :func:`serialize_event_array_cdr` writes the CDR form.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.errors import ReaderError
from nrtool.io import evt
from nrtool.io.codecs import decode_cmp_words, decode_dvs_elements
from nrtool.io.ros.cdr import ByteCursor, cdr_header
from nrtool.io.ros.msgtypes import Serialization
from nrtool.io.ros.typestore import time_ns

__all__ = [
    "CDR_EVENT_DTYPE",
    "EVT3_STATE_LEN",
    "EventBlock",
    "EventPacket",
    "PacketDecoder",
    "decode_event_array",
    "decode_evt3",
    "decode_libcaer",
    "decode_libcaer_cmp",
    "decode_mono",
    "event_array_from_object",
    "new_evt3_state",
    "packet_from_object",
    "parse_event_packet",
    "serialize_event_array_cdr",
]

I64 = NDArray[np.int64]

#: A CDR ``dvs_msgs/Event`` after element 0 (16 bytes: element k ≥ 1 starts at 2 mod 4).
CDR_EVENT_DTYPE = np.dtype(
    {
        "names": ["x", "y", "sec", "nsec", "p"],
        "formats": ["<u2", "<u2", "<i4", "<u4", "u1"],
        "offsets": [0, 2, 6, 10, 14],
        "itemsize": 16,
    }
)


@dataclass
class EventBlock:
    """Events decoded from one message (t in µs).

    Attributes:
        x: column, int (n,) (uint16 on the fast path, int64 otherwise).
        y: row, int (n,).
        t: µs, int64 (n,).
        p: 1 = ON, int (n,).
        width: declared sensor width (0 when the message does not say).
        height: declared sensor height.
        stamp_ns: the message header stamp (ns).
        n_triggers: external-trigger words seen (EVT 3.0).
    """

    x: NDArray[Any]
    y: NDArray[Any]
    t: I64
    p: NDArray[Any]
    width: int = 0
    height: int = 0
    stamp_ns: int = 0
    n_triggers: int = 0


# ================================================================== dvs_msgs / aliases
def decode_event_array(raw: bytes | memoryview, ser: Serialization) -> EventBlock:
    """Decode a ``dvs_msgs/EventArray`` (or alias) from its serialised bytes.

    Raises:
        ValueError: the bytes do not hold the layout (the message says where).
    """
    b = ByteCursor(raw, ser)
    stamp = b.header()
    height, width = b.u32(), b.u32()
    n = b.u32()
    o = b.pos
    layout: tuple[int, int, tuple[int, ...], tuple[int, ...], bool]
    if ser == "ros1":
        need = 13 * n
        layout = 13, 13, (0, 2, 4, 8, 12), (0, 2, 4, 8, 12), False
    else:
        need = 13 + 16 * (n - 1) - 1 if n > 1 else 13 * n
        layout = 14, 16, (0, 2, 4, 8, 12), (0, 2, 6, 10, 14), True
    if o + need > len(raw):
        msg = f"{n} events need {need} bytes at {o}, the message has {len(raw) - o}"
        raise ValueError(msg)
    x, y, t, p = decode_dvs_elements(np.frombuffer(raw, np.uint8), o, n, layout)
    return EventBlock(x, y, t, p, width, height, stamp)


def event_array_from_object(msg: Any) -> EventBlock:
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
    return EventBlock(
        x,
        y,
        t,
        p,
        int(getattr(msg, "width", 0)),
        int(getattr(msg, "height", 0)),
        time_ns(msg.header.stamp),
    )


def serialize_event_array_cdr(ev: EventArray, frame_id: str = "camera") -> bytes:
    """CDR bytes of a ROS2 ``dvs_msgs/msg/EventArray`` (vectorised; stamp = first event).

    Element 0 takes 14 bytes and every later element 16 (``formats.md`` §6).
    """
    n = len(ev)
    stamp = int(ev.t[0]) * 1000 if n else 0
    head = cdr_header(stamp, frame_id) + struct.pack("<III", ev.sensor.height, ev.sensor.width, n)
    if not n:
        return head
    sec = ev.t // 1_000_000
    nsec = (ev.t % 1_000_000) * 1000
    first = struct.pack(
        "<HHiIB", int(ev.x[0]), int(ev.y[0]), int(sec[0]), int(nsec[0]), int(ev.p[0])
    )
    body = np.zeros(max(0, n - 1), CDR_EVENT_DTYPE)
    body["x"], body["y"], body["sec"], body["nsec"], body["p"] = (
        ev.x[1:],
        ev.y[1:],
        sec[1:],
        nsec[1:],
        ev.p[1:],
    )
    # 13 bytes of element 0, one pad byte, then the 16-byte elements (the last one's pad is cut)
    return head + first + b"\x00" + body.tobytes()[:-1] if n > 1 else head + first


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
    b = ByteCursor(raw, ser)
    stamp = b.header()
    height, width = b.u32(), b.u32()
    seq, time_base = b.u64(), b.u64()
    enc = b.string()
    big = bool(b.u8())
    return EventPacket(stamp, height, width, seq, time_base, enc, big, b.bytes_seq())


def packet_from_object(msg: Any) -> EventPacket:
    """Generic path: an EventPacket from a rosbags message object (any stored layout)."""
    return EventPacket(
        time_ns(msg.header.stamp),
        int(msg.height),
        int(msg.width),
        int(msg.seq),
        int(msg.time_base),
        str(msg.encoding),
        bool(msg.is_bigendian),
        np.asarray(msg.events, dtype=np.uint8),
    )


def _words16(data: NDArray[np.uint8], big: bool) -> NDArray[np.uint16]:
    n = len(data) // 2
    return np.frombuffer(data, ">u2" if big else "<u2", count=n).astype(np.uint16, copy=False)


#: The EVT 3.0 decoder state of an EventPacket stream: int64 (``EVT3_STATE_LEN``,).
EVT3_STATE_LEN = evt.EVT_ENCODINGS["evt 3.0"].state_len


def new_evt3_state() -> I64:
    """A fresh EVT 3.0 decoder state for an EventPacket stream.

    Packets are cut from a stream whose time base the sender already applied, so the events
    before the first TIME_HIGH of the stream are kept (times from TIME_HIGH 0), not dropped.
    """
    return evt.new_evt_state("evt 3.0", time_base_known=True)


def decode_evt3(
    data: NDArray[np.uint8], state: I64 | None = None, big: bool = False
) -> tuple[EventBlock, I64]:
    """Decode EVT 3.0 words (stateful across calls through ``state``).

    Args:
        data: the packet's ``events`` bytes (uint8, even length).
        state: the decoder state (:func:`new_evt3_state`) carried from the previous packet of
            the stream, updated in place; None for a lone packet.
        big: is_bigendian.

    Returns:
        The events (t in sensor µs, unwrapped) and the external triggers as an int64 (m, 3)
        array of ``(t µs, value, id)``.

    Raises:
        ValueError: ``state`` is not an int64 (``EVT3_STATE_LEN``,) array.
    """
    st = new_evt3_state() if state is None else state
    if st.shape != (EVT3_STATE_LEN,) or st.dtype != np.int64:
        msg = f"EVT 3.0 state must be int64 ({EVT3_STATE_LEN},), got {st.dtype} {st.shape}"
        raise ValueError(msg)
    x, y, t, p, trig, _ = evt.decode_evt3(_words16(data, big), st)
    tr = np.stack([trig["t"], trig["value"], trig["id"]], axis=1).astype(np.int64, copy=False)
    return EventBlock(x, y, t, p, n_triggers=len(tr)), tr


def decode_libcaer_cmp(
    data: NDArray[np.uint8],
    time_base_ns: int,
    state: I64 | None = None,
    big: bool = False,
) -> EventBlock:
    """Decode ``libcaer_cmp`` words; t µs = time_base/1000 + (time_high | time_low).

    The time words are relative to the packet's ``time_base`` and start from 0 in every packet
    (verified on the real DAVIS346 bag: Σ(t − t0) matches the upstream test), so ``state`` is
    normally None.
    """
    st = np.zeros(5, np.int64) if state is None else state
    x, y, t, p = decode_cmp_words(_words16(data, big), st, time_base_ns // 1000)
    return EventBlock(x, y, t, p)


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
    """Stateful decoder of one EventPacket stream (evt3 carries state across messages).

    Args:
        source: ``file:topic``, for error messages.

    Attributes:
        n_triggers: external-trigger words seen so far.
        triggers: the int64 (m, 3) trigger arrays of each packet, kept when
            ``keep_triggers`` is set.
        trigger_t_first: first external-trigger time [µs] (EVT 3.0), None before the first.
        trigger_t_last: last external-trigger time [µs].
    """

    SUPPORTED = ("evt3", "libcaer", "libcaer_cmp", "mono", "trigger")

    def __init__(self, source: str = "") -> None:
        self.source = source
        self._evt3 = new_evt3_state()
        self.n_triggers = 0
        self.triggers: list[I64] = []
        self.keep_triggers = False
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
            self._note_triggers(trig)
        elif enc == "libcaer_cmp":
            # Each packet's time is relative to its own time_base: the state starts afresh.
            blk = decode_libcaer_cmp(pkt.events, pkt.time_base, None, pkt.is_bigendian)
        elif enc == "libcaer":
            blk = decode_libcaer(pkt.events, pkt.time_base, pkt.is_bigendian)
        elif enc == "mono":
            blk = decode_mono(pkt.events, pkt.time_base, pkt.is_bigendian)
        elif enc == "trigger":
            self.n_triggers += len(pkt.events) // 8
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

    def _note_triggers(self, trig: I64) -> None:
        self.n_triggers += len(trig)
        if not len(trig):
            return
        lo, hi = int(trig[:, 0].min()), int(trig[:, 0].max())
        if self.trigger_t_first is None or lo < self.trigger_t_first:
            self.trigger_t_first = lo
        if self.trigger_t_last is None or hi > self.trigger_t_last:
            self.trigger_t_last = hi
        if self.keep_triggers:
            self.triggers.append(trig)
