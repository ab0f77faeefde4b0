"""AEDAT 1/2/3.1/4 readers and the AEDAT 4 writer on files written in tmp_path.

AEDAT 2 files come from nrtool's writer (formats.md §2), AEDAT 3.1 files from the small
test-only writer below (built from formats.md §3, independent of the reader), AEDAT 4 files from
dv-processing's writer and from nrtool's writer (read back by dv-processing).
"""

from __future__ import annotations

import datetime
import struct
import warnings

import numpy as np
import pytest

from nrtool.core.events import EventArray
from nrtool.core.frames import FrameStream
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError, WriterError
from nrtool.io import ReaderWarning, open_recording
from nrtool.io.aedat import (
    Aedat2Recording,
    Aedat3Recording,
    Aedat4DvRecording,
    Aedat4Recording,
    Aedat4Writer,
    write_aedat2,
)

D240 = SensorGeometry(240, 180)
D346 = SensorGeometry(346, 260)


def _events(rng, sensor, n, t0=10_000, span=2_000_000):
    t = np.sort(rng.integers(t0, t0 + span, n))
    return EventArray.from_arrays(
        rng.integers(0, sensor.width, n),
        rng.integers(0, sensor.height, n),
        t,
        rng.integers(0, 2, n),
        sensor,
    )


# ------------------------------------------------------------------ AEDAT 2
@pytest.mark.parametrize(
    ("chip", "sensor"),
    [
        ("eu.seebetter.ini.chips.davis.DAVIS240C", D240),
        ("eu.seebetter.ini.chips.davis.Davis346red", D346),
        ("ch.unizh.ini.jaer.chip.retina.DVS128", SensorGeometry(128, 128)),
    ],
)
def test_aedat2_round_trip(tmp_path, rng, chip, sensor):
    ev = _events(rng, sensor, 5000)
    path = write_aedat2(tmp_path / "a.aedat", ev, chip=chip)
    with open_recording(path) as rec:
        assert rec.format == "aedat2"
        got = rec.read_events()
        info = rec.streams_of("events")[0]
    assert got.equals(ev)
    assert (info.count, info.n_on, info.t_start_us) == (len(ev), ev.n_on, int(ev.t[0]))


def test_aedat2_davis_flip_matches_formats_md(tmp_path):
    # one event at raw (x, y) = (10, 20) must land at (W-1-10, H-1-20) top-left
    header = b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis.Davis346B\r\n"
    addr = (20 << 22) | (10 << 12) | (1 << 11)
    path = tmp_path / "one.aedat"
    path.write_bytes(header + struct.pack(">II", addr, 1234))
    with open_recording(path) as rec:
        ev = rec.read_events()
    assert (int(ev.x[0]), int(ev.y[0]), int(ev.p[0]), int(ev.t[0])) == (335, 239, 1, 1234)


def test_aedat2_lf_header_and_0x23_first_byte(tmp_path, rng):
    ev = _events(rng, D240, 200)
    # the first event's address starts with byte 0x23 ('#'): y_raw = 0x23 << 1 >> ...
    xr, yr = 5, 0x8C  # (yr << 22) has top byte 0x23
    addr0 = (yr << 22) | (xr << 12)
    assert addr0.to_bytes(4, "big")[0] == 0x23
    x0, y0 = 239 - xr, 179 - yr
    ev = EventArray.concat(
        [
            EventArray.from_arrays([x0], [y0], [int(ev.t[0]) - 1], [0], D240),
            ev,
        ]
    )
    path = write_aedat2(tmp_path / "lf.aedat", ev, line_ending=b"\n")
    assert path.read_bytes().split(b"AEChip\n")[-1][:1] == b"#"
    with open_recording(path) as rec:
        got = rec.read_events()
    assert got.equals(ev)


