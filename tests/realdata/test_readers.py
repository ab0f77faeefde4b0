"""Every real recording in ../shared/realdata against ground_truth.json (skipped when absent)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from nrtool.core.units import s_to_us
from nrtool.io import open_recording
from nrtool.io.convert import summarize

pytestmark = pytest.mark.realdata

EVENT_FILES = {
    # ground-truth key: path to open (a ROS2 bag opens as its directory)
    "aedat2/MovingDarkBox.aedat": "aedat2/MovingDarkBox.aedat",
    "aedat4/davis.aedat4": "aedat4/davis.aedat4",
    "aedat4/sample.aedat4": "aedat4/sample.aedat4",
    "ecd_txt/slider_depth/events_chunk.txt": "ecd_txt/slider_depth/events_chunk.txt",
    "ecd_txt/boxes_rotation/events.txt": "ecd_txt/boxes_rotation/events.txt",
    "ecd_txt/shapes_rotation/events.txt": "ecd_txt/shapes_rotation/events.txt",
    "ros1/test_events_1.bag": "ros1/test_events_1.bag",
    "ros2_sqlite3/test_events_1/test_events_1.db3": "ros2_sqlite3/test_events_1",
    "ros2_sqlite3/test_data_libcaer_rollover/libcaer_rollover_0.db3": (
        "ros2_sqlite3/test_data_libcaer_rollover"
    ),
    "ros2_sqlite3/test_data_evt3_trigger/test_data_evt3_trigger_0.db3": (
        "ros2_sqlite3/test_data_evt3_trigger"
    ),
    "ros2_sqlite3/test_data_mono_cd/test_data_mono_cd_0.db3": "ros2_sqlite3/test_data_mono_cd",
    "ros2_mcap/test_events_2/test_events_2_0.mcap": "ros2_mcap/test_events_2",
    **{f"hdf5/mvsec_seq/{k:06d}.hdf5": f"hdf5/mvsec_seq/{k:06d}.hdf5" for k in range(10)},
}

TOPIC_FILES = {
    "ros1/example.bag": "ros1/example.bag",
    "ros1/example-bz2.bag": "ros1/example-bz2.bag",
    "ros1/example-lz4.bag": "ros1/example-lz4.bag",
    "ros1/no-messages.bag": "ros1/no-messages.bag",
    "ros1/example-unsorted-chunks.bag": "ros1/example-unsorted-chunks.bag",
    "ros1/test_events_1.bag": "ros1/test_events_1.bag",
    "ros2_sqlite3/talker/talker.db3": "ros2_sqlite3/talker",
    "ros2_sqlite3/cdr_test/cdr_test_0.db3": "ros2_sqlite3/cdr_test",
    "ros2_sqlite3/test_events_1/test_events_1.db3": "ros2_sqlite3/test_events_1",
    "ros2_mcap/talker/talker.mcap": "ros2_mcap/talker",
    "ros2_mcap/cdr_test/cdr_test_0.mcap": "ros2_mcap/cdr_test",
    "ros2_mcap/test_events_2/test_events_2_0.mcap": "ros2_mcap/test_events_2",
}


def _first_last(c: dict) -> tuple[int, int]:
    if "first_ts_us" in c:
        return int(c["first_ts_us"]), int(c["last_ts_us"])
    return int(s_to_us(c["first_ts_s"])), int(s_to_us(c["last_ts_s"]))


@pytest.mark.parametrize("key", sorted(EVENT_FILES))
def test_events_match_ground_truth(realdata, key):
    gt = realdata.gt(key)["consensus"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with open_recording(realdata.path(EVENT_FILES[key])) as rec:
            ev = rec.read_events()
            info = rec.streams_of("events")[0]
    assert len(ev) == gt["n_events"]
    assert ev.n_on == gt["n_on"]
    assert ev.n_off == gt["n_off"]
    assert (ev.t_start_us, ev.t_end_us) == _first_last(gt)
    if "width" in gt:
        assert (ev.sensor.width, ev.sensor.height) == (gt["width"], gt["height"])
    assert info.sensor == ev.sensor
    assert int(ev.x.max()) < ev.sensor.width
    assert int(ev.y.max()) < ev.sensor.height


def test_moving_dark_box_polarity_is_physical(realdata):
    # MovingDarkBox is a dark box moving over a bright background: OFF events lead (they sit
    # ahead of the ON events in the direction of motion). Per 50 ms window with >= 100 ON and
    # >= 100 OFF events, the motion is the shift of the event centroid between the
    # neighbouring windows. Measured: 90 % of 323 such windows agree (10 % with the polarity
    # swapped).
    with open_recording(realdata.path("aedat2/MovingDarkBox.aedat")) as rec:
        ev = rec.read_events()
    win = 50_000
    seg = (ev.t - ev.t[0]) // win
    n_win = int(seg[-1]) + 1
    x, y, on = ev.x.astype(np.float64), ev.y.astype(np.float64), ev.p == 1

    def centroid(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = np.bincount(seg[mask], minlength=n_win).astype(np.float64)
        cx = np.bincount(seg[mask], x[mask], minlength=n_win) / np.maximum(c, 1)
        cy = np.bincount(seg[mask], y[mask], minlength=n_win) / np.maximum(c, 1)
        return c, cx, cy

    n_on, on_x, on_y = centroid(on)
    n_off, off_x, off_y = centroid(~on)
    _, all_x, all_y = centroid(np.ones(len(ev), bool))
    vx, vy = all_x[2:] - all_x[:-2], all_y[2:] - all_y[:-2]  # motion around window k
    good = (n_on >= 100) & (n_off >= 100)
    ok = good[1:-1] & good[2:] & good[:-2] & (np.hypot(vx, vy) > 1)
    lead = (off_x - on_x)[1:-1] * vx + (off_y - on_y)[1:-1] * vy
    assert int(ok.sum()) > 200
    assert float((lead[ok] > 0).mean()) > 0.8


def test_aedat2_header_only_file(realdata):
    key = "aedat2/sample_aedat_header.aedat"
    gt = realdata.gt(key)["consensus"]
    with open_recording(realdata.path(key)) as rec:
        info = rec.streams_of("events")[0]
        assert rec.metadata["chip"] == "eu.seebetter.ini.chips.davis.Davis346red"
        assert rec.metadata["start_time_ms"] == 1695355587880
        assert rec.metadata["header_lines"] == 12
        assert len(rec.read_events()) == gt["n_events"] == 0
    assert (info.sensor.width, info.sensor.height) == (gt["width"], gt["height"])
    assert not [s for s in rec.streams if s.kind in ("frames", "imu")]


def test_upstream_checksums(realdata):
    # event_camera_py's own tests: Σ(t - t0) of the libcaer_cmp bag, first sensor times
    key = "ros2_mcap/test_events_2/test_events_2_0.mcap"
    up = realdata.gt(key)["upstream_test_expectations"]
    with open_recording(realdata.path("ros2_mcap/test_events_2")) as rec:
        ev = rec.read_events()
    assert int((ev.t - ev.t[0]).sum()) == up["sum_time_relative_to_first_event_us"]
    key = "ros2_sqlite3/test_data_libcaer_rollover/libcaer_rollover_0.db3"
    with open_recording(realdata.path("ros2_sqlite3/test_data_libcaer_rollover")) as rec:
        ev = rec.read_events()
    assert int((ev.t - ev.t[0]).sum()) == 335100158552


@pytest.mark.parametrize(
    ("key", "path"),
    [
        ("ros1/test_events_1.bag", "ros1/test_events_1.bag"),
        ("ros2_sqlite3/test_events_1/test_events_1.db3", "ros2_sqlite3/test_events_1"),
        (
            "ros2_sqlite3/test_data_evt3_trigger/test_data_evt3_trigger_0.db3",
            "ros2_sqlite3/test_data_evt3_trigger",
        ),
    ],
)
def test_evt3_triggers(realdata, key, path):
    gt = realdata.gt(key)["consensus"]
    with open_recording(realdata.path(path)) as rec:
        streams = summarize(rec)
    trig = [s for s in streams if s.kind == "triggers"]
    assert [s.count for s in trig] == [gt["n_triggers"]]


@pytest.mark.parametrize("key", sorted(TOPIC_FILES))
def test_topic_counts(realdata, key):
    gt = realdata.gt(key)["consensus"]
    with open_recording(realdata.path(TOPIC_FILES[key])) as rec:
        streams = rec.streams
    assert {s.name: s.extra["messages"] for s in streams} == gt["topics"]
    if "topic_types" in gt:
        assert {s.name: s.msg_type for s in streams} == gt["topic_types"]


def test_talker_mcap_opens_as_plain_mcap(realdata):
    key = "ros2_mcap/talker/talker.mcap"
    with open_recording(realdata.path(key)) as rec:
        assert rec.format == "mcap"
        assert {s.name: s.extra["messages"] for s in rec.streams} == realdata.gt(key)["consensus"][
            "topics"
        ]


def test_aedat4_frames_imu_triggers(realdata):
    key = "aedat4/davis.aedat4"
    gt = realdata.gt(key)["consensus"]
    with open_recording(realdata.path(key)) as rec:
        fr = rec.read_frames()
        counts = {s.kind: s.count for s in rec.streams}
        imu = rec.read_imu()
        trig = rec.read_triggers()
    assert len(fr) == gt["n_frames"] == counts["frames"]
    assert fr.frames.shape[1:] == tuple(gt["frame_shape"])
    # nrtool stamps frames at the start of exposure = dv-processing's Frame.timestamp
    assert fr.t.tolist() == gt["frame_timestamp_us_dvprocessing"]
    np.testing.assert_allclose(fr.frames.mean(axis=(1, 2)), gt["frame_mean_intensity"], atol=1e-3)
    assert counts["imu"] == len(imu) == gt["n_imu"]
    assert counts["triggers"] == len(trig) == gt["n_triggers"]


def test_aedat4_matches_dv_processing(realdata):
    import dv_processing as dv  # a required dependency: a failed import fails the test

    path = realdata.path("aedat4/sample.aedat4")
    r = dv.io.MonoCameraRecording(str(path))
    parts = []
    while (b := r.getNextEventBatch()) is not None:
        parts.append(b.numpy())
    ref = np.concatenate(parts)
    with open_recording(path) as rec:
        ev = rec.read_events()
        assert (
            rec.streams_of("imu")[0].count
            == realdata.gt("aedat4/sample.aedat4")["consensus"]["n_imu"]
        )
    assert np.array_equal(ev.t, ref["timestamp"])
    assert np.array_equal(ev.x, ref["x"])
    assert np.array_equal(ev.y, ref["y"])
    assert np.array_equal(ev.p, ref["polarity"])


def test_aedat4_window_uses_the_table(realdata):
    path = realdata.path("aedat4/davis.aedat4")
    with open_recording(path) as rec:
        full = rec.read_events()
        a, b = int(full.t[1000]), int(full.t[50_000])
        win = rec.read_events(start_us=a, stop_us=b)
    assert win.equals(full.window(a, b))


def test_ecd_frames(realdata):
    key = "ecd_txt/slider_depth/events_chunk.txt"
    gt = realdata.gt(key)["consensus"]
    with open_recording(realdata.path("ecd_txt/slider_depth")) as rec:
        fr = rec.read_frames()
        meta = rec.metadata
    assert len(fr) == gt["n_frames"]
    assert fr.frames.shape[1:] == tuple(gt["frame_shape"])
    assert (int(fr.t[0]), int(fr.t[-1])) == tuple(int(v) for v in s_to_us(gt["images_span_s"]))
    assert meta["calib"] == [float(v) for v in gt["calib"]]


def test_mvsec_sequence(realdata):
    first = realdata.gt("hdf5/mvsec_seq/000000.hdf5")
    gt = first["sequence_consensus"]
    with open_recording(realdata.path("hdf5/mvsec_seq")) as rec:
        ev = rec.read_events()
        fr = rec.read_frames()
    assert (len(ev), ev.n_on, ev.n_off) == (gt["n_events"], gt["n_on"], gt["n_off"])
    assert (ev.t_start_us, ev.t_end_us) == _first_last(gt)
    assert len(fr) == gt["n_unique_frames"]
    np.testing.assert_allclose(fr.frames.mean(axis=(1, 2)), gt["frame_mean_intensity"], atol=1e-3)


@pytest.mark.parametrize("key", [f"hdf5/mvsec_seq/{k:06d}.hdf5" for k in (0, 5)])
def test_mvsec_excerpt_frames(realdata, key):
    gt = realdata.gt(key)["consensus"]
    with open_recording(realdata.path(key)) as rec:
        fr = rec.read_frames()
    assert len(fr) == len(gt["frames"]) == 2
    assert fr.frames.shape[1:] == tuple(gt["frame_shape"])
    assert fr.t.tolist() == [int(s_to_us(gt["window_start_s"])), int(s_to_us(gt["window_stop_s"]))]


@pytest.mark.parametrize("key", ["video/bikes.mp4", "video/carphone_pristine.mp4"])
def test_video_through_open_recording(realdata, key):
    gt = realdata.gt(key)["consensus"]
    with open_recording(realdata.path(key)) as rec:
        info = rec.streams_of("frames")[0]
    assert info.count == gt["n_frames"]
    assert (info.sensor.width, info.sensor.height) == (gt["width"], gt["height"])
