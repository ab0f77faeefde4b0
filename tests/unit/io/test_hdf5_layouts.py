"""Foreign HDF5 layouts (DSEC, v2e, event_utils, MVSEC, generic tables) written with h5py."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, open_recording


def _cols(rng, n=2000, w=640, h=480):
    t = np.sort(rng.integers(0, 5_000_000, n))
    return rng.integers(0, w, n), rng.integers(0, h, n), t, rng.integers(0, 2, n)


def test_dsec_layout_with_offset_and_ms_index(tmp_path, rng):
    x, y, t, p = _cols(rng)
    path = tmp_path / "events.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("events")
        g["x"], g["y"] = x.astype(np.uint16), y.astype(np.uint16)
        g["t"], g["p"] = t.astype(np.uint32), p.astype(np.uint8)
        f["t_offset"] = np.int64(1_000_000_000)
        f["ms_to_idx"] = np.searchsorted(t, np.arange(0, t[-1] // 1000 + 1) * 1000).astype(
            np.uint64
        )
    with open_recording(path) as rec:
        assert rec.format == "hdf5-dsec"
        ev = rec.read_events()
        assert ev.sensor.width == 640
        assert ev.sensor.height == 480
        assert ev.t.tolist() == (t + 1_000_000_000).tolist()
        assert ev.x.tolist() == x.tolist()
        a, b = int(ev.t[300]), int(ev.t[1700])
        assert rec.read_events(start_us=a, stop_us=b).equals(ev.window(a, b))


def test_dsec_blosc_compressed_as_published(tmp_path, rng):
    """DSEC's events.h5 files are Blosc-compressed; hdf5plugin makes them readable."""
    import hdf5plugin

    x, y, t, p = _cols(rng)
    path = tmp_path / "events_blosc.h5"
    blosc = dict(hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=hdf5plugin.Blosc.SHUFFLE))
    with h5py.File(path, "w") as f:
        g = f.create_group("events")
        for name, arr in (
            ("x", x.astype(np.uint16)),
            ("y", y.astype(np.uint16)),
            ("t", t.astype(np.uint32)),
            ("p", p.astype(np.uint8)),
        ):
            g.create_dataset(name, data=arr, chunks=(512,), **blosc)
        f["t_offset"] = np.int64(0)
    with open_recording(path) as rec:
        ev = rec.read_events()
        assert ev.t.tolist() == t.tolist()
        assert ev.p.tolist() == p.tolist()


def test_v2e_layout_with_frames(tmp_path, rng):
    x, y, t, p = _cols(rng, w=346, h=260)
    path = tmp_path / "v2e.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset(
            "events", data=np.stack([t, x, y, p], 1).astype(np.uint32), compression="gzip"
        )
        f["frame"] = np.zeros((2, 260, 346), np.uint8)
        f["frame_ts"] = np.array([0, 1000], np.uint32)
        f["frame_idx"] = np.array([0, 1], np.uint64)
    with open_recording(path) as rec:
        assert rec.format == "hdf5-v2e"
        ev = rec.read_events()
        fr = rec.read_frames()
    assert ev.sensor.width == 346
    assert ev.t.tolist() == t.tolist()
    assert ev.y.tolist() == y.tolist()
    assert fr.t.tolist() == [0, 1000]


def test_event_utils_layout(tmp_path, rng):
    x, y, t, p = _cols(rng, w=240, h=180)
    path = tmp_path / "eu.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("events")
        g["xs"], g["ys"] = x.astype(np.int16), y.astype(np.int16)
        g["ts"], g["ps"] = t / 1e6, p.astype(bool)
        f.attrs["sensor_resolution"] = (180, 240)
        im = f.create_group("images")
        im["image000000001"] = np.ones((180, 240), np.uint8)
        im["image000000001"].attrs["timestamp"] = 0.5
        im["image000000000"] = np.zeros((180, 240), np.uint8)
        im["image000000000"].attrs["timestamp"] = 0.25
    with open_recording(path) as rec:
        ev = rec.read_events()
        fr = rec.read_frames()
    assert (ev.sensor.width, ev.sensor.height) == (240, 180)
    assert ev.t.tolist() == t.tolist()
    assert fr.t.tolist() == [250_000, 500_000]
    assert fr.frames[1].max() == 1


def test_mvsec_full_layout(tmp_path, rng):
    x, y, t, p = _cols(rng, w=346, h=260)
    path = tmp_path / "mvsec.hdf5"
    with h5py.File(path, "w") as f:
        for side in ("left", "right"):
            g = f.create_group(f"davis/{side}")
            g["events"] = np.stack([x, y, t / 1e6, np.where(p > 0, 1.0, -1.0)], 1)
            g["image_raw"] = np.zeros((3, 260, 346), np.uint8)
            g["image_raw_ts"] = np.array([0.0, 0.05, 0.1])
    with open_recording(path) as rec:
        names = [s.name for s in rec.streams]
        ev = rec.read_events("events_right")
    assert names == ["events", "events_right", "frames", "frames_right"]
    assert ev.t.tolist() == t.tolist()
    assert ev.p.tolist() == p.tolist()


def test_generic_table_txyp_in_seconds(tmp_path, rng):
    x, y, t, p = _cols(rng, n=300, w=100, h=50)
    path = tmp_path / "tab.h5"
    with h5py.File(path, "w") as f:
        f["events"] = np.stack([t / 1e6, x, y, p], 1)
    with pytest.warns(ReaderWarning, match="no sensor size"), open_recording(path) as rec:
        ev = rec.read_events()
    assert ev.t.tolist() == t.tolist()
    assert ev.sensor.width == int(x.max()) + 1


def test_unknown_layout(tmp_path):
    path = tmp_path / "x.h5"
    with h5py.File(path, "w") as f:
        f["something"] = np.zeros(3)
    with pytest.raises(ReaderError, match="no known event layout"):
        open_recording(path)