def test_aedat2_aps_frames_and_imu(tmp_path, rng):
    ev = _events(rng, D240, 3000)
    reset = rng.integers(600, 1000, D240.shape).astype(np.uint16)
    signal = (reset - rng.integers(0, 500, D240.shape)).astype(np.uint16)
    imu = [(50_000 + 1000 * i, rng.integers(-3000, 3000, 7).astype(np.int16)) for i in range(12)]
    path = write_aedat2(
        tmp_path / "aps.aedat",
        ev,
        aps_frames=[(100_000, reset, signal), (600_000, reset, signal)],
        imu=imu,
    )
    with open_recording(path) as rec:
        kinds = {s.kind: s.count for s in rec.streams}
        fr = rec.read_frames()
        t, vals = rec.read_imu()
        assert rec.read_events().equals(ev)
    assert kinds == {"events": len(ev), "frames": 2, "imu": 12}
    assert fr.t.tolist() == [100_000, 600_000]
    want = ((reset.astype(int) - signal) >> 2).astype(np.uint8)
    assert np.array_equal(fr.frames[0], want)
    assert np.array_equal(vals, np.stack([v for _, v in imu]))
    assert t.tolist() == [t0 for t0, _ in imu]


def test_aedat2_truncated_imu_sample_dropped(tmp_path, rng):
    ev = _events(rng, D240, 100, t0=1_000_000)
    imu = [(10 + i, rng.integers(-100, 100, 7).astype(np.int16)) for i in range(5)]
    path = write_aedat2(tmp_path / "imu.aedat", ev, imu=imu)
    data = path.read_bytes()
    # drop the last 3 words of the last IMU sample (all IMU words precede the events in time)
    body_start = data.index(b"# End of Preferences for this AEChip\r\n") + 38
    words = np.frombuffer(data[body_start:], ">u4").reshape(-1, 2)
    keep = np.ones(len(words), bool)
    keep[5 * 7 - 3 : 5 * 7] = False
    cut = tmp_path / "cut.aedat"
    cut.write_bytes(data[:body_start] + words[keep].tobytes())
    with open_recording(cut) as rec:
        assert rec.streams_of("imu")[0].count == 4
        with pytest.warns(ReaderWarning, match="trailing IMU words"):
            t, _vals = rec.read_imu()
    assert len(t) == 4


def test_aedat2_truncated_record_warns_with_offset(tmp_path, rng):
    ev = _events(rng, D240, 100)
    path = write_aedat2(tmp_path / "t.aedat", ev)
    cut = tmp_path / "cut.aedat"
    cut.write_bytes(path.read_bytes()[:-5])
    with (
        open_recording(cut) as rec,
        pytest.warns(ReaderWarning, match=r"truncated: 3 trailing bytes at offset \d+"),
    ):
        got = rec.read_events()
    assert got.equals(ev[:99])


def test_aedat2_timestamp_wrap_and_reset(tmp_path):
    header = b"#!AER-DAT2.0\r\n# AEChip: eu.seebetter.ini.chips.davis.DAVIS240C\r\n"
    raw_t = [2**32 - 20, 2**32 - 10, 5, 15, 3_000_000, 3_000_010, 7, 17]
    recs = b"".join(struct.pack(">II", (1 << 22) | (1 << 12), t) for t in raw_t)
    path = tmp_path / "wrap.aedat"
    path.write_bytes(header + recs)
    with open_recording(path) as rec, pytest.warns(ReaderWarning, match="timestamp reset at byte"):
        t = rec.read_events().t
    assert t[:6].tolist() == [
        2**32 - 20,
        2**32 - 10,
        2**32 + 5,
        2**32 + 15,
        2**32 + 3_000_000,
        2**32 + 3_000_010,
    ]
    # after the reset the segment continues from the last timestamp
    assert t[6:].tolist() == [2**32 + 3_000_010, 2**32 + 3_000_020]


def test_aedat2_window(tmp_path, rng):
    ev = _events(rng, D240, 4000)
    path = write_aedat2(tmp_path / "w.aedat", ev)
    a, b = int(ev.t[1000]), int(ev.t[3000])
    with open_recording(path) as rec:
        chunks = list(rec.events(start_us=a, stop_us=b, chunk_size=300))
    assert all(len(c) <= 300 for c in chunks)
    assert EventArray.concat(chunks).equals(ev.window(a, b))


