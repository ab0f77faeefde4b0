"""``inspect`` of bags and MCAP: a time range for every stream, pieces of split bags, hostile
metadata (issue 9 §7). Bags are written in tmp_path by rosbags' writers; real ones are read in
place through the ``realdata`` fixture."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, open_recording
from nrtool.io.convert import summarize
from nrtool.io.ros.recording import MessageRecording

T0 = 1_600_000_000_000_000_000  # ns
LAG = 7_000_000  # ns: receive time is 7 ms after the stamp, so the two are told apart


def _stamped_bag(path: Path, kind: str, n: int = 40) -> dict[str, tuple[int, int]]:
    """A bag with pose, TF, string, image and an unset-stamp pose topic.

    Returns the expected (t_start_us, t_end_us) per topic: stamps where set, else receive times.
    """
    ros1 = kind == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.fielddefs:  # the Noetic store lacks it
        ts.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]
    hkw = {"seq": 0} if ros1 else {}

    def hdr(ns: int) -> object:
        return T["std_msgs/msg/Header"](
            stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="map", **hkw
        )

    def pose(ns: int) -> object:
        P = T["geometry_msgs/msg/Pose"]
        return T["geometry_msgs/msg/PoseStamped"](
            header=hdr(ns),
            pose=P(
                position=T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        )

    def tf(ns: int) -> object:
        V = T["geometry_msgs/msg/Vector3"]
        Q = T["geometry_msgs/msg/Quaternion"]
        tr = [
            T["geometry_msgs/msg/TransformStamped"](
                header=hdr(ns + d),
                child_frame_id=f"c{d}",
                transform=T["geometry_msgs/msg/Transform"](
                    translation=V(x=0.0, y=0.0, z=0.0), rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0)
                ),
            )
            for d in (0, 1000)  # 1 µs apart: the range spans the transforms of a message
        ]
        return T["tf2_msgs/msg/TFMessage"](transforms=tr)

    def img(ns: int) -> object:
        return T["sensor_msgs/msg/Image"](
            header=hdr(ns),
            height=2,
            width=3,
            encoding="mono8",
            is_bigendian=0,
            step=3,
            data=np.arange(6, dtype=np.uint8),
        )

    topics = {
        "/pose": ("geometry_msgs/msg/PoseStamped", pose),
        "/tf": ("tf2_msgs/msg/TFMessage", tf),
        "/chatter": ("std_msgs/msg/String", lambda ns: T["std_msgs/msg/String"](data="hi")),
        "/cam": ("sensor_msgs/msg/Image", img),
        "/unset": ("geometry_msgs/msg/PoseStamped", lambda ns: pose(0)),
    }
    stamps = [T0 + 10_000_000 * k + 123 for k in range(n)]
    want: dict[str, tuple[int, int]] = {}
    for topic in topics:
        if topic in ("/chatter", "/unset"):
            want[topic] = ((stamps[0] + LAG) // 1000, (stamps[-1] + LAG) // 1000)
        elif topic == "/tf":
            want[topic] = (stamps[0] // 1000, (stamps[-1] + 1000) // 1000)
        else:
            want[topic] = (stamps[0] // 1000, stamps[-1] // 1000)

    def ser(m: object, typ: str) -> bytes:
        return ts.serialize_ros1(m, typ) if ros1 else ts.serialize_cdr(m, typ)

    if ros1:
        with Writer1(path) as w:
            conns = {t: w.add_connection(t, typ, typestore=ts) for t, (typ, _) in topics.items()}
            for ns in stamps:
                for t, (typ, f) in topics.items():
                    w.write(conns[t], ns + LAG, ser(f(ns), typ))
    else:
        plugin = StoragePlugin.SQLITE3 if kind == "sqlite3" else StoragePlugin.MCAP
        with Writer2(path, version=9, storage_plugin=plugin) as w:
            conns = {t: w.add_connection(t, typ, typestore=ts) for t, (typ, _) in topics.items()}
            for ns in stamps:
                for t, (typ, f) in topics.items():
                    w.write(conns[t], ns + LAG, ser(f(ns), typ))
    return want


SOURCES = {
    "/pose": "header.stamp",
    "/tf": "transforms[].header.stamp",
    "/chatter": "log_time",
    "/cam": "header.stamp",
    "/unset": "log_time",
}


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_every_stream_has_a_time_range_saying_its_source(tmp_path, kind):
    path = tmp_path / ("b.bag" if kind == "ros1" else "b2")
    want = _stamped_bag(path, kind)
    with open_recording(path) as rec:
        got = {s.name: s for s in rec.streams}
    for topic, (a, b) in want.items():
        s = got[topic]
        assert (s.t_start_us, s.t_end_us) == (a, b), topic
        assert s.extra["time_source"] == SOURCES[topic], topic
        log = [(T0 + 123 + LAG) // 1000, (T0 + 123 + LAG + 390_000_000) // 1000]
        assert s.extra["log_time_range_us"] == log
    assert "unset" in got["/unset"].extra["time_note"]
    assert got["/cam"].kind == "frames"


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_time_range_reads_only_the_edge_messages(tmp_path, kind, monkeypatch):
    path = tmp_path / ("b.bag" if kind == "ros1" else "b2")
    _stamped_bag(path, kind, n=300)
    seen = {"n": 0}
    orig = MessageRecording._edge_messages

    def counting(self, topic):
        gen_orig = self._raw_messages

        def gen(*a, **k):
            for item in gen_orig(*a, **k):
                seen["n"] += 1
                yield item

        self._raw_messages = gen
        try:
            return orig(self, topic)
        finally:
            del self._raw_messages

    monkeypatch.setattr(MessageRecording, "_edge_messages", counting)
    with open_recording(path) as rec:
        streams = rec.streams
    assert all(s.t_start_us is not None for s in streams)
    # 4 topics are time-ranged (/cam is a frame stream too): 2 messages each, not 300
    assert seen["n"] <= 2 * len(streams)


def test_ros1_example_bag_turtles_tf_rosout(realdata):
    path = realdata.path("ros1/example.bag")
    gt = realdata.gt("ros1/example.bag")["readers"]["rosbags"]
    with open_recording(path) as rec:
        got = {s.name: s for s in rec.streams}
    # an independent reference: rosbags' reader over every message
    ref: dict[str, list[int]] = {}
    stamps: dict[str, list[int]] = {}
    with AnyReader([path]) as r:
        for c, t, raw in r.messages():
            ref.setdefault(c.topic, []).append(t)
            if c.topic in ("/rosout", "/tf"):
                m = r.deserialize(raw, c.msgtype)
                hs = [m.header] if c.topic == "/rosout" else [x.header for x in m.transforms]
                stamps.setdefault(c.topic, []).append(
                    [h.stamp.sec * 10**9 + h.stamp.nanosec for h in hs]
                )
    assert set(got) == set(gt["topics"])
    for name, s in got.items():
        assert s.count == gt["topics"][name]["count"]
        assert s.extra["log_time_range_us"] == [min(ref[name]) // 1000, max(ref[name]) // 1000]
        assert s.t_start_us is not None
        assert s.t_end_us is not None
    pose = got["/turtle1/pose"]
    assert pose.extra["time_source"] == "log_time"  # turtlesim/Pose has no header
    assert (pose.t_start_us, pose.t_end_us) == tuple(pose.extra["log_time_range_us"])
    assert got["/rosout"].extra["time_source"] == "header.stamp"
    assert got["/tf"].extra["time_source"] == "transforms[].header.stamp"
    # from the first and the last message only (/rosout's stamps are not in log order)
    for topic in ("/rosout", "/tf"):
        edge = stamps[topic][0] + stamps[topic][-1]
        assert got[topic].t_start_us == min(edge) // 1000
        assert got[topic].t_end_us == max(edge) // 1000
    lo = min(s.extra["log_time_range_us"][0] for s in got.values())
    hi = max(s.extra["log_time_range_us"][1] for s in got.values())
    assert (lo, hi) == (gt["start_ns"] // 1000, gt["end_ns"] // 1000)


@pytest.mark.parametrize("rel", ["ros2_sqlite3/talker", "ros2_mcap/talker"])
def test_ros2_talker_ranges_match_the_ground_truth(realdata, rel):
    gt = realdata.gt("ros2_sqlite3/talker/talker.db3")["readers"]["sqlite3(raw SQL)"]["topics"]
    with open_recording(realdata.path(rel)) as rec:
        got = {s.name: s for s in rec.streams}
    for name in ("/topic", "/rosout"):
        assert got[name].extra["log_time_range_us"] == [
            gt[name]["min_ns"] // 1000,
            gt[name]["max_ns"] // 1000,
        ]
    assert got["/topic"].extra["time_source"] == "log_time"  # std_msgs/String
    assert (got["/topic"].t_start_us, got["/topic"].t_end_us) == (
        gt["/topic"]["min_ns"] // 1000,
        gt["/topic"]["max_ns"] // 1000,
    )
    assert got["/parameter_events"].t_start_us is None  # no message: no range
    if "mcap" in rel:  # rcl_interfaces/Log's `stamp` (the sqlite bag stores a cut definition)
        assert got["/rosout"].extra["time_source"] == "stamp"
        assert got["/rosout"].t_start_us <= got["/rosout"].extra["log_time_range_us"][0]


def test_ros1_triggers_get_a_time_range(realdata):
    rel = "ros1/test_events_1.bag"
    ev = realdata.gt(rel)["readers"]["rosbags"]["events"]
    with open_recording(realdata.path(rel)) as rec:
        s = rec.streams[0]
        assert s.extra["time_source"] == "events"
        assert s.extra["log_time_range_us"] == [1675956550318916, 1675956552394989]
        out = summarize(rec)
        a, b = rec.trigger_ranges[s.name]
        trig = [x for x in out if x.kind == "triggers"]
    assert trig[0].count == 4157
    assert (trig[0].t_start_us, trig[0].t_end_us) == (a, b)  # inspect shows the range too
    assert trig[0].extra["time_source"].startswith("trigger t")
    assert (out[0].t_start_us, out[0].t_end_us) == (ev["first_ts_us"], ev["last_ts_us"])
    # trigger words share the CD events' sensor clock (the first one comes 5 µs earlier)
    assert ev["first_ts_us"] - 1000 <= a < b <= ev["last_ts_us"] + 1000


# ------------------------------------------------------------------ split ROS 2 bags
def _chatter_piece(path: Path, storage: str, t0: int, n: int) -> Path:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        for k in range(n):
            m = ts.types["std_msgs/msg/String"](data=f"m{k}")
            w.write(c, t0 + k * 1000, ts.serialize_cdr(m, "std_msgs/msg/String"))
    return next(path.glob(f"*.{'db3' if storage == 'sqlite3' else 'mcap'}"))


def _split_bag(tmp_path: Path, storage: str) -> tuple[Path, list[Path]]:
    """Two pieces of 3 and 5 messages with the metadata.yaml rosbag2 writes for a split bag."""
    bag = tmp_path / "split"
    bag.mkdir()
    ext = "db3" if storage == "sqlite3" else "mcap"
    pieces = []
    for k, (t0, n) in enumerate([(10**9, 3), (2 * 10**9, 5)]):
        f = _chatter_piece(tmp_path / f"p{k}", storage, t0, n)
        pieces.append(shutil.move(f, bag / f"split_{k}.{ext}"))
    qos = '""'
    (bag / "metadata.yaml").write_text(
        f"""rosbag2_bagfile_information:
  version: 5
  storage_identifier: {storage}
  duration:
    nanoseconds: 1000004000
  starting_time:
    nanoseconds_since_epoch: 1000000000
  message_count: 8
  topics_with_message_count:
    - topic_metadata:
        name: /chatter
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: {qos}
      message_count: 8
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - split_0.{ext}
    - split_1.{ext}
  files:
    - path: split_0.{ext}
      starting_time:
        nanoseconds_since_epoch: 1000000000
      duration:
        nanoseconds: 2000
      message_count: 3
    - path: split_1.{ext}
      starting_time:
        nanoseconds_since_epoch: 2000000000
      duration:
        nanoseconds: 4000
      message_count: 5
