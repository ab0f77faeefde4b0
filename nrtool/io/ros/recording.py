"""The topic-based :class:`~nrtool.io.base.Recording`: ROS1/ROS2 bags and MCAP files.

``formats.md`` §5–§8. Streams are topics: event topics become ``EventArray`` chunks, image
topics ``FrameStream`` chunks, pose topics positions (:meth:`MessageRecording.read_positions`).
Stream times come from the stamps of the first and last message (read straight from the bytes
when the header comes first), else from the file's index of receive times.

Times: ROS stamps and event times are ns → µs by floor division (``core.units.ns_to_us``).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import EventChunker, FrameBatcher, warn_reader
from nrtool.io.base import Recording, StreamInfo
from nrtool.io.ros.cdr import ByteCursor
from nrtool.io.ros.events import parse_event_packet
from nrtool.io.ros.msgtypes import EVENT_PACKET_TYPES, stream_kind
from nrtool.io.ros.poses import POSE_TYPES, TF_TYPE, collect_positions
from nrtool.io.ros.topics import TopicDecoder, TopicInfo, first_line
from nrtool.io.ros.typestore import header_first, stamp_path, time_ns

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["MessageRecording", "RawMessage", "first_message"]

#: One message as a reader yields it: the serialised bytes and the log (receive) time [ns].
RawMessage = tuple[bytes | memoryview, int]


def first_message(gen: Iterator[RawMessage]) -> RawMessage | None:
    """First item of a message generator, which is then closed (its file handles freed)."""
    try:
        return next(gen, None)
    finally:
        getattr(gen, "close", lambda: None)()


class MessageRecording(Recording):
    """Base of topic-based recordings (ROS1/ROS2 bags, MCAP): streams are topics.

    Subclasses provide :meth:`_topics` and :meth:`_raw_messages`; this class turns event topics
    into ``EventArray`` chunks and image topics into ``FrameStream`` chunks.
    """

    format = "messages"

    def __init__(self, path: str | Path) -> None:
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

    def _typestore(self) -> Typestore | None:
        raise NotImplementedError

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Yield (serialised bytes, log time ns) of one topic in log-time order."""
        raise NotImplementedError

    def _log_range(self, topic: str) -> tuple[int, int] | None:
        """First and last log (receive) time [ns] of a topic from the file's index, no payload.

        None when the format keeps no such index (then no time range is reported cheaply).
        """
        return None

    def _edge_messages(self, topic: str) -> tuple[RawMessage, RawMessage] | None:
        """The first and the last message (bytes, log time ns) of a topic, or None if empty.

        The last one is reached by seeking to the indexed last log time, so only the edge
        messages are read.
        """
        rng = self._log_range(topic)
        if rng is None:
            return None
        first = first_message(self._raw_messages(topic))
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
                note = f"{path} unreadable ({first_line(err) if str(err) else err!r})"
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
        if ts is not None and header_first(ts, t.msgtype, path):
            ns = ByteCursor(raw, t.serialization).header()
            return ns, ns
        msg = TopicDecoder(t, ts, str(self.path)).generic(raw)
        if path.endswith("[].header.stamp"):
            items = getattr(msg, path.split("[", 1)[0])
            vals = [time_ns(x.header.stamp) for x in items]
            return (min(vals), max(vals)) if vals else None
        obj = msg
        for part in path.split("."):
            obj = getattr(obj, part)
        ns = time_ns(obj)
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
        if t.msgtype == TF_TYPE and not child_frame:
            msg = f"{self.path}: topic {topic!r} is a TF stream: name the child frame to follow"
            raise ReaderError(msg)
        dec = TopicDecoder(t, self._typestore(), str(self.path))
        msgs = ((dec.generic(raw), log_ns) for raw, log_ns in self._raw_messages(t.name))
        t_us, xyz = collect_positions(msgs, t.msgtype, child_frame)
        if not len(t_us):
            what = f" for child frame {child_frame!r}" if child_frame else ""
            msg = f"{self.path}: topic {topic!r} has no pose messages{what}"
            raise ReaderError(msg)
        return t_us, xyz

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