def test_aedat1_dvs128(tmp_path, rng):
    ev = _events(rng, SensorGeometry(128, 128), 500)
    # DVS128 raw polarity bit: 0 = ON, 1 = OFF (jAER inverts it, formats.md §2)
    raw_p = 1 - ev.p.astype(np.int64)
    addr = ((127 - ev.y.astype(np.int64)) << 8) | ((127 - ev.x.astype(np.int64)) << 1) | raw_p
    rec = np.empty(len(ev), [("a", ">u2"), ("t", ">u4")])
    rec["a"], rec["t"] = addr, ev.t
    path = tmp_path / "old.dat"
    path.write_bytes(b"# This is a raw AE data file - do not edit\r\n" + rec.tobytes())
    with open_recording(path) as r:
        assert r.metadata["version"] == "1.0"
        assert r.read_events().equals(ev)


def _dvs128_dark_box_file(path, *, box_w=12, rows=(40, 70), x_from=10, x_to=100, dt_us=1000):
    """A DVS128 AEDAT 2 file of a dark box moving right over a bright background.

    Built the way the sensor emits it, independent of nrtool's writer: the scene is rendered
    frame by frame, each pixel whose log intensity drops fires an OFF event (raw bit 1) and
    each one whose log intensity rises fires an ON event (raw bit 0) — jAER's DVS128 raw
    polarity (formats.md §2). Addresses are ``y_raw << 8 | x_raw << 1 | bit`` with the
    lower-left origin and jAER's mirrored x (x_raw = 127 - x, y_raw = 127 - y). The header is
    MovingDarkBox's 5 lines (no AEChip line).

    Returns:
        (box left edge per step, int64 (k,); time per step µs, int64 (k,)).
    """
    bright, dark = 200.0, 20.0
    xs = np.arange(x_from, x_to + 1)
    ts = 1_000_000 + dt_us * np.arange(len(xs), dtype=np.int64)

    def scene(x0: int) -> np.ndarray:
        img = np.full((128, 128), bright)
        img[rows[0] : rows[1], x0 : x0 + box_w] = dark
        return np.log(img)

    addr, t = [], []
    prev = scene(int(xs[0]))
    for x0, tk in zip(xs[1:], ts[1:], strict=True):
        cur = scene(int(x0))
        d = cur - prev
        yy, xx = np.nonzero(np.abs(d) > 0.15)
        raw_bit = (d[yy, xx] < 0).astype(np.int64)  # darker -> OFF -> raw 1
        addr.append(((127 - yy) << 8) | ((127 - xx) << 1) | raw_bit)
        t.append(np.full(len(yy), tk, np.int64))
        prev = cur
    rec = np.empty(sum(map(len, addr)), [("a", ">u4"), ("t", ">u4")])
    rec["a"], rec["t"] = np.concatenate(addr), np.concatenate(t)
    header = (
        b"#!AER-DAT2.0\r\n"
        b"# This is a raw AE data file - do not edit\r\n"
        b"# Data format is int32 address, int32 timestamp (8 bytes total), repeated for each "
        b"event\r\n"
        b"# Timestamps tick is 1 us\r\n"
        b"# created Fri Aug 03 16:29:47 CEST 2012\r\n"
    )
    path.write_bytes(header + rec.tobytes())
    return xs, ts


