"""ROS1 and ROS2 bags written in tmp_path by rosbags' writers (independent serialisers)."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, open_recording
from nrtool.io.ros.ros1scan import Ros1ScanRecording, ros1_records_fit

EVENT = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
OLD_EVENT = "uint16 x\nuint16 y\nuint64 time\nbool polarity\n"  # pre-2015 rpg_dvs_ros layout


def _store(ros1: bool, pkg: str = "dvs_msgs", event: str = EVENT):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = get_types_from_msg(event, f"{pkg}/msg/Event")
    types.update(
        get_types_from_msg(
            f"std_msgs/Header header\nuint32 height\nuint32 width\n{pkg}/Event[] events\n",
            f"{pkg}/msg/EventArray",
        )
    )
    ts.register(types)
    return ts


def _msgs(ts, pkg, rng, n_msgs=4, per=50, old=False):
    Event = ts.types[f"{pkg}/msg/Event"]
    Arr = ts.types[f"{pkg}/msg/EventArray"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    hkw = {"seq": 0} if "seq" in [f for f, _ in ts.fielddefs["std_msgs/msg/Header"][1]] else {}
    t = 1_600_000_000_000_000
    out, xs, ys, ts_, ps = [], [], [], [], []
    for _ in range(n_msgs):
        x = rng.integers(0, 346, per)
        y = rng.integers(0, 260, per)
        tt = t + np.sort(rng.integers(0, 10_000, per))
        t += 10_000
        p = rng.integers(0, 2, per)
        if old:
            evs = [
                Event(x=int(a), y=int(b), time=int(c) * 1000, polarity=bool(d))
                for a, b, c, d in zip(x, y, tt, p, strict=True)
            ]
        else:
            evs = [
                Event(
                    x=int(a),
                    y=int(b),
                    ts=Time(sec=int(c) // 10**6, nanosec=int(c) % 10**6 * 1000),
                    polarity=bool(d),
                )
                for a, b, c, d in zip(x, y, tt, p, strict=True)
            ]
        stamp = Time(sec=int(tt[0]) // 10**6, nanosec=int(tt[0]) % 10**6 * 1000)
        out.append(
            (
                int(tt[-1]) * 1000 + 500_000,
                Arr(
                    header=Header(stamp=stamp, frame_id="dvs", **hkw),
                    height=260,
                    width=346,
                    events=evs,
                ),
            )
        )
        xs.append(x), ys.append(y), ts_.append(tt), ps.append(p)
    return out, (np.concatenate(xs), np.concatenate(ys), np.concatenate(ts_), np.concatenate(ps))


def _images(ts, rng, kind, n=3):
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    hkw = {"seq": 0} if "seq" in [f for f, _ in ts.fielddefs["std_msgs/msg/Header"][1]] else {}
    out, imgs = [], []
    for k in range(n):
        t_us = 1_600_000_000_000_000 + 33_000 * k
        stamp = Time(sec=t_us // 10**6, nanosec=t_us % 10**6 * 1000)
        img = rng.integers(0, 255, (260, 346), dtype=np.uint8)
        imgs.append((t_us, img))
        if kind == "raw":
            msg = ts.types["sensor_msgs/msg/Image"](
                header=Header(stamp=stamp, frame_id="dvs", **hkw),
                height=260,
                width=346,
                encoding="mono8",
                is_bigendian=0,
                step=346,
                data=img.ravel(),
            )
        else:
            _ok, enc = cv2.imencode(".png", img)
            msg = ts.types["sensor_msgs/msg/CompressedImage"](
                header=Header(stamp=stamp, frame_id="dvs", **hkw), format="png", data=enc.ravel()
            )
        out.append((t_us * 1000 + 1000, msg))
    return out, imgs


def _check(rec, want, imgs_raw, imgs_comp):
    names = {s.name: s for s in rec.streams}
    assert names["/dvs/events"].kind == "events"
    assert names["/dvs/image_raw"].kind == "frames"
    assert names["/dvs/image_raw"].count == 3
    assert names["/dvs/events"].sensor.width == 346
    ev = rec.read_events("/dvs/events")
    x, y, t, p = want
    assert ev.x.tolist() == x.tolist()
    assert ev.y.tolist() == y.tolist()
    assert ev.t.tolist() == t.tolist()
    assert ev.p.tolist() == p.tolist()
    for topic, imgs in (("/dvs/image_raw", imgs_raw), ("/dvs/image_raw/compressed", imgs_comp)):
        fr = rec.read_frames(topic)
        assert fr.t.tolist() == [t0 for t0, _ in imgs]
        assert np.array_equal(fr.frames, np.stack([im for _, im in imgs]))
    # a window through the log-time seek gives the same events as slicing
    a, b = int(t[60]), int(t[170])
    assert rec.read_events("/dvs/events", start_us=a, stop_us=b).equals(ev.window(a, b))


@pytest.mark.parametrize("compression", [None, "lz4", "bz2"])
def test_ros1_bag_dvs_and_images(tmp_path, rng, compression):
    ts = _store(ros1=True)
    ev_msgs, want = _msgs(ts, "dvs_msgs", rng)
    raw, imgs_raw = _images(ts, rng, "raw")
    comp, imgs_comp = _images(ts, rng, "comp")
    path = tmp_path / "dvs.bag"
    w = Writer1(path)
    if compression:
        w.set_compression(getattr(Writer1.CompressionFormat, compression.upper()))
    with w:
        ce = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=ts)
        ci = w.add_connection("/dvs/image_raw", "sensor_msgs/msg/Image", typestore=ts)
        cc = w.add_connection(
            "/dvs/image_raw/compressed", "sensor_msgs/msg/CompressedImage", typestore=ts
        )
        for conn, msgs, typ in (
            (ce, ev_msgs, "dvs_msgs/msg/EventArray"),
            (ci, raw, "sensor_msgs/msg/Image"),
            (cc, comp, "sensor_msgs/msg/CompressedImage"),
        ):
            for t_ns, m in msgs:
                w.write(conn, t_ns, ts.serialize_ros1(m, typ))
    with open_recording(path) as rec:
        assert rec.format == "rosbag1"
        _check(rec, want, imgs_raw, imgs_comp)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_dvs_and_images(tmp_path, rng, storage):
    ts = _store(ros1=False)
    ev_msgs, want = _msgs(ts, "dvs_msgs", rng)
    raw, imgs_raw = _images(ts, rng, "raw")
    comp, imgs_comp = _images(ts, rng, "comp")
    path = tmp_path / "bag2"
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer2(path, version=9, storage_plugin=plugin) as w:
        for topic, msgs, typ in (
            ("/dvs/events", ev_msgs, "dvs_msgs/msg/EventArray"),
            ("/dvs/image_raw", raw, "sensor_msgs/msg/Image"),
            ("/dvs/image_raw/compressed", comp, "sensor_msgs/msg/CompressedImage"),
        ):
            conn = w.add_connection(topic, typ, typestore=ts)
            for t_ns, m in msgs:
                w.write(conn, t_ns, ts.serialize_cdr(m, typ))
    with open_recording(path) as rec:
        assert rec.format == ("rosbag2" if storage == "sqlite3" else "rosbag2-mcap")
        _check(rec, want, imgs_raw, imgs_comp)


@pytest.mark.parametrize("pkg", ["prophesee_event_msgs", "dv_ros_msgs"])
def test_ros1_aliases(tmp_path, rng, pkg):
    ts = _store(ros1=True, pkg=pkg)
    msgs, want = _msgs(ts, pkg, rng, n_msgs=2)
    path = tmp_path / "a.bag"
    with Writer1(path) as w:
        c = w.add_connection("/events", f"{pkg}/msg/EventArray", typestore=ts)
        for t_ns, m in msgs:
            w.write(c, t_ns, ts.serialize_ros1(m, f"{pkg}/msg/EventArray"))
    with open_recording(path) as rec:
        assert rec.streams[0].kind == "events"
        assert rec.read_events().t.tolist() == want[2].tolist()


def test_ros2_dv_ros2_msgs(tmp_path, rng):
    ts = _store(ros1=False, pkg="dv_ros2_msgs")
    msgs, want = _msgs(ts, "dv_ros2_msgs", rng, n_msgs=2)
    path = tmp_path / "b"
    with Writer2(path, version=9) as w:
        c = w.add_connection("/events", "dv_ros2_msgs/msg/EventArray", typestore=ts)
        for t_ns, m in msgs:
            w.write(c, t_ns, ts.serialize_cdr(m, "dv_ros2_msgs/msg/EventArray"))
    with open_recording(path) as rec:
        assert rec.read_events().x.tolist() == want[0].tolist()


def test_stored_definition_wins_over_builtin(tmp_path, rng):
    # pre-2015 dvs_msgs/Event with `uint64 time`: must be decoded with the bag's definition
    ts = _store(ros1=True, event=OLD_EVENT)
    msgs, want = _msgs(ts, "dvs_msgs", rng, n_msgs=2, old=True)
    path = tmp_path / "old.bag"
    with Writer1(path) as w:
        c = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=ts)
        for t_ns, m in msgs:
            w.write(c, t_ns, ts.serialize_ros1(m, "dvs_msgs/msg/EventArray"))
    with open_recording(path) as rec:
        assert rec.streams[0].extra["decoder"].startswith("generic")
        ev = rec.read_events()
    assert ev.t.tolist() == want[2].tolist()
    assert ev.x.tolist() == want[0].tolist()


def _sqlite_bag(tmp_path, rng, name="bag", n_msgs=2, sized=True):
    """A ROS 2 sqlite3 bag of dvs_msgs/EventArray (width/height 0 unless ``sized``)."""
    ts = _store(ros1=False)
    msgs, want = _msgs(ts, "dvs_msgs", rng, n_msgs=n_msgs)
    path = tmp_path / name
    with Writer2(path, version=9) as w:
        c = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=ts)
        for t_ns, m in msgs:
            if not sized:
                m.width = m.height = 0
            w.write(c, t_ns, ts.serialize_cdr(m, "dvs_msgs/msg/EventArray"))
    return path, want


def test_empty_storage_identifier_and_bare_db3(tmp_path, rng):
    path, want = _sqlite_bag(tmp_path, rng)
    meta = path / "metadata.yaml"
    meta.write_text(
        meta.read_text().replace("storage_identifier: sqlite3", 'storage_identifier: ""')
    )
    with open_recording(path) as rec:
        assert rec.read_events().t.tolist() == want[2].tolist()
    bare = tmp_path / "bare"
    bare.mkdir()
    db = next(path.glob("*.db3"))
    shutil.copy(db, bare / "x.db3")
    with open_recording(bare / "x.db3") as rec:
        assert rec.read_events().t.tolist() == want[2].tolist()
        tmpdir = rec._tmp
        assert tmpdir is not None
        assert tmpdir.exists()
    assert not tmpdir.exists()


def test_truncated_ros1_bag_reads_complete_messages(tmp_path, rng):
    ts = _store(ros1=True)
    msgs, want = _msgs(ts, "dvs_msgs", rng, n_msgs=6)
    path = tmp_path / "full.bag"
    w = Writer1(path)
    w.chunk_threshold = 4000  # several chunks
    with w:
        c = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=ts)
        for t_ns, m in msgs:
            w.write(c, t_ns, ts.serialize_ros1(m, "dvs_msgs/msg/EventArray"))
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(ReaderWarning, match=r"truncated at offset \d+"):
        rec = open_recording(cut)
    assert isinstance(rec, Ros1ScanRecording)
    with rec:
        ev = rec.read_events()
    n = len(ev)
    assert 0 < n < len(want[0])
    assert n % 50 == 0
    assert ev.t.tolist() == want[2][:n].tolist()


def test_not_a_bag_is_one_line_error(tmp_path):
    p = tmp_path / "x.bag"
    p.write_bytes(b"#ROSBAG V2.0\n" + b"\xff" * 40)
    with pytest.raises(ReaderError) as err, pytest.warns(ReaderWarning):
        open_recording(p)
    assert "x.bag" in str(err.value)
    assert "\n" not in str(err.value)


def test_unknown_types_are_listed_as_other(tmp_path):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "s"
    with Writer2(path, version=9) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        w.write(
            c,
            1,
            ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"),
        )
    with open_recording(path) as rec:
        assert [(s.name, s.kind, s.count) for s in rec.streams] == [("/chatter", "other", 1)]
        with pytest.raises(ReaderError, match="no events stream"):
            rec.read_events("/chatter")


def test_sensor_from_data_when_messages_have_no_size(tmp_path, rng):
    path, want = _sqlite_bag(tmp_path, rng, "nosize", n_msgs=3, sized=False)
    with open_recording(path) as rec, pytest.warns(ReaderWarning, match="no width/height"):
        ev = rec.read_events()
    assert ev.sensor.width == int(want[0].max()) + 1
    assert len(ev) == len(want[0])


@pytest.mark.parametrize("offset", [13, "last"], ids=["bag-header", "last-record"])
def test_ros1_record_length_past_the_end_is_one_line_in_bounded_memory(
    tmp_path, rng, run_capped, offset
):
    # a uint32 record length of 0xFFFFFFF0: rosbags would allocate 4 GiB for it (issue 9 §4);
    # nrtool checks every record length against the file size first and scans what is intact
    ts = _store(ros1=True)
    ev_msgs, _ = _msgs(ts, "dvs_msgs", rng)
    path = tmp_path / "dvs.bag"
    with Writer1(path) as w:
        ce = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=ts)
        for t_ns, m in ev_msgs:
            w.write(ce, t_ns, ts.serialize_ros1(m, "dvs_msgs/msg/EventArray"))
    data = bytearray(path.read_bytes())
    pos = 13
    if offset == "last":  # walk to the last top-level record (the index at the end)
        last = pos
        while pos < len(data):
            last = pos
            hl = int.from_bytes(data[pos : pos + 4], "little")
            dl = int.from_bytes(data[pos + 4 + hl : pos + 8 + hl], "little")
            pos += 8 + hl + dl
        pos = last
    data[pos : pos + 4] = (0xFFFFFFF0).to_bytes(4, "little")
    path.write_bytes(bytes(data))

    assert not ros1_records_fit(path)
    for argv in (["inspect", path], ["convert", path, "-o", tmp_path / "o.h5", "-q"]):
        res = run_capped(argv=argv, timeout=120)
        assert "Traceback" not in res.stderr and "MemoryError" not in res.stderr, res.stderr
        errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
        if res.returncode:
            assert res.returncode == 1 and len(errors) == 1 and "dvs.bag" in errors[0]
        else:  # the records before the damage were read, with a warning naming the file
            assert "warning:" in res.stderr and "dvs.bag" in res.stderr
