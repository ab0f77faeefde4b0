"""Plain MCAP files (and rosbag2's MCAP storage) through the ``mcap`` library; MCAP writer.

``formats.md`` §8. Reading: the summary section (schemas, channels, statistics, chunk indexes)
gives topics and counts without a scan, and time windows seek through the chunk indexes; a
file without summary or index (an interrupted recording) is read linearly, and a damaged or cut
file is read up to the damage with a warning naming the offset. Messages of ``ros1`` and
``cdr`` encodings go to the decoders of :mod:`nrtool.io.messages`; schemas are registered from
the file (``ros1msg``, ``ros2msg`` and — after light clean-up — ``ros2idl``), built-in
definitions fill in what a file lacks.

Writing: :class:`McapEventWriter` writes ROS2 ``dvs_msgs/msg/EventArray`` (and
``sensor_msgs/msg/Image`` for frames) serialised by the vectorised CDR encoder below, with
``ros2msg`` schemas, zstd chunks and a summary — readable by rosbags, mcap-ros2-support and
Foxglove Studio.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io._chunks import warn_reader
from nrtool.io.base import EventWriter
from nrtool.io.messages import (
    MessageRecording,
    Serialization,
    TopicInfo,
    _layout_matches,
    add_builtin_types,
    new_typestore,
    normalize_msgtype,
    register_schema,
)

__all__ = [
    "DVS_EVENT_ARRAY_MSG",
    "McapEventWriter",
    "McapRecording",
    "serialize_event_array_cdr",
    "serialize_image_cdr",
]


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


#: Largest plausible compression of Message records inside MCAP chunks (zstd on constant
#: payloads reaches a few hundred to one); summary counts beyond it are not trusted.
_MAX_RECORD_RATIO = 4096


class McapRecording(MessageRecording):
    """A plain MCAP file, or the ``.mcap`` files of a rosbag2 MCAP-storage bag directory.

    Args:
        path: the file (or the bag directory when ``files`` is given).
        files: the MCAP files to read in order (bag splits).
    """

    format = "mcap"

    def __init__(self, path: str | Path, files: list[Path] | None = None) -> None:
        super().__init__(path)
        self.files = [Path(f) for f in files] if files else [self.path]
        if files:
            self.format = "rosbag2-mcap"
        for f in self.files:
            with f.open("rb") as fh:
                if fh.read(8) != b"\x89MCAP0\r\n":
                    msg = f"{f}: not an MCAP file (expected the MCAP magic at offset 0)"
                    raise ReaderError(msg)
        self._summaries: list[Any] = [self._summary(f) for f in self.files]
        if not files:
            from nrtool.io.rosbag import mark_piece

            mark_piece(self, self.path)  # one file of a split ROS 2 bag says so
        self._topic_list: list[TopicInfo] | None = None
        self._ts: Any = None
        self._channels: dict[str, list[tuple[int, int]]] = {}  # topic → (file index, channel id)
        self._profile = ""
        #: (file index, channel id) → first, last log time ns, for files read linearly
        self._scan_ranges: dict[tuple[int, int], tuple[int, int]] = {}

    def _summary(self, f: Path) -> Any:
        from mcap.reader import make_reader

        try:
            with f.open("rb") as fh:
                return make_reader(fh).get_summary()
        except Exception:
            return None

    # ------------------------------------------------------------------ scanning
    def _scan(self, k: int) -> Iterator[Any]:
        """Yield the records of file ``k`` linearly (chunks decompressed), stopping at damage."""
        from mcap.stream_reader import StreamReader

        f = self.files[k]
        with f.open("rb") as fh:
            try:
                yield from StreamReader(
                    fh, skip_magic=False, emit_chunks=False, validate_crcs=True
                ).records
            except Exception as err:  # mcap, zstd and lz4 raise their own types for damage
                warn_reader(
                    f"{f}: damaged or truncated near offset {fh.tell()} ({_first_line(err)}); "
                    "read up to there"
                )

    def _plausible_counts(self, k: int, stats: Any) -> bool:
        """Whether the summary's message counts can be true of file ``k`` (warned if not).

        A Message record takes at least 31 bytes (opcode, length, channel, sequence and two
        times); chunks compress them, but not beyond :data:`_MAX_RECORD_RATIO` to one. A count
        above that bound (a crafted or damaged summary: 10¹² messages in a 10 kB file) is not
        reported; the messages are counted by a scan.
        """
        try:
            claimed = sum(int(v) for v in stats.channel_message_counts.values())
            claimed = max(claimed, int(stats.message_count))
            size = self.files[k].stat().st_size
        except (OSError, TypeError, ValueError):
            return False
        if claimed < 0 or claimed * 31 > size * _MAX_RECORD_RATIO:
            warn_reader(
                f"{self.files[k]}: the summary claims {claimed} messages, more than "
                f"{size:,} bytes can hold; counting them by a scan"
            )
            return False
        return True

    def _meta(
        self,
    ) -> tuple[dict[tuple[int, int], Any], dict[tuple[int, int], Any], dict[tuple[int, int], int]]:
        """Schemas, channels and per-channel message counts of all files."""
        schemas: dict[tuple[int, int], Any] = {}
        channels: dict[tuple[int, int], Any] = {}
        counts: dict[tuple[int, int], int] = {}
        from mcap.records import Channel, Header, Message, Schema

        for k, s in enumerate(self._summaries):
            stats = getattr(s, "statistics", None) if s is not None else None
            if stats is not None and not self._plausible_counts(k, stats):
                stats = None  # counted by the scan below instead
            if s is not None and stats is not None and s.channels:
                schemas.update({(k, i): v for i, v in s.schemas.items()})
                channels.update({(k, i): v for i, v in s.channels.items()})
                for cid in s.channels:
                    counts[(k, cid)] = int(stats.channel_message_counts.get(cid, 0))
                continue
            for rec in self._scan(k):
                if isinstance(rec, Schema):
                    schemas[(k, rec.id)] = rec
                elif isinstance(rec, Channel):
                    channels[(k, rec.id)] = rec
                    counts.setdefault((k, rec.id), 0)
                elif isinstance(rec, Message):
                    key = (k, rec.channel_id)
                    counts[key] = counts.get(key, 0) + 1
                    t = int(rec.log_time)
                    lo, hi = self._scan_ranges.get(key, (t, t))
                    self._scan_ranges[key] = (min(lo, t), max(hi, t))
                elif isinstance(rec, Header):
                    self._profile = rec.profile
        return schemas, channels, counts

    def _topics(self) -> list[TopicInfo]:
        if self._topic_list is not None:
            return self._topic_list
        schemas, channels, counts = self._meta()
        ts = new_typestore(builtins=False)
        registered: dict[str, bool] = {}
        for sch in schemas.values():
            name = normalize_msgtype(sch.name)
            if name not in registered and sch.data:
                registered[name] = register_schema(
                    ts, sch.name, sch.encoding, sch.data.decode("utf-8", "replace")
                )
        add_builtin_types(ts)
        self._ts = ts
        by: dict[str, TopicInfo] = {}
        for key, ch in sorted(channels.items()):
            sch = schemas.get((key[0], ch.schema_id))
            typ = normalize_msgtype(sch.name) if sch is not None else "unknown"
            enc = ch.message_encoding
            ser: Serialization = "ros1" if enc == "ros1" else "cdr"
            self._channels.setdefault(ch.topic, []).append(key)
            if ch.topic in by:
                info = by[ch.topic]
                info.count = (info.count or 0) + counts.get(key, 0)
                continue
            note = ""
            if sch is not None and sch.data and not registered.get(typ, False):
                note = f"stored {sch.encoding} schema could not be parsed; built-in definition used"
            by[ch.topic] = TopicInfo(
                ch.topic,
                typ if enc in ("ros1", "cdr") else f"{typ} ({enc})",
                counts.get(key, 0),
                ser,
                _layout_matches(ts, typ),
                note,
                extra={
                    "message_encoding": enc,
                    "schema_encoding": sch.encoding if sch is not None else None,
                },
            )
        self._topic_list = list(by.values())
        return self._topic_list

    def _typestore(self) -> Any:
        self._topics()
        return self._ts

    def _raw_messages(
        self, topic: str, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[bytes | memoryview, int]]:
        from mcap.reader import make_reader
        from mcap.records import Message

        self._topics()
        keys = self._channels.get(topic, [])
        for k, f in enumerate(self.files):
            ids = {cid for kk, cid in keys if kk == k}
            if not ids:
                continue
            s = self._summaries[k]
            if s is not None and s.chunk_indexes:
                with f.open("rb") as fh:
                    try:
                        reader = make_reader(fh, validate_crcs=True)
                        for _sch, ch, m in reader.iter_messages(
                            topics=[topic],
                            starting_at=start_ns,
                            ending_before=stop_ns,
                            log_time_order=True,
                        ):
                            if ch.id in ids:
                                yield m.data, int(m.log_time)
                    except Exception as err:  # mcap/zstd/lz4 errors: damaged chunk
                        warn_reader(
                            f"{f}: damaged chunk near offset {fh.tell()} ({_first_line(err)}); "
                            "read up to there"
                        )
                continue
            for rec in self._scan(k):
                if isinstance(rec, Message) and rec.channel_id in ids:
                    t = int(rec.log_time)
                    if (start_ns is None or t >= start_ns) and (stop_ns is None or t < stop_ns):
                        yield rec.data, t

    def _log_range(self, topic: str) -> tuple[int, int] | None:
        """Log-time range [ns] of a topic from the message indexes, without decompressing.

        Each chunk index names the offset of the chunk's MessageIndex record per channel (log
        time, offset pairs stored outside the compressed chunk); only the chunks that can hold
        the topic's first or last message are looked at. Files read linearly (no summary) use
        the ranges gathered by that scan; a summary without chunk indexes gives None.
        """
        self._topics()
        lo: int | None = None
        hi: int | None = None
        for k, cid in self._channels.get(topic, []):
            r = self._scan_ranges.get((k, cid))
            if r is None:
                r = self._index_range(k, cid)
            if r is not None:
                lo = r[0] if lo is None else min(lo, r[0])
                hi = r[1] if hi is None else max(hi, r[1])
        return None if lo is None or hi is None else (lo, hi)

    def _index_range(self, k: int, cid: int) -> tuple[int, int] | None:
        s = self._summaries[k]
        if s is None or not s.chunk_indexes:
            return None
        cands = [c for c in s.chunk_indexes if cid in c.message_index_offsets]
        if not cands:
            return None
        f = self.files[k]
        size = f.stat().st_size
        lo: int | None = None
        hi: int | None = None
        with f.open("rb") as fh:
            # chunks by start time for the first message, by end time for the last; stop as
            # soon as no later chunk can beat the best time found
            for c in sorted(cands, key=lambda c: c.message_start_time):
                if lo is not None and c.message_start_time >= lo:
                    break
                t = self._index_times(fh, c.message_index_offsets[cid], size)
                if t is not None:
                    lo = int(t.min()) if lo is None else min(lo, int(t.min()))
            for c in sorted(cands, key=lambda c: -c.message_end_time):
                if hi is not None and c.message_end_time <= hi:
                    break
                t = self._index_times(fh, c.message_index_offsets[cid], size)
                if t is not None:
                    hi = int(t.max()) if hi is None else max(hi, int(t.max()))
        return None if lo is None or hi is None else (lo, hi)

    @staticmethod
    def _index_times(fh: IO[bytes], offset: int, size: int) -> NDArray[np.uint64] | None:
        """Log times of one MessageIndex record (opcode 0x07), None when it is not one."""
        if not 0 <= offset < size - 15:
            return None
        fh.seek(offset)
        head = fh.read(9 + 6)
        if len(head) < 15 or head[0] != 0x07:
            return None
        (rl,) = struct.unpack_from("<I", head, 11)
        if rl % 16 or offset + 15 + rl > size:  # a damaged index: say nothing, the read will
            return None
        body = fh.read(rl)
        t = np.frombuffer(body, "<u8").reshape(-1, 2)[:, 0]
        return t if len(t) else None

    @property
    def metadata(self) -> dict[str, Any]:
        """Profile, library and statistics from the summary (when present)."""
        out: dict[str, Any] = {"files": [str(f) for f in self.files]}
        s = self._summaries[0]
        if s is not None and s.statistics is not None:
            st = s.statistics
            out.update(
                message_count=int(st.message_count),
                start_ns=int(st.message_start_time),
                end_ns=int(st.message_end_time),
                chunk_count=int(st.chunk_count),
            )
        out["has_summary"] = [x is not None for x in self._summaries]
        if self.piece_note:
            out["piece"] = self.piece_note
        return out


# ================================================================== writer
DVS_EVENT_MSG = "uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
DVS_EVENT_ARRAY_MSG = (
    "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n"
    "================================================================================\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
    "================================================================================\n"
    f"MSG: dvs_msgs/Event\n{DVS_EVENT_MSG}"
)
IMAGE_MSG = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n"
    "================================================================================\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)


def _cdr_header(stamp_ns: int, frame_id: str) -> bytes:
    fid = frame_id.encode() + b"\x00"
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    b = b"\x00\x01\x00\x00" + struct.pack("<iII", sec, nsec, len(fid)) + fid
    return b + b"\x00" * (-(len(b) - 4) % 4)


def serialize_event_array_cdr(ev: EventArray, frame_id: str = "camera") -> bytes:
    """CDR bytes of a ROS2 ``dvs_msgs/msg/EventArray`` (vectorised; stamp = first event).

    Element 0 takes 14 bytes and every later element 16 (``formats.md`` §6).
    """
    n = len(ev)
    stamp = int(ev.t[0]) * 1000 if n else 0
    head = _cdr_header(stamp, frame_id) + struct.pack("<III", ev.sensor.height, ev.sensor.width, n)
    if not n:
        return head
    sec = ev.t // 1_000_000
    nsec = (ev.t % 1_000_000) * 1000
    first = struct.pack(
        "<HHiIB", int(ev.x[0]), int(ev.y[0]), int(sec[0]), int(nsec[0]), int(ev.p[0])
    )
    body = np.zeros(
        max(0, n - 1),
        np.dtype(
            {
                "names": ["x", "y", "sec", "nsec", "p"],
                "formats": ["<u2", "<u2", "<i4", "<u4", "u1"],
                "offsets": [0, 2, 6, 10, 14],
                "itemsize": 16,
            }
        ),
    )
    body["x"], body["y"], body["sec"], body["nsec"], body["p"] = (
        ev.x[1:],
        ev.y[1:],
        sec[1:],
        nsec[1:],
        ev.p[1:],
    )
    # 13 bytes of element 0, one pad byte, then the 16-byte elements (the last one's pad is cut)
    return head + first + b"\x00" + body.tobytes()[:-1] if n > 1 else head + first


def serialize_image_cdr(
    img: NDArray[np.uint8], encoding: str, stamp_ns: int, frame_id: str = "camera"
) -> bytes:
    """CDR bytes of a ROS2 ``sensor_msgs/msg/Image`` (rows unpadded)."""
    h, w = img.shape[:2]
    ch = 1 if img.ndim == 2 else img.shape[2]
    enc = encoding.encode() + b"\x00"
    b = _cdr_header(stamp_ns, frame_id) + struct.pack("<III", h, w, len(enc)) + enc
    b += b"\x00"  # is_bigendian
    b += b"\x00" * (-(len(b) - 4) % 4)
    data = np.ascontiguousarray(img).tobytes()
    return b + struct.pack("<II", w * ch, len(data)) + data


class McapEventWriter(EventWriter):
    """Write events (and frames) to MCAP with ROS2 ``dvs_msgs/EventArray``/``sensor_msgs/Image``.

    Each event chunk is split into messages of at most ``events_per_message`` events; log time
    = stamp = the message's first event time. zstd chunks, with a summary and message indexes.
    Written to a temporary name and renamed on :meth:`close`.

    Args:
        path: output ``.mcap`` file.
        sensor: event resolution (message ``width``/``height``).
        events_topic: topic of the events.
        frames_topic: topic of the frames.
        frame_id: header frame id.
        events_per_message: message size.
    """

    def __init__(
        self,
        path: str | Path,
        sensor: SensorGeometry,
        *,
        events_topic: str = "/dvs/events",
        frames_topic: str = "/dvs/image_raw",
        frame_id: str = "camera",
        events_per_message: int = 20_000,
    ) -> None:
        super().__init__(path, sensor)
        self.events_topic = events_topic
        self.frames_topic = frames_topic
        self.frame_id = frame_id
        self.per_msg = max(1, int(events_per_message))
        self._fh: IO[bytes] | None = None
        self._w: Any = None
        self._ev_ch = self._img_ch = -1
        self._seq = 0

    def _open_tmp(self, tmp: Path) -> None:
        from mcap.writer import CompressionType, Writer

        from nrtool import __version__

        self._fh = tmp.open("wb")
        self._w = Writer(self._fh, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library=f"nrtool {__version__}")
        sid = self._w.register_schema(
            "dvs_msgs/msg/EventArray", "ros2msg", DVS_EVENT_ARRAY_MSG.encode()
        )
        self._ev_ch = self._w.register_channel(self.events_topic, "cdr", sid)
        iid = self._w.register_schema("sensor_msgs/msg/Image", "ros2msg", IMAGE_MSG.encode())
        self._img_ch = self._w.register_channel(self.frames_topic, "cdr", iid)

    def _writer(self) -> Any:
        if self._w is None:
            msg = "McapEventWriter is not open (use it as a context manager)"
            raise RuntimeError(msg)
        return self._w

    def _write_events(self, ev: EventArray) -> None:
        w = self._writer()
        for a in range(0, len(ev), self.per_msg):
            part = ev[a : a + self.per_msg]
            t_ns = int(part.t[0]) * 1000
            w.add_message(
                self._ev_ch,
                log_time=t_ns,
                data=serialize_event_array_cdr(part, self.frame_id),
                publish_time=t_ns,
                sequence=self._seq,
            )
            self._seq += 1

    def _write_frames(self, frames: FrameStream) -> None:
        # frames become sensor_msgs/Image messages (mono8, bgr8 or rgb8)
        w = self._writer()
        enc = {"gray": "mono8", "bgr": "bgr8", "rgb": "rgb8"}[frames.color]
        for img, t in zip(frames.frames, frames.t, strict=True):
            t_ns = int(t) * 1000
            w.add_message(
                self._img_ch,
                log_time=t_ns,
                publish_time=t_ns,
                sequence=self._seq,
                data=serialize_image_cdr(img, enc, t_ns, self.frame_id),
            )
            self._seq += 1

    def _finish(self) -> None:
        self._writer().finish()  # summary, indexes and footer
        if self._fh is not None:
            self._fh.close()
        self._fh = None
        self._w = None

    def _discard(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self._w = None