def test_dvs128_polarity_is_physical(tmp_path):
    # A dark object moving over a bright background: OFF at its leading edge, ON at its
    # trailing edge (jAER's DVS128 raw bit 0 = ON, 1 = OFF).
    path = tmp_path / "DarkBox.aedat"
    box_w = 12
    xs, ts = _dvs128_dark_box_file(path, box_w=box_w)
    with open_recording(path) as rec:
        assert rec.layout == "dvs128"
        ev = rec.read_events()
        info = rec.streams_of("events")[0]
    assert ev.sensor == SensorGeometry(128, 128)
    step = np.searchsorted(ts, ev.t)  # the box moved from xs[step-1] to xs[step]
    assert np.array_equal(ts[step], ev.t)
    off, on = ev.p == 0, ev.p == 1
    # the box moves right (+x in top-left image coordinates): its leading edge is its right side
    lead = xs[step] + box_w - 1  # the column that just turned dark
    trail = xs[step] - 1  # the column that just turned bright again
    assert np.array_equal(ev.x[off], lead[off])
    assert np.array_equal(ev.x[on], trail[on])
    assert int(off.sum()) == int(on.sum()) == 30 * (len(xs) - 1)
    assert (info.n_on, info.n_off) == (int(on.sum()), int(off.sum()))
    assert float(ev.x[off].mean()) > float(ev.x[on].mean())


def test_aedat2_not_a_file_of_this_version(tmp_path):
    p = tmp_path / "x.aedat"
    p.write_bytes(b"#!AER-DAT2.0\r\n")
    with Aedat2Recording(p) as rec:
        assert rec.streams_of("events")[0].count == 0


# ------------------------------------------------------------------ AEDAT 3.1 (test-only writer)
def _a3_packet(
    typ: int,
    events: bytes,
    size: int,
    tsoff: int,
    overflow: int,
    n: int,
    valid: int,
    source: int = 1,
) -> bytes:
    return struct.pack("<hhiiiiii", typ, source, size, tsoff, overflow, n, n, valid) + events


def _a3_polarity(x, y, p, ts, valid=None):
    valid = np.ones(len(x), bool) if valid is None else valid
    data = (x.astype(np.uint32) << 17) | (y.astype(np.uint32) << 2) | (p.astype(np.uint32) << 1)
    data |= valid.astype(np.uint32)
    arr = np.empty(len(x), [("d", "<u4"), ("t", "<i4")])
    arr["d"], arr["t"] = data, ts
    return arr.tobytes()


def _write_aedat3(path, packets, source="DAVIS346B"):
    header = (
        b"#!AER-DAT3.1\r\n#Format: RAW\r\n#Source 1: " + source.encode() + b"\r\n"
        b"#Start-Time: 2024-01-01 00:00:00 (TZ+0000)\r\n#!END-HEADER\r\n"
    )
    path.write_bytes(header + b"".join(packets))
    return path


def test_aedat3_every_packet_type(tmp_path, rng):
    n = 1000
    x = rng.integers(0, 346, n)
    y = rng.integers(0, 260, n)
    p = rng.integers(0, 2, n)
    ts = np.sort(rng.integers(0, 2**31 - 1, n)).astype(np.int32)
    valid = np.ones(n, bool)
    valid[::10] = False  # invalid events are skipped
    pol1 = _a3_packet(1, _a3_polarity(x, y, p, ts, valid), 8, 4, 0, n, int(valid.sum()))
    # second packet: next overflow epoch, small timestamps
    x2, y2, p2 = x[:10], y[:10], p[:10]
    ts2 = np.arange(10, dtype=np.int32)
    pol2 = _a3_packet(1, _a3_polarity(x2, y2, p2, ts2), 8, 4, 1, 10, 10)
    # one gray frame 4x3 at start of exposure 500
    px = np.arange(12, dtype=np.uint16) * 256 + 255
    frame = struct.pack("<I8i", 1 | (1 << 1), 100, 900, 500, 800, 4, 3, 0, 0)
    frame += px.tobytes()
    fpk = _a3_packet(2, frame, 36 + 24, 12, 0, 1, 1)
    imu = b"".join(struct.pack("<Ii7f", 1, 50 + k, *([0.0] * 7)) for k in range(3))
    ipk = _a3_packet(3, imu, 36, 4, 0, 3, 3)
    special = struct.pack("<Ii", 1 | (2 << 1), 77) + struct.pack("<Ii", 1 | (14 << 1), 78)
    spk = _a3_packet(0, special, 8, 4, 0, 2, 2)
    path = _write_aedat3(tmp_path / "a3.aedat", [pol1, fpk, ipk, spk, pol2])
    with open_recording(path) as rec:
        assert rec.format == "aedat3"
        counts = {s.kind: s.count for s in rec.streams}
        ev = rec.read_events()
        fr = rec.read_frames()
    assert counts == {"events": int(valid.sum()) + 10, "frames": 1, "imu": 3, "triggers": 1}
    assert ev.sensor == D346
    want_t = np.concatenate([ts[valid].astype(np.int64), (1 << 31) + ts2.astype(np.int64)])
    assert np.array_equal(ev.t, want_t)
    assert np.array_equal(ev.x, np.concatenate([x[valid], x2]))
    assert np.array_equal(ev.y, np.concatenate([y[valid], y2]))
    assert np.array_equal(ev.p, np.concatenate([p[valid], p2]))
    assert fr.t.tolist() == [500]
    assert np.array_equal(fr.frames[0], np.arange(12, dtype=np.uint8).reshape(3, 4))