"""
    )
    return bag, [Path(p) for p in pieces]


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_one_piece_of_a_split_bag_reports_that_piece(tmp_path, storage):
    bag, pieces = _split_bag(tmp_path, storage)
    with open_recording(bag) as rec:
        (s,) = rec.streams
        assert s.count == 8
        assert (s.t_start_us, s.t_end_us) == (10**6, 2 * 10**6 + 4)
    for k, (piece, n, t) in enumerate(zip(pieces, (3, 5), (10**6, 2 * 10**6), strict=True)):
        with pytest.warns(ReaderWarning, match=rf"piece {k + 1} of 2 of ROS 2 bag .*split"):
            rec = open_recording(piece)
        with rec:
            assert rec.path == piece
            (s,) = rec.streams
            assert s.count == n
            assert (s.t_start_us, s.t_end_us) == (t, t + (n - 1))
            assert f"inspect {bag}" in s.extra["bag_piece"]
            assert "piece" in rec.metadata
            assert len(list(rec._raw_messages("/chatter"))) == n


def test_the_only_file_of_a_bag_is_the_bag(tmp_path):
    f = _chatter_piece(tmp_path / "one", "sqlite3", 10**9, 4)
    with open_recording(f) as rec:  # no warning: filterwarnings=error would fail
        assert rec.path == f.parent
        assert rec.streams[0].count == 4


# ------------------------------------------------------------------ hostile metadata.yaml
def _meta_case(tmp_path: Path, text: str | None) -> Path:
    bag = tmp_path / "m"
    _chatter_piece(bag, "sqlite3", 10**9, 5)
    if text is not None:
        (bag / "metadata.yaml").write_text(text)
    return bag


@pytest.mark.parametrize("count", ["1000000000000", "-3", "lots", "[1, 2]"])
def test_implausible_message_counts_are_recounted(tmp_path, count):
    bag = _meta_case(tmp_path, None)
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("message_count: 5", f"message_count: {count}"))
    rec = open_recording(bag)
    with pytest.warns(ReaderWarning, match=r"metadata.yaml says .* the .db3 files hold 5"):
        streams = rec.streams
    with rec:
        assert streams[0].count == 5
        assert rec.metadata["message_count"] in (None, 10**12, -3)


BOMB = 'a: &a ["l","l","l","l","l","l","l","l","l"]\n' + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(8)
)


@pytest.mark.parametrize("text", ["- a\n- b\n", "hello\n", "", "\x00\xff garbage: [", BOMB])
def test_metadata_that_is_not_a_bag_mapping_falls_back_to_the_data_file(tmp_path, text):
    bag = _meta_case(tmp_path, text)
    with open_recording(bag) as rec:
        (s,) = summarize(rec)
    assert s.count == 5
    assert s.t_start_us == 10**6


def test_huge_metadata_is_one_line_error(tmp_path):
    bag = _meta_case(tmp_path, None)
    with (bag / "metadata.yaml").open("r+b") as fh:
        fh.truncate(17 << 20)  # sparse: no disk used
    with pytest.raises(ReaderError) as err:
        open_recording(bag)
    msg = str(err.value)
    assert "metadata.yaml" in msg
    assert "\n" not in msg


@pytest.mark.parametrize("damage", ["truncate", "overwrite"])
def test_damaged_db3_is_one_line_error_naming_the_bag(tmp_path, damage):
    bag = _meta_case(tmp_path, None)
    db = next(bag.glob("*.db3"))
    data = bytearray(db.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:
        data[100:4000] = b"\xab" * 3900
    db.write_bytes(bytes(data))
    for target in (bag, db):
        with pytest.raises(ReaderError) as err, open_recording(target) as rec:
            summarize(rec)
        assert str(bag) in str(err.value)
        assert "\n" not in str(err.value)
