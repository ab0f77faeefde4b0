"""Plain MCAP files written by mcap's writers (and nrtool's writer read back by the references)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType, Writer
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, open_recording
from nrtool.io.ros.mcap import McapRecording
from nrtool.io.ros.mcap_writer import DVS_EVENT_ARRAY_MSG, IMAGE_MSG, McapEventWriter

S = SensorGeometry(346, 260)


def _ev(rng, n, t0=1_600_000_000_000_000):
    t = np.sort(rng.integers(t0, t0 + 1_000_000, n))
    return EventArray.from_arrays(
        rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.integers(0, 2, n), S
    )


def _write_ros2(path: Path, ev: EventArray, per: int = 300, chunk_size: int = 1 << 20) -> None:
    with path.open("wb") as fh:
        w = Ros2Writer(fh, chunk_size=chunk_size)
        sch = w.register_msgdef("dvs_msgs/msg/EventArray", DVS_EVENT_ARRAY_MSG)
        isch = w.register_msgdef("sensor_msgs/msg/Image", IMAGE_MSG)
        for a in range(0, len(ev), per):
            part = ev[a : a + per]
            msg = {
                "header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "dvs"},
                "height": 260,
                "width": 346,
                "events": [
                    {
                        "x": int(x),
                        "y": int(y),
                        "polarity": bool(p),
                        "ts": {"sec": int(t) // 10**6, "nanosec": int(t) % 10**6 * 1000},
                    }
                    for x, y, t, p in zip(part.x, part.y, part.t, part.p, strict=True)
                ],
            }
            w.write_message("/dvs/events", sch, msg, log_time=int(part.t[-1]) * 1000)
        img = np.arange(12, dtype=np.uint8).reshape(3, 4)
        w.write_message(
            "/cam/image",
            isch,
            {
                "header": {"stamp": {"sec": 3, "nanosec": 0}, "frame_id": "c"},
                "height": 3,
                "width": 4,
                "encoding": "mono8",
                "is_bigendian": 0,
                "step": 4,
                "data": img.ravel().tolist(),
            },
            log_time=3 * 10**9,
        )
        w.finish()


def test_mcap_ros2_writer_file(tmp_path, rng):
    ev = _ev(rng, 1000)
    path = tmp_path / "a.mcap"
    _write_ros2(path, ev)
    with open_recording(path) as rec:
        assert rec.format == "mcap"
        info = {s.name: s for s in rec.streams}
        assert info["/dvs/events"].extra["messages"] == 4
        assert info["/cam/image"].count == 1
        assert rec.read_events().equals(ev)
        fr = rec.read_frames("/cam/image")
    assert fr.t.tolist() == [3_000_000]
    assert np.array_equal(fr.frames[0], np.arange(12).reshape(3, 4))


def test_mcap_ros1_profile(tmp_path, rng):
    ts = get_typestore(Stores.ROS1_NOETIC)
    types = get_types_from_msg("uint16 x\nuint16 y\ntime ts\nbool polarity\n", "dvs_msgs/msg/Event")
    types.update(
        get_types_from_msg(
            "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n",
            "dvs_msgs/msg/EventArray",
        )
    )
    ts.register(types)
    Event, Arr = ts.types["dvs_msgs/msg/Event"], ts.types["dvs_msgs/msg/EventArray"]
    Time, Header = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    ev = _ev(rng, 40)
    msg = Arr(
        header=Header(seq=0, stamp=Time(sec=0, nanosec=0), frame_id=""),
        height=260,
        width=346,
        events=[
            Event(
                x=int(x),
                y=int(y),
                ts=Time(sec=int(t) // 10**6, nanosec=int(t) % 10**6 * 1000),
                polarity=bool(p),
            )
            for x, y, t, p in zip(ev.x, ev.y, ev.t, ev.p, strict=True)
        ],
    )
    path = tmp_path / "r1.mcap"
    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.LZ4)
        w.start(profile="ros1")
        sid = w.register_schema(
            "dvs_msgs/EventArray",
            "ros1msg",
            ts.generate_msgdef("dvs_msgs/msg/EventArray", ros_version=1)[0].encode(),
        )
        cid = w.register_channel("/dvs/events", "ros1", sid)
        w.add_message(
            cid,
            log_time=10,
            data=ts.serialize_ros1(msg, "dvs_msgs/msg/EventArray"),
            publish_time=10,
        )
        w.finish()
    with open_recording(path) as rec:
        assert rec.streams[0].msg_type == "dvs_msgs/msg/EventArray"
        assert rec.read_events().equals(ev)


def test_mcap_without_summary_and_cut(tmp_path, rng):
    ev = _ev(rng, 3000)
    path = tmp_path / "a.mcap"
    _write_ros2(path, ev, per=250, chunk_size=4000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])

    def read():
        with open_recording(cut) as rec:
            return rec.streams, rec.read_events()

    with pytest.warns(ReaderWarning, match="damaged or truncated near offset"):
        streams, got = read()
    assert 0 < len(got) < len(ev)
    assert len(got) % 250 == 0
    assert got.equals(ev[: len(got)])
    assert {s.name for s in streams} >= {"/dvs/events"}


def test_our_writer_is_read_by_rosbags_and_mcap_ros2(tmp_path, rng):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    ev = _ev(rng, 5001)
    fr = FrameStream(rng.integers(0, 255, (2, 260, 346), dtype=np.uint8), ev.t[[0, 100]], "gray")
    path = tmp_path / "ours.mcap"
    with McapEventWriter(path, S, events_per_message=2000) as w:
        w.write_events(ev)
        w.write_frames(fr)
    n = 0
    with AnyReader([path]) as r:
        for con, _t, raw in r.messages():
            m = r.deserialize(raw, con.msgtype)
            if con.msgtype == "dvs_msgs/msg/EventArray":
                n += len(m.events)
            else:
                assert m.encoding == "mono8"
                assert m.data.size == 346 * 260
    assert n == len(ev)
    with path.open("rb") as fh:
        decoded = list(
            make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        )
    assert sum(len(d.events) for _s, c, _m, d in decoded if c.topic == "/dvs/events") == len(ev)
    with open_recording(path) as rec:
        assert rec.read_events().equals(ev)
        assert np.array_equal(rec.read_frames().frames, fr.frames)


def _json_mcap(path, times, claim=None):
    """An MCAP file of JSON messages on ``/json`` at log ``times``; ``claim``: a forged count."""
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="")
        sid = w.register_schema("Thing", "jsonschema", b"{}")
        cid = w.register_channel("/json", "json", sid)
        for t in times:
            w.add_message(cid, log_time=t, data=b"{}", publish_time=t)
        if claim is not None:
            stats = w._Writer__statistics  # the writer's own statistics record, before writing
            stats.channel_message_counts[cid] = claim
            stats.message_count = claim
        w.finish()


def test_non_ros_channels_are_other(tmp_path):
    path = tmp_path / "j.mcap"
    _json_mcap(path, [1])
    with open_recording(path) as rec:
        assert [(s.name, s.kind, s.count) for s in rec.streams] == [("/json", "other", 1)]


def test_not_mcap(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"\x89MCAP0\r\n")
    with open_recording(p) as rec, pytest.warns(ReaderWarning):
        assert rec.streams == []

    q = tmp_path / "y.mcap"
    q.write_bytes(b"nope")
    with pytest.raises(ReaderError, match="not an MCAP file"):
        McapRecording(q)


def test_implausible_summary_counts_are_recounted(tmp_path):
    # a crafted summary claims 10**12 messages in a file of a few hundred bytes (issue 9 §4)
    path = tmp_path / "lie.mcap"
    _json_mcap(path, range(3), claim=10**12)

    def streams() -> list[tuple[str, int | None]]:
        with open_recording(path) as rec:
            return [(s.name, s.count) for s in rec.streams]

    with pytest.warns(ReaderWarning, match=r"lie\.mcap: the summary claims 1000000000000"):
        got = streams()
    assert got == [("/json", 3)]