def test_aedat3_truncated_packet(tmp_path, rng):
    n = 50
    pk = _a3_packet(
        1,
        _a3_polarity(np.arange(n), np.arange(n), np.ones(n, int), np.arange(n, dtype=np.int32)),
        8,
        4,
        0,
        n,
        n,
    )
    path = _write_aedat3(tmp_path / "t.aedat", [pk, pk[:-16]])
    with pytest.warns(ReaderWarning, match=r"truncated: packet at offset \d+ needs 400 body bytes"):
        rec = Aedat3Recording(path)
    with rec:
        assert len(rec.read_events()) == n


def test_aedat3_corrupt_header(tmp_path):
    path = _write_aedat3(tmp_path / "c.aedat", [struct.pack("<hhiiiiii", 1, 1, -5, 4, 0, 1, 1, 1)])
    with pytest.warns(ReaderWarning, match="corrupt packet header at offset"):
        rec = Aedat3Recording(path)
    with rec:
        assert rec.streams == []


# ------------------------------------------------------------------ AEDAT 4
def _dv_write(path, n_packets=5, per=2000, compression="LZ4", frames=True):
    import dv_processing as dv  # a required dependency: a failed import fails the test

    cfg = dv.io.MonoCameraWriter.Config("refcam")
    cfg.addEventStream((346, 260))
    if frames:
        cfg.addFrameStream((346, 260))
    cfg.compression = getattr(dv.CompressionType, compression)
    w = dv.io.MonoCameraWriter(str(path), cfg)
    t0 = 1_700_000_000_000_000
    imgs = []
    for k in range(n_packets):
        store = dv.data.generate.uniformEventsWithinTimeRange(
            t0 + k * 100_000, datetime.timedelta(microseconds=100_000), (346, 260), per, k
        )
        w.writeEvents(store)
        if frames:
            img = np.full((260, 346), 10 * k, np.uint8)
            imgs.append(img)
            w.writeFrame(dv.Frame(t0 + k * 100_000 + 5, img))
    del w
    return imgs


