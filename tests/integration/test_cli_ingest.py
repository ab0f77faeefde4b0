"""``nrtool inspect`` and ``nrtool convert`` through the CLI error boundary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.io import open_recording
from nrtool.io.aedat import Aedat4Writer

S = SensorGeometry(346, 260)


@pytest.fixture
def sample(tmp_path):
    rng = np.random.default_rng(5)
    n = 20_000
    t = 1_600_000_000_000_000 + np.sort(rng.integers(0, 2_000_000, n))
    ev = EventArray.from_arrays(
        rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.integers(0, 2, n), S
    )
    fr = FrameStream(
        rng.integers(0, 255, (4, 260, 346), dtype=np.uint8), t[[0, 5000, 10_000, 15_000]], "gray"
    )
    path = tmp_path / "in.aedat4"
    with Aedat4Writer(path, S, frame_size=S, camera_name="cam") as w:
        w.write_events(ev)
        w.write_frames(fr)
    return path, ev, fr


def test_inspect_json_schema(sample, cli):
    path, ev, _fr = sample
    code, out, _ = cli("inspect", str(path), "--json")
    assert code == 0
    obj = json.loads(out)
    assert obj["path"] == str(path)
    assert obj["format"] == "aedat4"
    by = {s["name"]: s for s in obj["streams"]}
    required = {
        "name",
        "kind",
        "count",
        "width",
        "height",
        "t_start_us",
        "t_end_us",
        "n_on",
        "n_off",
    }
    assert all(required <= set(s) for s in obj["streams"])
    assert by["events"] | {} == by["events"]
    assert (by["events"]["kind"], by["events"]["count"], by["events"]["n_on"]) == (
        "events",
        len(ev),
        ev.n_on,
    )
    assert (by["events"]["width"], by["events"]["height"]) == (346, 260)
    assert (by["events"]["t_start_us"], by["events"]["t_end_us"]) == (ev.t_start_us, ev.t_end_us)
    assert (by["frames"]["kind"], by["frames"]["count"], by["frames"]["n_on"]) == (
        "frames",
        4,
        None,
    )


def test_inspect_table(sample, cli):
    code, out, _ = cli("inspect", str(sample[0]))
    assert code == 0
    assert "events" in out
    assert "frames" in out
    assert "346x260" in out


@pytest.mark.parametrize("suffix", [".h5", ".aedat4", ".mcap"])
def test_convert_round_trip(tmp_path, sample, suffix, cli):
    path, ev, fr = sample
    out = tmp_path / f"out{suffix}"
    code, _, err = cli("convert", str(path), "-o", str(out), "-q")
    assert code == 0, err
    assert "wrote" in err
    assert "20,000 events" in err
    with open_recording(out) as rec:
        assert rec.read_events().equals(ev)
        back = rec.read_frames()
    assert back.t.tolist() == fr.t.tolist()
    assert np.array_equal(back.frames if back.color == "gray" else back.frames[..., 0], fr.frames)
    assert not list(tmp_path.glob(".*partial"))


def test_convert_window_relative_to_start(tmp_path, sample, cli):
    path, ev, _ = sample
    out = tmp_path / "w.h5"
    code, _, _ = cli(
        "convert",
        str(path),
        "-o",
        str(out),
        "--start",
        "0.5",
        "--stop",
        "1.0",
        "--no-frames",
        "-q",
    )
    assert code == 0
    t0 = ev.t_start_us
    with open_recording(out) as rec:
        got = rec.read_events()
        assert not rec.streams_of("frames")
    assert got.equals(ev.window(t0 + 500_000, t0 + 1_000_000))


def test_convert_errors(tmp_path, sample, cli):
    path = sample[0]
    code, _, err = cli("convert", str(path), "-o", str(tmp_path / "x.txt"))
    assert code == 1
    assert "unknown output format '.txt'" in err
    code, _, err = cli("convert", str(path), "-o", str(tmp_path / "x.h5"), "--stream", "nope")
    assert code == 1
    assert "no stream 'nope'" in err
    code, _, err = cli("convert", str(tmp_path / "missing.bag"), "-o", str(tmp_path / "y.h5"))
    assert code == 1
    assert "no such file" in err
    code, _, err = cli(
        "convert", str(path), "-o", str(tmp_path / "z.h5"), "--start", "2", "--stop", "1"
    )
    assert code == 2  # a usage error, found before the input is opened
    assert err.startswith("error: --stop 1: expected a time after --start 2 s")
    code, _, _ = cli("convert", str(path))
    assert code == 2
    assert not (tmp_path / "x.h5").exists()
    assert not list(tmp_path.glob(".*partial"))


def test_inspect_errors(tmp_path, cli):
    (tmp_path / "e.aedat4").write_bytes(b"")
    code, _, err = cli("inspect", str(tmp_path / "e.aedat4"))
    assert code == 1
    assert "empty file" in err
    assert "Traceback" not in err
    (tmp_path / "c.aedat4").write_bytes(b"#!AER-DAT4.0\r\n\xff\xff")
    code, _, err = cli("inspect", str(tmp_path / "c.aedat4"))
    assert code == 1
    assert "c.aedat4" in err
    assert "Traceback" not in err


def test_convert_is_deterministic(tmp_path, sample, cli):
    path = sample[0]
    for name in ("a", "b"):
        code, _, _ = cli("convert", str(path), "-o", str(tmp_path / f"{name}.aedat4"), "-q")
        assert code == 0
    assert (tmp_path / "a.aedat4").read_bytes() == (tmp_path / "b.aedat4").read_bytes()


# ------------------------------------------------------------------ every real file
REAL = [
    "aedat2/MovingDarkBox.aedat",
    "aedat2/sample_aedat_header.aedat",
    "aedat4/davis.aedat4",
    "aedat4/sample.aedat4",
    "ecd_txt/slider_depth",
    "ecd_txt/boxes_rotation/events.txt",
    "ecd_txt/shapes_rotation/events.txt",
    "hdf5/mvsec_seq",
    "hdf5/mvsec_seq/000003.hdf5",
    "ros1/test_events_1.bag",
    "ros1/example.bag",
    "ros1/example-bz2.bag",
    "ros1/example-lz4.bag",
    "ros1/no-messages.bag",
    "ros1/example-unsorted-chunks.bag",
    "ros2_sqlite3/test_events_1",
    "ros2_sqlite3/test_data_libcaer_rollover",
    "ros2_sqlite3/test_data_evt3_trigger",
    "ros2_sqlite3/test_data_mono_cd",
    "ros2_sqlite3/talker",
    "ros2_sqlite3/cdr_test",
    "ros2_mcap/test_events_2",
    "ros2_mcap/talker",
    "ros2_mcap/cdr_test",
    "ros2_mcap/talker/talker.mcap",
    "video/carphone_pristine.mp4",
]


@pytest.mark.realdata
@pytest.mark.parametrize("rel", REAL)
def test_inspect_and_convert_every_real_file(realdata, tmp_path, rel, cli):
    path = realdata.path(rel)
    code, out, err = cli("inspect", str(path), "--json")
    assert code == 0, err
    streams = json.loads(out)["streams"]
    has_data = any(s["kind"] in ("events", "frames") for s in streams)
    dst = tmp_path / "out.h5"
    code, _, err = cli("convert", str(path), "-o", str(dst), "-q")
    if not has_data:
        assert code == 1
        assert "nothing to convert" in err
        return
    assert code == 0, err
    ev = [s for s in streams if s["kind"] == "events"]
    with open_recording(dst) as rec:
        info = rec.streams_of("events")[0]
        if ev:
            assert info.count == ev[0]["count"]
            assert info.n_on == ev[0]["n_on"]
