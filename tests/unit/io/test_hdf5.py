from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrtool.core import EventArray, FrameStream, SensorGeometry
from nrtool.errors import ReaderError, WriterError
from nrtool.io import open_recording
from nrtool.io.hdf5 import (
    FORMAT_NAME,
    Hdf5EventWriter,
    NrtoolHdf5Recording,
    is_nrtool_hdf5,
    read_events_h5,
    write_events_h5,
)


def make_events(rng: np.random.Generator, n: int, sensor: SensorGeometry, span: int) -> EventArray:
    t = np.sort(rng.integers(0, max(span, 1), n)).astype(np.int64) + 1_600_000_000_000_000
    return EventArray.from_arrays(
        rng.integers(0, sensor.width, n),
        rng.integers(0, sensor.height, n),
        t,
        rng.integers(0, 2, n),
        sensor,
    )


@settings(max_examples=25)
@given(
    st.integers(0, 3000),
    st.integers(1, 400),
    st.integers(1, 300),
    st.integers(1, 50_000),
    st.integers(0, 2**32 - 1),
)
def test_round_trip_random_sizes(n: int, w: int, h: int, span: int, seed: int) -> None:
    import tempfile

    rng = np.random.default_rng(seed)
    ev = make_events(rng, n, SensorGeometry(w, h), span)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "e.h5"
        write_events_h5(p, ev, attrs={"method": "M1", "params": {"theta": 28.0}})
        back = read_events_h5(p)
        assert back.equals(ev)
        if n:
            a = int(ev.t[0]) + span // 3
            b = int(ev.t[0]) + 2 * span // 3 + 1
            assert read_events_h5(p, a, b).equals(ev.window(a, b))
            assert read_events_h5(p, b, None).equals(ev.window(b, None))
            assert len(read_events_h5(p, None, int(ev.t[0]))) == 0


def test_layout_attributes_and_dsec_compat(tmp_path: Path, rng: np.random.Generator) -> None:
    ev = make_events(rng, 5000, SensorGeometry(346, 260), 3_000_000)
    fr = FrameStream(
        rng.integers(0, 255, (3, 260, 346, 3), dtype=np.uint8),
        np.array([0, 10, 20], np.int64) + int(ev.t[0]),
    )
    p = write_events_h5(tmp_path / "e.h5", ev, fr, attrs={"source": "x.mp4", "params": {"a": 1}})
    with h5py.File(p, "r") as h5:
        assert h5.attrs["format"] == FORMAT_NAME
        assert h5.attrs["width"] == 346 and h5.attrs["height"] == 260
        assert h5.attrs["time_unit"] == "us"
        assert str(h5.attrs["producer"]).startswith("nrtool ")
        # DSEC-style readers: events/{x,y,t,p} and t_offset; ms_to_idx[k] = first t >= k ms
        g = h5["events"]
        assert g["x"].dtype == np.uint16 and g["p"].dtype == np.uint8 and g["t"].dtype == np.int64
        assert int(g["t_offset"][()]) == 0
        idx = g["ms_to_idx"][:]
        t = g["t"][:]
        for k in (0, 1, 17, len(idx) - 1):
            assert int(idx[k]) == int(np.searchsorted(t, t[0] + 1000 * k))
        assert h5["frames/data"].shape == (3, 260, 346, 3)
    with open_recording(p) as rec:
        assert isinstance(rec, NrtoolHdf5Recording)
        kinds = [s.kind for s in rec.streams]
        assert kinds == ["events", "frames"]
        s = rec.streams[0]
        assert (s.count, s.n_on, s.n_off) == (5000, ev.n_on, ev.n_off)
        assert rec.metadata["params"] == {"a": 1}
        assert np.array_equal(rec.read_frames().frames, fr.frames)
        chunks = list(rec.events(chunk_size=1234))
        assert [len(c) for c in chunks[:-1]] == [1234] * (len(chunks) - 1)
        assert EventArray.concat(chunks).equals(ev)
    assert is_nrtool_hdf5(p)


def test_streaming_writer_is_atomic(tmp_path: Path, rng: np.random.Generator) -> None:
    sensor = SensorGeometry(64, 48)
    ev = make_events(rng, 1000, sensor, 100_000)
    out = tmp_path / "out.h5"
    write_events_h5(out, ev)
    before = out.read_bytes()

    def interrupted_write() -> None:
        with Hdf5EventWriter(out, sensor) as w:
            w.write_events(ev[:500])
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        interrupted_write()
    assert out.read_bytes() == before  # the user's file is untouched
    assert not list(tmp_path.glob(".*partial"))
    with Hdf5EventWriter(tmp_path / "chunks.h5", sensor) as w:
        w.write_events(ev[:300])
        w.write_events(ev[300:])
        with pytest.raises(WriterError, match="out of order"):
            w.write_events(ev[:10])
        with pytest.raises(WriterError, match="sensor"):
            w.write_events(EventArray.empty(SensorGeometry(10, 10)))
    assert read_events_h5(tmp_path / "chunks.h5").equals(ev)
    with pytest.raises(WriterError, match="exists"):
        Hdf5EventWriter(out, sensor, overwrite=False)


@pytest.mark.parametrize("compression", ["blosc-lz4", "gzip", "lzf", "none", None])
def test_compression_options(
    tmp_path: Path, rng: np.random.Generator, compression: str | None
) -> None:
    sensor = SensorGeometry(346, 260)
    ev = make_events(rng, 20_000, sensor, 1_000_000)
    p = tmp_path / f"{compression}.h5"
    with Hdf5EventWriter(p, sensor, compression=compression) as w:
        w.write_events(ev)
    assert read_events_h5(p).equals(ev)
    with h5py.File(p, "r") as h5:
        filters = h5["events/t"]._filters
    if compression == "blosc-lz4":
        assert "32001" in filters  # the registered Blosc filter id
    elif compression in ("gzip", "lzf"):
        assert compression in filters and "shuffle" in filters
    else:
        assert not filters
    with pytest.raises(WriterError, match="compression must be one of"):
        Hdf5EventWriter(tmp_path / "x.h5", sensor, compression="zip")


def test_reader_errors(tmp_path: Path) -> None:
    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5["foo"] = [1, 2]
    with pytest.raises(ReaderError, match="not an nrtool HDF5"):
        NrtoolHdf5Recording(tmp_path / "other.h5")
    (tmp_path / "junk.h5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)
    with pytest.raises(ReaderError, match=r"junk\.h5"):
        NrtoolHdf5Recording(tmp_path / "junk.h5")
    empty = write_events_h5(tmp_path / "empty.h5", EventArray.empty(SensorGeometry(8, 8)))
    with open_recording(empty) as rec:
        assert rec.streams[0].count == 0 and rec.streams[0].t_start_us is None
        assert len(rec.read_events()) == 0
        with pytest.raises(ReaderError, match="no frames stream"):
            rec.read_frames()
