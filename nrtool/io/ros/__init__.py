"""ROS recordings: ROS1 bags, ROS2 bags (sqlite3, MCAP storage) and plain MCAP files.

``formats.md`` §5–§8. One job per module, lowest first:

- :mod:`~nrtool.io.ros.msgtypes`: the message type names nrtool reads and their kinds.
- :mod:`~nrtool.io.ros.typestore`: rosbags typestores, stored definitions, layout checks.
- :mod:`~nrtool.io.ros.cdr`: the ROS1/CDR byte cursor and the CDR header writer.
- :mod:`~nrtool.io.ros.events`, :mod:`~nrtool.io.ros.images`, :mod:`~nrtool.io.ros.poses`:
  messages → arrays (and the CDR encoders of events and images).
- :mod:`~nrtool.io.ros.topics`: a topic and the decoder of its messages.
- :mod:`~nrtool.io.ros.recording`: :class:`MessageRecording`, the topic-based Recording.
- :mod:`~nrtool.io.ros.bagmeta`, :mod:`~nrtool.io.ros.ros1scan`, :mod:`~nrtool.io.ros.rosbag`,
  :mod:`~nrtool.io.ros.mcap`, :mod:`~nrtool.io.ros.mcap_writer`: the readers and the writer.

rosbags, mcap, numba and OpenCV are imported on first use, not with this package.
"""

from __future__ import annotations

from nrtool.io.ros.events import (
    EventBlock,
    EventPacket,
    PacketDecoder,
    decode_event_array,
    decode_evt3,
    decode_libcaer,
    decode_libcaer_cmp,
    decode_mono,
    parse_event_packet,
    serialize_event_array_cdr,
)
from nrtool.io.ros.images import decode_compressed_image, decode_image, serialize_image_cdr
from nrtool.io.ros.mcap import McapRecording
from nrtool.io.ros.mcap_writer import DVS_EVENT_ARRAY_MSG, IMAGE_MSG, McapEventWriter
from nrtool.io.ros.msgtypes import (
    BUILTIN_MSGDEFS,
    COMPRESSED_IMAGE_TYPES,
    EVENT_ARRAY_TYPES,
    EVENT_PACKET_TYPES,
    IMAGE_TYPES,
    IMU_TYPES,
    TRIGGER_TYPES,
    Serialization,
    normalize_msgtype,
    stream_kind,
)
from nrtool.io.ros.poses import POSE_TYPES
from nrtool.io.ros.recording import MessageRecording
from nrtool.io.ros.ros1scan import Ros1ScanRecording
from nrtool.io.ros.rosbag import RosbagRecording, open_rosbag
from nrtool.io.ros.topics import TopicDecoder, TopicInfo
from nrtool.io.ros.typestore import (
    add_builtin_types,
    builtin_typestore,
    new_typestore,
    register_schema,
    stamp_path,
)

__all__ = [
    "BUILTIN_MSGDEFS",
    "COMPRESSED_IMAGE_TYPES",
    "DVS_EVENT_ARRAY_MSG",
    "EVENT_ARRAY_TYPES",
    "EVENT_PACKET_TYPES",
    "IMAGE_MSG",
    "IMAGE_TYPES",
    "IMU_TYPES",
    "POSE_TYPES",
    "TRIGGER_TYPES",
    "EventBlock",
    "EventPacket",
    "McapEventWriter",
    "McapRecording",
    "MessageRecording",
    "PacketDecoder",
    "Ros1ScanRecording",
    "RosbagRecording",
    "Serialization",
    "TopicDecoder",
    "TopicInfo",
    "add_builtin_types",
    "builtin_typestore",
    "decode_compressed_image",
    "decode_event_array",
    "decode_evt3",
    "decode_image",
    "decode_libcaer",
    "decode_libcaer_cmp",
    "decode_mono",
    "new_typestore",
    "normalize_msgtype",
    "open_rosbag",
    "parse_event_packet",
    "register_schema",
    "serialize_event_array_cdr",
    "serialize_image_cdr",
    "stamp_path",
    "stream_kind",
]
