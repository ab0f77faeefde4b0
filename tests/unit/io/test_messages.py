"""Message decoders on hand-built payloads and on bytes serialised by rosbags (independent)."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io.ros import (
    EventPacket,
    PacketDecoder,
    decode_compressed_image,
    decode_event_array,
    decode_evt3,
    decode_image,
    decode_libcaer,
    decode_libcaer_cmp,
    decode_mono,
    new_typestore,
    parse_event_packet,
    register_schema,
    serialize_event_array_cdr,
    serialize_image_cdr,
    stream_kind,
)
from nrtool.io.ros.events import new_evt3_state

EVENT = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
ARRAY = "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n"


def _store(ros1: bool):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = get_types_from_msg(EVENT, "dvs_msgs/msg/Event")
    types.update(get_types_from_msg(ARRAY, "dvs_msgs/msg/EventArray"))
    ts.register(types)
    return ts


def _rosbags_array(ts, x, y, t_us, p, frame_id="cam"):
    Event = ts.types["dvs_msgs/msg/Event"]
    EventArrayMsg = ts.types["dvs_msgs/msg/EventArray"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    evs = [
        Event(
            x=int(a),
            y=int(b),
            ts=Time(sec=int(t) // 1_000_000, nanosec=int(t) % 1_000_000 * 1000),
            polarity=bool(c),
        )
        for a, b, t, c in zip(x, y, t_us, p, strict=True)
    ]
    hdr = (
        Header(stamp=Time(sec=5, nanosec=7), frame_id=frame_id)
        if "seq" not in ts.fielddefs["std_msgs/msg/Header"][1][0][0]
        else None
    )
    if hdr is None:
        hdr = Header(seq=3, stamp=Time(sec=5, nanosec=7), frame_id=frame_id)
    return EventArrayMsg(header=hdr, height=260, width=346, events=evs)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 17])
@pytest.mark.parametrize("frame_id", ["", "c", "camera", "cam1234"])
def test_cdr_event_array_matches_rosbags(rng, n, frame_id):
    ts = _store(ros1=False)
    x, y = rng.integers(0, 346, n), rng.integers(0, 260, n)
    t = np.sort(rng.integers(1_600_000_000_000_000, 1_600_000_010_000_000, n))
    p = rng.integers(0, 2, n)
    raw = ts.serialize_cdr(_rosbags_array(ts, x, y, t, p, frame_id), "dvs_msgs/msg/EventArray")
    blk = decode_event_array(raw, "cdr")
    assert (blk.width, blk.height, blk.stamp_ns) == (346, 260, 5_000_000_007)
    assert blk.x.tolist() == x.tolist()
    assert blk.y.tolist() == y.tolist()
    assert blk.t.tolist() == t.tolist()
    assert blk.p.tolist() == p.tolist()


@pytest.mark.parametrize("n", [0, 1, 5])
def test_ros1_event_array_matches_rosbags(rng, n):
    ts = _store(ros1=True)
    x, y = rng.integers(0, 346, n), rng.integers(0, 260, n)
    t = np.sort(rng.integers(1_600_000_000_000_000, 1_600_000_010_000_000, n))
    p = rng.integers(0, 2, n)
    raw = ts.serialize_ros1(_rosbags_array(ts, x, y, t, p), "dvs_msgs/msg/EventArray")
    blk = decode_event_array(raw, "ros1")
    assert blk.x.tolist() == x.tolist()
    assert blk.t.tolist() == t.tolist()
    assert blk.p.tolist() == p.tolist()


def test_our_cdr_serialiser_is_read_by_rosbags(rng):
    ts = _store(ros1=False)
    s = SensorGeometry(346, 260)
    ev = EventArray.from_arrays(
        rng.integers(0, 346, 9),
        rng.integers(0, 260, 9),
        np.sort(rng.integers(0, 10**12, 9)),
        rng.integers(0, 2, 9),
        s,
    )
    msg = ts.deserialize_cdr(serialize_event_array_cdr(ev), "dvs_msgs/msg/EventArray")
    assert [e.x for e in msg.events] == ev.x.tolist()
    assert [e.ts.sec * 1_000_000 + e.ts.nanosec // 1000 for e in msg.events] == ev.t.tolist()
    assert decode_event_array(serialize_event_array_cdr(ev), "cdr").t.tolist() == ev.t.tolist()


def test_truncated_event_array_is_a_value_error(rng):
    ts = _store(ros1=False)
    raw = ts.serialize_cdr(
        _rosbags_array(ts, [1, 2], [3, 4], [10, 20], [0, 1]), "dvs_msgs/msg/EventArray"
    )
    with pytest.raises(ValueError, match="events need"):
        decode_event_array(raw[:-8], "cdr")
    with pytest.raises(ValueError, match="encapsulation"):
        decode_event_array(b"\x01\x00\x00\x00" + raw[4:], "cdr")


# ------------------------------------------------------------------ EVT 3.0
def _w(typ, val):
    return (typ << 12) | val


def _evt3(words):
    return np.asarray(words, "<u2").view(np.uint8)


def test_evt3_addresses_vectors_and_triggers():
    words = [
        _w(0x8, 1),
        _w(0x6, 5),  # t = 1<<12 | 5 = 4101
        _w(0x0, 7),  # y = 7
        _w(0x2, 10 | (1 << 11)),  # ON event at x=10
        _w(0x3, 100),  # base x 100, OFF
        _w(0x4, 0b100000000101),  # x = 100, 102, 111
        _w(0x5, 0b10000001),  # x = 112, 119
        _w(0xA, (3 << 8) | 1),  # trigger id 3 value 1
        _w(0x6, 9),
        _w(0x2, 11),
    ]
    blk, trig = decode_evt3(_evt3(words))
    assert blk.x.tolist() == [10, 100, 102, 111, 112, 119, 11]
    assert blk.y.tolist() == [7] * 7
    assert blk.p.tolist() == [1, 0, 0, 0, 0, 0, 0]
    assert blk.t.tolist() == [4101] * 6 + [4105]
    assert trig.tolist() == [[4101, 1, 3]]


def test_evt3_wraps_and_keeps_state_across_packets():
    state = new_evt3_state()
    a, _ = decode_evt3(_evt3([_w(0x8, 4095), _w(0x6, 4000), _w(0x0, 1), _w(0x2, 2)]), state)
    b, _ = decode_evt3(_evt3([_w(0x8, 0), _w(0x6, 3), _w(0x2, 3)]), state)  # y carried over
    assert a.t.tolist() == [(4095 << 12) | 4000]
    assert b.t.tolist() == [(1 << 24) + 3]
    assert b.y.tolist() == [1]


def test_libcaer_rollover_inside_packet():
    ts = np.array([2**31 - 5, 2**31 - 1, 3], np.int64)
    data = np.array(
        [(1 << 17) | (2 << 2) | 0b11, (4 << 17) | (5 << 2) | 0b01, (6 << 17) | 1], "<u4"
    )
    raw = np.empty(6, "<u4")
    raw[0::2], raw[1::2] = data, ts
    blk = decode_libcaer(raw.view(np.uint8), time_base_ns=1_000_000_500)
    assert blk.x.tolist() == [1, 4, 6]
    assert blk.y.tolist() == [2, 5, 0]
    assert blk.p.tolist() == [1, 0, 0]
    assert blk.t.tolist() == [1_000_000 + 2**31 - 5, 1_000_000 + 2**31 - 1, 1_000_000 + 3 + 2**31]


def test_libcaer_cmp_words():
    words = [
        _w(2, 30),
        _w(3, 40 | (1 << 11)),  # event (30, 40) ON at t = 0
        _w(0, 1),
        _w(1, 7),  # t = 4096 + 7
        _w(4, 100),
        _w(5, 0b00000011),  # base y 100 OFF: (30, 100), (30, 101)
        _w(5, 0b10000000),  # base 108: (30, 115)
    ]
    blk = decode_libcaer_cmp(_evt3(words), time_base_ns=2_000_000_000)
    assert blk.x.tolist() == [30, 30, 30, 30]
    assert blk.y.tolist() == [40, 100, 101, 115]
    assert blk.p.tolist() == [1, 0, 0, 0]
    assert blk.t.tolist() == [2_000_000, 2_004_103, 2_004_103, 2_004_103]


def test_mono_words():
    w = np.array([(1 << 63) | (5 << 48) | (6 << 32) | 1500, (7 << 48) | (8 << 32) | 2999], "<u8")
    blk = decode_mono(w.view(np.uint8), time_base_ns=10_000)
    assert blk.x.tolist() == [6, 8]
    assert blk.y.tolist() == [5, 7]
    assert blk.p.tolist() == [1, 0]
    assert blk.t.tolist() == [11, 12]


def test_packet_decoder_unknown_encoding():
    pkt = EventPacket(0, 10, 10, 0, 0, "evt2", False, np.zeros(4, np.uint8))
    with pytest.raises(ReaderError, match="encoding 'evt2' is not supported"):
        PacketDecoder("bag").decode(pkt)


def test_event_packet_cdr_and_ros1_layouts():
    ts2 = new_typestore()
    ts1 = get_typestore(Stores.ROS1_NOETIC)
    ts1.register(
        get_types_from_msg(
            "std_msgs/Header header\nuint32 height\nuint32 width\nuint64 seq\nuint64 time_base\n"
            "string encoding\nbool is_bigendian\nuint8[] events\n",
            "event_camera_msgs/msg/EventPacket",
        )
    )
    for ts, ser in ((ts2, "cdr"), (ts1, "ros1")):
        Msg = ts.types["event_camera_msgs/msg/EventPacket"]
        Header = ts.types["std_msgs/msg/Header"]
        Time = ts.types["builtin_interfaces/msg/Time"]
        kw = {"seq": 1} if ser == "ros1" else {}
        msg = Msg(
            header=Header(stamp=Time(sec=1, nanosec=2), frame_id="f", **kw),
            height=480,
            width=640,
            seq=9,
            time_base=123,
            encoding="mono",
            is_bigendian=False,
            events=np.arange(16, dtype=np.uint8),
        )
        raw = (
            ts.serialize_cdr(msg, msg.__msgtype__)
            if ser == "cdr"
            else ts.serialize_ros1(msg, msg.__msgtype__)
        )
        pk = parse_event_packet(raw, ser)
        assert (pk.height, pk.width, pk.seq, pk.time_base, pk.encoding) == (
            480,
            640,
            9,
            123,
            "mono",
        )
        assert pk.events.tolist() == list(range(16))


# ------------------------------------------------------------------ images
def _image_cdr(img, enc, step=None, big=False):
    ts = new_typestore()
    Image = ts.types["sensor_msgs/msg/Image"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    h, w = img.shape[:2]
    row = img.reshape(h, -1).view(np.uint8) if img.dtype != np.uint8 else img.reshape(h, -1)
    if big and img.dtype == np.uint16:
        row = img.astype(">u2").reshape(h, -1).view(np.uint8)
    step = step or row.shape[1]
    data = np.zeros((h, step), np.uint8)
    data[:, : row.shape[1]] = row
    msg = Image(
        header=Header(stamp=Time(sec=3, nanosec=4000), frame_id="c"),
        height=h,
        width=w,
        encoding=enc,
        is_bigendian=int(big),
        step=step,
        data=data.ravel(),
    )
    return ts.serialize_cdr(msg, "sensor_msgs/msg/Image")


@pytest.mark.parametrize(
    ("enc", "chans", "color"),
    [
        ("mono8", 1, "gray"),
        ("rgb8", 3, "rgb"),
        ("bgr8", 3, "bgr"),
        ("rgba8", 4, "rgb"),
        ("bgra8", 4, "bgr"),
    ],
)
def test_image_encodings_with_step_padding(rng, enc, chans, color):
    img = rng.integers(0, 255, (5, 7, chans) if chans > 1 else (5, 7), dtype=np.uint8)
    out, c, stamp = decode_image(_image_cdr(img, enc, step=7 * chans + 3), "cdr")
    assert c == color
    assert stamp == 3_000_004_000
    assert np.array_equal(out, img[..., :3] if chans > 1 else img)


@pytest.mark.parametrize("big", [False, True])
def test_mono16(rng, big):
    img = rng.integers(0, 65535, (4, 6), dtype=np.uint16)
    out, c, _ = decode_image(_image_cdr(img, "mono16", big=big), "cdr")
    assert c == "gray"
    assert np.array_equal(out, (img >> 8).astype(np.uint8))


def test_bayer_uses_cv_bridge_mapping(rng):
    bayer = rng.integers(0, 255, (8, 8), dtype=np.uint8)
    out, c, _ = decode_image(_image_cdr(bayer, "bayer_rggb8"), "cdr")
    assert c == "bgr"
    assert np.array_equal(out, cv2.cvtColor(bayer, cv2.COLOR_BayerBG2BGR))


def test_unknown_image_encoding(rng):
    with pytest.raises(ValueError, match="not supported"):
        decode_image(_image_cdr(np.zeros((2, 2), np.uint8), "32FC1"), "cdr")


def test_our_image_serialiser_round_trip(rng):
    img = rng.integers(0, 255, (3, 4, 3), dtype=np.uint8)
    out, c, stamp = decode_image(serialize_image_cdr(img, "bgr8", 5_000), "cdr")
    assert c == "bgr"
    assert stamp == 5_000
    assert np.array_equal(out, img)
    msg = new_typestore().deserialize_cdr(
        serialize_image_cdr(img, "bgr8", 5_000), "sensor_msgs/msg/Image"
    )
    assert (msg.width, msg.height, msg.step, msg.encoding) == (4, 3, 12, "bgr8")


@pytest.mark.parametrize(("ext", "fmt"), [(".png", "png"), (".jpg", "bgr8; jpeg compressed bgr8")])
def test_compressed_image(rng, ext, fmt):
    img = np.full((16, 16, 3), (10, 120, 250), np.uint8)
    ok, enc = cv2.imencode(ext, img)
    assert ok
    ts = new_typestore()
    Msg = ts.types["sensor_msgs/msg/CompressedImage"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    raw = ts.serialize_cdr(
        Msg(header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""), format=fmt, data=enc.ravel()),
        "sensor_msgs/msg/CompressedImage",
    )
    out, c, stamp = decode_compressed_image(raw, "cdr")
    assert c == "bgr"
    assert stamp == 0
    assert np.abs(out.astype(int) - img).max() <= (0 if ext == ".png" else 8)


def test_corrupt_compressed_image():
    body = struct.pack("<iII", 0, 0, 1) + b"\x00" + b"\x00" * 3 + struct.pack("<I", 4) + b"png\x00"
    body += struct.pack("<I", 5) + b"abcde"
    with pytest.raises(ValueError, match="does not decode"):
        decode_compressed_image(b"\x00\x01\x00\x00" + body, "cdr")


# ------------------------------------------------------------------ schemas
def test_ros2idl_schema_is_parsed():
    idl = (
        "================================================================================\n"
        "IDL: dvs_msgs/msg/Event\n"
        "module dvs_msgs {\n  module msg {\n"
        '    @verbatim (language="comment", text=\n      "an event")\n'
        "    struct Event {\n      uint16 x;\n      uint16 y;\n"
        "      builtin_interfaces::msg::Time ts;\n      boolean polarity;\n    };\n  };\n};\n"
    )
    ts = new_typestore(builtins=False)
    assert register_schema(ts, "dvs_msgs/msg/Event", "ros2idl", idl)
    assert [f for f, _ in ts.fielddefs["dvs_msgs/msg/Event"][1]] == ["x", "y", "ts", "polarity"]
    assert not register_schema(new_typestore(builtins=False), "a/msg/B", "ros2idl", "struct {")


def test_stream_kinds():
    assert stream_kind("dvs_msgs/EventArray") == "events"
    assert stream_kind("event_array_msgs/msg/EventArray") == "events"
    assert stream_kind("sensor_msgs/CompressedImage") == "frames"
    assert stream_kind("sensor_msgs/msg/Imu") == "imu"
    assert stream_kind("std_msgs/msg/String") == "other"