@pytest.mark.parametrize("compression", ["NONE", "LZ4", "ZSTD"])
def test_aedat4_reads_dv_processing_files(tmp_path, compression):
    import dv_processing as dv  # a required dependency: a failed import fails the test

    path = tmp_path / "ref.aedat4"
    imgs = _dv_write(path, compression=compression)
    r = dv.io.MonoCameraRecording(str(path))
    parts = []
    while (b := r.getNextEventBatch()) is not None:
        parts.append(b.numpy())
    ref = np.concatenate(parts)
    with Aedat4Recording(path) as rec:
        ev = rec.read_events()
        fr = rec.read_frames()
        assert rec.metadata["camera"] == "refcam"
        assert {s.name: s.count for s in rec.streams}["events"] == len(ref)
    assert np.array_equal(ev.t, ref["timestamp"])
    assert np.array_equal(ev.x, ref["x"])
    assert np.array_equal(ev.y, ref["y"])
    assert np.array_equal(ev.p, ref["polarity"])
    assert np.array_equal(fr.frames, np.stack(imgs))


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_aedat4_writer_read_back_by_dv_processing(tmp_path, rng, compression):
    import dv_processing as dv  # a required dependency: a failed import fails the test

    ev = _events(rng, D346, 30_000, t0=1_600_000_000_000_000)
    fr = FrameStream(
        rng.integers(0, 255, (2, 260, 346, 3), dtype=np.uint8),
        np.array([ev.t[10], ev.t[20_000]]),
        "rgb",
    )
    path = tmp_path / "ours.aedat4"
    with Aedat4Writer(
        path,
        D346,
        frame_size=D346,
        compression=compression,
        camera_name="cam 7",
        packet_events=7000,
    ) as w:
        w.write_events(ev[:12_000])
        w.write_frames(fr)
        w.write_events(ev[12_000:])
    r = dv.io.MonoCameraRecording(str(path))
    assert r.getCameraName() == "cam 7"
    assert r.getEventResolution() == (346, 260)
    parts = []
    while (b := r.getNextEventBatch()) is not None:
        parts.append(b.numpy())
    ref = np.concatenate(parts)
    assert np.array_equal(ref["timestamp"], ev.t)
    assert np.array_equal(ref["x"], ev.x)
    assert np.array_equal(ref["polarity"], ev.p)
    frames = []
    while (f := r.getNextFrame()) is not None:
        frames.append(f)
    assert [f.timestamp for f in frames] == fr.t.tolist()
    assert np.array_equal(frames[0].image, fr.frames[0][..., ::-1])  # stored BGR
    a, b = int(ev.t[100]), int(ev.t[25_000])
    assert len(r.getEventsTimeRange(a, b)) == 24_900  # dv-processing seeks with our data table
    with Aedat4Recording(path) as rec:
        assert rec.read_events().equals(ev)
        assert rec.read_events(start_us=a, stop_us=b).equals(ev.window(a, b))
        back = rec.read_frames()
        assert back.color == "bgr"
        assert np.array_equal(back.frames, fr.to_bgr().frames)


def test_aedat4_without_data_table(tmp_path, rng):
    ev = _events(rng, D346, 20_000, t0=1_600_000_000_000_000)
    path = tmp_path / "a.aedat4"
    with Aedat4Writer(path, D346, packet_events=3000) as w:
        w.write_events(ev)
    data = path.read_bytes()
    (pos,) = struct.unpack_from("<q", data, 46)
    notab = tmp_path / "notab.aedat4"
    notab.write_bytes(data[:46] + struct.pack("<q", -1) + data[54:pos])
    with Aedat4Recording(notab) as rec:
        info = rec.streams_of("events")[0]
        assert (info.count, info.t_start_us, info.t_end_us) == (len(ev), ev.t_start_us, ev.t_end_us)
        assert rec.read_events().equals(ev)
    import dv_processing as dv  # a required dependency: a failed import fails the test

    r = dv.io.MonoCameraRecording(str(notab))
    n = 0
    while (b := r.getNextEventBatch()) is not None:
        n += len(b)
    assert n == len(ev)


def _read_all_events(path):
    with Aedat4Recording(path) as rec:
        return rec.read_events()


def test_aedat4_truncated_reads_valid_part(tmp_path, rng):
    ev = _events(rng, D346, 20_000, t0=1_600_000_000_000_000)
    path = tmp_path / "a.aedat4"
    with Aedat4Writer(path, D346, packet_events=5000, compression="none") as w:
        w.write_events(ev)
    cut = tmp_path / "cut.aedat4"
    cut.write_bytes(path.read_bytes()[: 18 + 4000 + 3 * 5000 * 16])
    with pytest.warns(ReaderWarning) as rec_w:
        got = _read_all_events(cut)
    msgs = " ".join(str(w.message) for w in rec_w)
    assert "FileDataTable expected at offset" in msgs
    assert "truncated at offset" in msgs
    assert got.equals(ev[: len(got)])
    assert len(got) % 5000 == 0
    assert len(got) > 0


