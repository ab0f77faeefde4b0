"""Names of the ROS message types nrtool reads, their built-in definitions and their kinds.

``formats.md`` §5–§7. Type names are kept in the ROS 2 form ``pkg/msg/Type``
(:func:`normalize_msgtype` turns a ROS 1 ``pkg/Type`` into it). The built-in definitions
(:data:`BUILTIN_MSGDEFS`) are the reference layouts of the fast decoders and the fallback when
a file stores none (old ROS 2 sqlite bags).
"""

from __future__ import annotations

from typing import Literal

__all__ = [
    "BUILTIN_MSGDEFS",
    "COMPRESSED_IMAGE_TYPES",
    "EVENT_ARRAY_TYPES",
    "EVENT_PACKET_TYPES",
    "IMAGE_TYPES",
    "IMU_TYPES",
    "KNOWN_MD5",
    "TRIGGER_TYPES",
    "Serialization",
    "StreamKindName",
    "normalize_msgtype",
    "reference_msgtype",
    "stream_kind",
]

#: How a message is serialised: ROS 1 (packed) or CDR (aligned, ROS 2).
Serialization = Literal["ros1", "cdr"]
#: What :func:`stream_kind` answers.
StreamKindName = Literal["events", "frames", "imu", "triggers", "other"]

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
COMPRESSED_IMAGE_TYPES = frozenset({"sensor_msgs/msg/CompressedImage"})
IMU_TYPES = frozenset({"sensor_msgs/msg/Imu", "dv_ros2_msgs/msg/Imu"})
TRIGGER_TYPES = frozenset({"dv_ros2_msgs/msg/Trigger", "dv_ros_msgs/msg/Trigger"})

#: ROS1 md5 sums of the message layouts the fast decoders implement (formats.md §7).
KNOWN_MD5 = {
    "dvs_msgs/msg/EventArray": "5e8beee5a6c107e504c2e78903c224b8",
    "prophesee_event_msgs/msg/EventArray": "5e8beee5a6c107e504c2e78903c224b8",
    "event_camera_msgs/msg/EventPacket": "8a6101b351a64529ac77bd8b71074e52",
    "sensor_msgs/msg/Image": "060021388200f6f0f447d0fcd9c64743",
    "sensor_msgs/msg/CompressedImage": "8f7a12909da2c9d3332d540a0977563f",
}

_EVENT_PKGS = ("dvs_msgs", "prophesee_event_msgs", "dv_ros_msgs", "dv_ros2_msgs")
_EVENT_MSG = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
_PACKET_MSG = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\n"
    "string encoding\nbool is_bigendian\nuint8[] events\n"
)
#: Built-in message definitions (``.msg`` text), used when a file stores none and as the
#: reference layout of the fast decoders.
BUILTIN_MSGDEFS: dict[str, str] = {
    **{f"{pkg}/msg/Event": _EVENT_MSG for pkg in _EVENT_PKGS},
    **{
        f"{pkg}/msg/EventArray": (
            f"std_msgs/Header header\nuint32 height\nuint32 width\n{pkg}/Event[] events\n"
        )
        for pkg in _EVENT_PKGS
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


def reference_msgtype(msgtype: str) -> str:
    """The built-in type whose layout the fast decoder of ``msgtype`` implements.

    The event-array aliases share ``dvs_msgs/msg/EventArray``'s layout and the packet types
    ``event_camera_msgs/msg/EventPacket``'s; any other type is its own reference.
    """
    if msgtype in EVENT_ARRAY_TYPES:
        return "dvs_msgs/msg/EventArray"
    if msgtype in EVENT_PACKET_TYPES:
        return "event_camera_msgs/msg/EventPacket"
    return msgtype


def stream_kind(msgtype: str) -> StreamKindName:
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
