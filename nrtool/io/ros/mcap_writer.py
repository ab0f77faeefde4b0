"""Events (and frames) → MCAP with ROS 2 ``dvs_msgs/EventArray`` and ``sensor_msgs/Image``.

``formats.md`` §8. Messages are serialised by the vectorised CDR encoders
(:func:`~nrtool.io.ros.events.serialize_event_array_cdr`,
:func:`~nrtool.io.ros.images.serialize_image_cdr`), with ``ros2msg`` schemas, zstd chunks and
a summary — readable by rosbags, mcap-ros2-support and Foxglove Studio. Written to a temporary
name and renamed on close (:class:`~nrtool.io.base.EventWriter`, through
:mod:`nrtool.core.atomic`).

mcap is imported on first use, not with this module.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.io.base import EventWriter
from nrtool.io.ros.events import serialize_event_array_cdr
from nrtool.io.ros.images import serialize_image_cdr

__all__ = ["DVS_EVENT_ARRAY_MSG", "DVS_EVENT_MSG", "IMAGE_MSG", "McapEventWriter"]

_SEP = "=" * 80 + "\n"
#: the definitions a ``std_msgs/Header`` needs, appended to each schema
_HEADER_DEFS = (
    f"{_SEP}MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    f"{_SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
DVS_EVENT_MSG = "uint16 x\nuint16 y\nbuiltin_interfaces/Time ts\nbool polarity\n"
#: ``ros2msg`` schema of ``dvs_msgs/msg/EventArray`` (with its dependencies)
DVS_EVENT_ARRAY_MSG = (
    "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n"
    f"{_HEADER_DEFS}{_SEP}MSG: dvs_msgs/Event\n{DVS_EVENT_MSG}"
)
#: ``ros2msg`` schema of ``sensor_msgs/msg/Image`` (with its dependencies)
IMAGE_MSG = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    f"uint32 step\nuint8[] data\n{_HEADER_DEFS}"
)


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
