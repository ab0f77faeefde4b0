"""One topic of a bag or MCAP file, and the decoder of its messages into events or frames.

A topic whose stored definition has the built-in layout (``TopicInfo.fast``) is decoded
straight from the serialised bytes (:mod:`nrtool.io.ros.events`, :mod:`nrtool.io.ros.images`);
any other goes through rosbags' generic deserialiser built from the stored definition.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nrtool.core.frames import ColorOrder
from nrtool.errors import ReaderError
from nrtool.io.ros.events import (
    EventBlock,
    PacketDecoder,
    decode_event_array,
    event_array_from_object,
    packet_from_object,
    parse_event_packet,
)
from nrtool.io.ros.images import decode_compressed_image, decode_image
from nrtool.io.ros.msgtypes import COMPRESSED_IMAGE_TYPES, EVENT_PACKET_TYPES, Serialization

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["TopicDecoder", "TopicInfo", "first_line"]


def first_line(err: BaseException) -> str:
    """The first line of an exception's text (its type name when it has none)."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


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
        extra: format-specific details reported in the stream's ``extra``.
    """

    name: str
    msgtype: str
    count: int | None
    serialization: Serialization
    fast: bool = True
    schema_note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


class TopicDecoder:
    """Decode the messages of one topic into event blocks or frames.

    Args:
        topic: the topic.
        typestore: the recording's typestore (stored definitions), None when it has none.
        source: the file, for error messages (``file:topic``).
    """

    def __init__(self, topic: TopicInfo, typestore: Typestore | None, source: str) -> None:
        self.topic = topic
        self.typestore = typestore
        self.source = f"{source}:{topic.name}"
        self.msgtype = topic.msgtype
        self.packets = PacketDecoder(self.source)

    def generic(self, raw: bytes | memoryview) -> Any:
        """Deserialise one message with rosbags (a message object of the stored definition).

        Raises:
            ReaderError: no definition of the type, or bytes that do not deserialise.
        """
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
                f"definition: {first_line(err)}"
            )
            raise ReaderError(msg) from None

    def events(self, raw: bytes | memoryview, log_ns: int) -> EventBlock:
        """Decode one event message (EventArray family or EventPacket).

        Raises:
            ReaderError: the message does not decode (names the file, topic and log time).
        """
        ser = self.topic.serialization
        try:
            if self.msgtype in EVENT_PACKET_TYPES:
                pkt = (
                    parse_event_packet(raw, ser)
                    if self.topic.fast
                    else packet_from_object(self.generic(raw))
                )
                return self.packets.decode(pkt)
            if self.topic.fast:
                return decode_event_array(raw, ser)
            return event_array_from_object(self.generic(raw))
        except ValueError as err:
            msg = (
                f"{self.source}: message at t={log_ns} ns does not decode as {self.msgtype}: {err}"
            )
            raise ReaderError(msg) from None

    def frame(
        self, raw: bytes | memoryview, log_ns: int
    ) -> tuple[NDArray[np.uint8], ColorOrder, int]:
        """Decode one image message; return (image, colour order, t µs).

        Raises:
            ReaderError: the message does not decode.
        """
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
