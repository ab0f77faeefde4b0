"""Positions from pose messages (``geometry_msgs``, ``nav_msgs/Odometry``, TF).

Pose messages are small and few (tens of Hz), so they are deserialised one by one with the
recording's typestore (no fast path needed); :func:`message_positions` picks the header and
the position out of each kind.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool.io.ros.typestore import time_ns

__all__ = ["POSE_TYPES", "TF_TYPE", "collect_positions", "message_positions"]

TF_TYPE = "tf2_msgs/msg/TFMessage"
#: message types whose position :meth:`MessageRecording.read_positions` reads
POSE_TYPES = frozenset(
    {
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "geometry_msgs/msg/TransformStamped",
        "geometry_msgs/msg/PointStamped",
        "nav_msgs/msg/Odometry",
        TF_TYPE,
    }
)


def message_positions(msg: Any, msgtype: str, child_frame: str | None) -> list[tuple[Any, Any]]:
    """``(header, point)`` pairs of one deserialised pose message.

    Args:
        msg: a rosbags message object of a :data:`POSE_TYPES` type.
        msgtype: its type.
        child_frame: for TF messages, the ``child_frame_id`` to keep.

    Returns:
        One pair (several or none for TF); ``point`` has ``x``, ``y``, ``z`` [m].
    """
    if msgtype == TF_TYPE:
        return [(x.header, x.transform.translation) for x in msg.transforms
                if x.child_frame_id == child_frame]  # fmt: skip
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return [(msg.header, msg.pose.position)]
    if msgtype == "geometry_msgs/msg/TransformStamped":
        return [(msg.header, msg.transform.translation)]
    if msgtype == "geometry_msgs/msg/PointStamped":
        return [(msg.header, msg.point)]
    return [(msg.header, msg.pose.pose.position)]  # PoseWithCovarianceStamped, Odometry


def collect_positions(
    messages: Iterable[tuple[Any, int]], msgtype: str, child_frame: str | None
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Stamps and positions of a sequence of deserialised pose messages.

    Args:
        messages: ``(message object, log time ns)`` in log-time order.
        msgtype: their type (:data:`POSE_TYPES`).
        child_frame: for TF messages, the ``child_frame_id`` to follow.

    Returns:
        ``(t_us, xyz)``: int64 (n,) header stamps [µs] (the log time when a stamp is unset)
        and float64 (n, 3) positions [m]; n = 0 when no message holds a position.
    """
    stamps: list[int] = []
    rows: list[tuple[float, float, float]] = []
    for m, log_ns in messages:
        for header, p in message_positions(m, msgtype, child_frame):
            ns = time_ns(header.stamp)
            stamps.append((ns if ns > 0 else log_ns) // 1000)
            rows.append((float(p.x), float(p.y), float(p.z)))
    return np.asarray(stamps, np.int64), np.asarray(rows, np.float64).reshape(-1, 3)