def test_aedat4_corrupt_packet_stops_with_warning(tmp_path, rng):
    ev = _events(rng, D346, 20_000, t0=1_600_000_000_000_000)
    path = tmp_path / "a.aedat4"
    with Aedat4Writer(path, D346, packet_events=5000) as w:
        w.write_events(ev)
    data = bytearray(path.read_bytes())
    with Aedat4Recording(path) as rec:
        second = rec.file.packets()[1].offset
    data[second + 20 : second + 60] = b"\xff" * 40
    bad = tmp_path / "bad.aedat4"
    bad.write_bytes(bytes(data))
    with Aedat4Recording(bad) as rec, pytest.warns(ReaderWarning, match="damaged packet at offset"):
        got = rec.read_events()
    assert got.equals(ev[:5000])


def test_aedat4_errors_are_one_line(tmp_path):
    p = tmp_path / "x.aedat4"
    p.write_bytes(b"#!AER-DAT4.0\r\n\x10\x00")
    with pytest.raises(ReaderError, match=r"x\.aedat4: truncated at offset 16") as err:
        Aedat4Recording(p)
    assert "\n" not in str(err.value)
    p.write_bytes(b"#!AER-DAT4.0\r\n" + struct.pack("<I", 12) + b"\x00" * 12)
    with pytest.raises(ReaderError, match="corrupt IOHeader at offset 18"):
        Aedat4Recording(p)


def test_aedat4_dv_reader_refuses_truncated_file(tmp_path, rng):
    import dv_processing  # noqa: F401  (a required dependency: a failed import fails the test)

    ev = _events(rng, D346, 5000, t0=1_600_000_000_000_000)
    path = tmp_path / "a.aedat4"
    with Aedat4Writer(path, D346) as w:
        w.write_events(ev)
    with Aedat4DvRecording(path) as rec:
        assert rec.read_events().equals(ev)
    cut = tmp_path / "cut.aedat4"
    cut.write_bytes(path.read_bytes()[:-20])
    with pytest.raises(ReaderError, match="dv-processing cannot open it") as err:
        Aedat4DvRecording(cut)
    assert "\n" not in str(err.value)


def test_aedat4_writer_rejects_bad_input(tmp_path, rng):
    ev = _events(rng, D346, 100, t0=1_600_000_000_000_000)
    with pytest.raises(WriterError, match="compression"):
        Aedat4Writer(tmp_path / "a.aedat4", D346, compression="gzip")  # type: ignore[arg-type]
    out = tmp_path / "b.aedat4"
    w = Aedat4Writer(out, D346)
    w.open()
    w.write_events(ev[50:])
    with pytest.raises(WriterError, match="out of order"):
        w.write_events(ev[:50])
    w.abort()
    assert not out.exists()
    assert not list(tmp_path.glob(".*partial"))


def test_aedat4_deterministic_bytes(tmp_path, rng):
    ev = _events(rng, D346, 3000, t0=1_600_000_000_000_000)
    for name in ("a", "b"):
        with Aedat4Writer(tmp_path / f"{name}.aedat4", D346) as w:
            w.write_events(ev)
    assert (tmp_path / "a.aedat4").read_bytes() == (tmp_path / "b.aedat4").read_bytes()


def test_readers_emit_no_warning_on_clean_files(tmp_path, rng):
    ev = _events(rng, D346, 3000, t0=1_600_000_000_000_000)
    with Aedat4Writer(tmp_path / "a.aedat4", D346) as w:
        w.write_events(ev)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with open_recording(tmp_path / "a.aedat4") as rec:
            assert len(rec.read_events()) == 3000
