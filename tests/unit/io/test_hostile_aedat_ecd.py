"""Hostile AEDAT 4 and ECD-text inputs (issue 9, part A): bounded memory, one clear line.

Every crafted file is built here in tmp_path. The memory bombs run ``nrtool`` in a subprocess
under the ``run_capped`` 3 GiB address-space limit: the run must end with exit 1 and one line
naming the file, or exit 0 with a warning naming the file (a partial read) — never a
``MemoryError`` or a traceback.
"""

from __future__ import annotations

import json
import re
import struct
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.errors import ReaderError
from nrtool.io import ReaderWarning, open_recording
from nrtool.io.aedat import (
    A4_MAX_PACKET_BYTES,
    Aedat2Recording,
    Aedat4Recording,
    Aedat4Writer,
    write_aedat2,
)
from nrtool.io.aedat.compression import decompress
from nrtool.io.aedat.flatbuffers import CorruptError
from nrtool.io.ecd import EcdRecording

D346 = SensorGeometry(346, 260)
T0 = 1_600_000_000_000_000
GiB = 1 << 30


def _events(rng, sensor, n, t0=T0, span=1_000_000):
    t = np.sort(rng.integers(t0, t0 + span, n))
    return EventArray.from_arrays(
        rng.integers(0, sensor.width, n),
        rng.integers(0, sensor.height, n),
        t,
        rng.integers(0, 2, n),
        sensor,
    )


def _write_a4(path: Path, ev: EventArray, compression: str = "lz4") -> tuple[int, int]:
    """Write ``ev`` as AEDAT 4; return (first packet offset, FileDataTable offset)."""
    with Aedat4Writer(path, D346, compression=compression) as w:  # type: ignore[arg-type]
        w.write_events(ev)
    with Aedat4Recording(path) as rec:
        return rec.file.data_start, rec.data_table_position


def _seed(tmp_path: Path, rng, compression: str, n: int = 200) -> tuple[bytes, bytes, EventArray]:
    """(IOHeader part with no data table, the valid event packets, their events)."""
    ev = _events(rng, D346, n)
    seed = tmp_path / f"seed-{compression}.aedat4"
    start, table = _write_a4(seed, ev, compression)
    data = seed.read_bytes()
    head = bytearray(data[:start])
    head[46:54] = struct.pack("<q", -1)  # dataTablePosition (Aedat4Writer patches it at 46)
    return bytes(head), data[start:table], ev


def _with_packet(tmp_path: Path, rng, compression: str, body: bytes, name: str) -> Path:
    head, packets, _ = _seed(tmp_path, rng, compression)
    out = tmp_path / name
    out.write_bytes(head + packets + struct.pack("<ii", 0, len(body)) + body)
    return out


def _zstd_rle_bomb(n_bytes: int) -> bytes:
    """A ZSTD frame of RLE blocks (4 bytes per 128 KiB of zeros): ~3 kB per 100 MB."""
    blocks, rest = divmod(n_bytes, 1 << 17)
    assert rest == 0

    def block(last: int) -> bytes:
        return struct.pack("<I", ((1 << 17) << 3) | (1 << 1) | last)[:3] + b"\x00"

    # magic, frame header descriptor (no content size), window descriptor 2**17
    return b"\x28\xb5\x2f\xfd\x00\x38" + block(0) * (blocks - 1) + block(1)


def _lz4_bomb(n_bytes: int) -> bytes:
    import lz4.frame

    zeros = bytes(16 << 20)
    c = lz4.frame.LZ4FrameCompressor()
    parts = [c.begin()]
    parts += [c.compress(zeros) for _ in range(n_bytes // len(zeros))]
    parts.append(c.flush())
    return b"".join(parts)


def _cli_warned(cli, *args: str) -> tuple[int, str, str]:
    """Run the CLI in process; stderr plus the text of any warning it let through."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, out, err = cli(*args)
    return code, out, err + "".join(f"\nwarning: {w.message}" for w in caught)


def _assert_clean(res, path: Path) -> None:
    """exit 1 with one line naming the file, or exit 0 with a warning naming it."""
    err = res.stderr
    assert "Traceback" not in err, err[-2000:]
    assert "MemoryError" not in err, err[-2000:]
    assert res.returncode in (0, 1), (res.returncode, err[-2000:])
    assert path.name in err, err[-2000:]
    if res.returncode == 1:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len([ln for ln in lines if ln.startswith("error")]) == 1, err
    else:
        assert "warning" in err.lower(), err


# ------------------------------------------------------------------ AEDAT 4 decompression bombs
@pytest.mark.slow
@pytest.mark.parametrize("codec", ["zstd", "lz4"])
def test_aedat4_decompression_bomb_is_capped(tmp_path, rng, run_capped, codec):
    # 3 GiB of zeros: without a cap the reader inflates all of it and dies under the limit
    body = _zstd_rle_bomb(3 * GiB) if codec == "zstd" else _lz4_bomb(3 * GiB)
    assert len(body) < 20 << 20
    path = _with_packet(tmp_path, rng, codec, body, f"bomb-{codec}.aedat4")
    for argv in (["inspect", path], ["convert", path, "-o", tmp_path / "out.h5", "-q"]):
        t = time.perf_counter()
        res = run_capped(argv=argv, timeout=120)
        assert time.perf_counter() - t < 60
        _assert_clean(res, path)


@pytest.mark.slow
@pytest.mark.parametrize("codec", ["zstd", "lz4"])
def test_aedat4_bomb_packet_warns_and_keeps_the_valid_part(tmp_path, rng, codec):
    # in process: the bomb packet (1 GiB) stops at the 256 MiB cap with a warning that says why
    body = _zstd_rle_bomb(GiB) if codec == "zstd" else _lz4_bomb(GiB)
    head, packets, ev = _seed(tmp_path, rng, codec)
    path = tmp_path / "b.aedat4"
    path.write_bytes(head + packets + struct.pack("<ii", 0, len(body)) + body)
    with (
        Aedat4Recording(path) as rec,
        pytest.warns(ReaderWarning, match=r"b\.aedat4: damaged packet.*inflates to more than"),
    ):
        got = rec.read_events()
    assert got.equals(ev)


def test_aedat4_cap_is_documented_and_bounded():
    assert 64 << 20 <= A4_MAX_PACKET_BYTES <= 512 << 20


def test_aedat4_table_cap_follows_the_element_count(tmp_path, rng):
    # a packet the FileDataTable lists with 200 events may not inflate to 100 MB
    ev = _events(rng, D346, 200)
    path = tmp_path / "t.aedat4"
    _write_a4(path, ev, "zstd")
    with Aedat4Recording(path) as rec:
        pk = rec.file.packets()[0]
        cap = rec.file.cap(pk)
        assert 200 * 16 < cap < 1 << 20
        assert rec.file.decode(pk) is not None  # the real packet fits its cap
    with pytest.raises(CorruptError, match="inflates to more than"):
        decompress(_zstd_rle_bomb(100 << 20), 3, cap=cap)


def test_aedat4_data_table_bomb_falls_back_to_a_scan(tmp_path, rng):
    ev = _events(rng, D346, 300)
    path = tmp_path / "z.aedat4"
    _, table = _write_a4(path, ev, "zstd")
    bad = tmp_path / "tbomb.aedat4"
    bad.write_bytes(path.read_bytes()[:table] + _zstd_rle_bomb(1 << 30))  # 1 GiB "table"
    t = time.perf_counter()
    with Aedat4Recording(bad) as rec:
        with pytest.warns(ReaderWarning, match=r"tbomb\.aedat4: FileDataTable .*inflates"):
            info = rec.streams_of("events")[0]
        got = rec.read_events()
    assert time.perf_counter() - t < 5
    assert info.count == 300
    assert got.equals(ev)


def test_aedat4_table_with_implausible_count_is_not_trusted(tmp_path, rng):
    ev = _events(rng, D346, 300)
    path = tmp_path / "plain.aedat4"
    _, table = _write_a4(path, ev, "none")
    data = bytearray(path.read_bytes())
    k = data.index(struct.pack("<q", 300), table)  # numElements of the one table entry
    data[k : k + 8] = struct.pack("<q", 10**12)  # 10^12 events in a 5 kB packet
    bad = tmp_path / "bad.aedat4"
    bad.write_bytes(bytes(data))
    with Aedat4Recording(bad) as rec:
        with pytest.warns(ReaderWarning, match="declares 1000000000000 elements"):
            info = rec.streams_of("events")[0]
        got = rec.read_events()
    assert info.count == 300
    assert got.equals(ev)


def test_aedat4_ioheader_length_beyond_the_file(tmp_path, run_capped, cli):
    path = tmp_path / "h.aedat4"
    path.write_bytes(b"#!AER-DAT4.0\r\n" + struct.pack("<I", 0xFFFFFFF0) + b"\x00" * 64)
    with pytest.raises(ReaderError, match=r"h\.aedat4: truncated or corrupt IOHeader") as err:
        Aedat4Recording(path)
    assert "\n" not in str(err.value)
    res = run_capped(argv=["inspect", path])
    assert res.returncode == 1
    _assert_clean(res, path)
    assert "IOHeader" in res.stderr


# ------------------------------------------------------------------ AEDAT 4 without sizeX/sizeY
@pytest.mark.parametrize(
    ("old", "new"),
    [
        (b'"sizeX" type="int">346<', b'"sizeX" type="int">  0<'),  # sizeX 0
        (b'key="sizeX"', b'key="sizeQ"'),  # sizeX missing
        (b'"sizeY" type="int">260<', b'"sizeY" type="int">-26<'),  # negative
    ],
)
def test_aedat4_without_usable_size_converts(tmp_path, rng, cli, old, new):
    small = _events(rng, SensorGeometry(300, 200), 2000)
    ev = EventArray(small.x, small.y, small.t, small.p, D346)
    src = tmp_path / "src.aedat4"
    with Aedat4Writer(src, D346) as w:
        w.write_events(ev)
    data = src.read_bytes()
    assert data.count(old) == 1
    path = tmp_path / "nosize.aedat4"
    path.write_bytes(data.replace(old, new))  # same length: the FlatBuffer stays valid
    inferred = SensorGeometry(int(ev.x.max()) + 1, int(ev.y.max()) + 1)

    assert inferred != D346
    code, out, err = _cli_warned(cli, "inspect", str(path), "--json")
    assert code == 0, err
    assert re.search(rf"nosize\.aedat4: .*no usable sizeX/sizeY.*{inferred}", err), err
    st = next(s for s in json.loads(out)["streams"] if s["kind"] == "events")
    dst = tmp_path / "out.h5"
    code, _, err = _cli_warned(cli, "convert", str(path), "-o", str(dst), "-q")
    assert code == 0, err
    assert "no usable sizeX/sizeY" in err
    with open_recording(dst) as rec:
        back = rec.read_events()
    assert back.sensor == inferred
    assert (st["width"], st["height"]) == (inferred.width, inferred.height)
    assert np.array_equal(back.t, ev.t)
    assert np.array_equal(back.x, ev.x)
    with Aedat4Recording(path) as rec, pytest.warns(ReaderWarning, match="declares no usable"):
        assert rec.streams_of("events")[0].sensor == inferred


# ------------------------------------------------------------------ non-monotonic timestamps
def test_aedat2_backward_steps_warn_with_the_count(tmp_path, rng):
    ev = _events(rng, SensorGeometry(240, 180), 1000, t0=10_000)
    path = write_aedat2(tmp_path / "a.aedat", ev)
    data = bytearray(path.read_bytes())
    with Aedat2Recording(path) as rec:
        start = rec.header.data_start
    # swap the timestamps of 3 pairs of records: 3 backward steps, each below a reset's size
    for i in (100, 400, 700):
        a, b = start + 8 * i + 4, start + 8 * (i + 1) + 4
        data[a : a + 4], data[b : b + 4] = data[b : b + 4], data[a : a + 4]
    swapped = [i for i in (100, 400, 700) if ev.t[i] != ev.t[i + 1]]
    bad = tmp_path / "b.aedat"
    bad.write_bytes(bytes(data))
    with (
        Aedat2Recording(bad) as rec,
        pytest.warns(ReaderWarning, match=rf"b\.aedat: {len(swapped)} events .*re-sorted"),
    ):
        got = rec.read_events()
    assert np.all(np.diff(got.t) >= 0)
    assert len(got) == len(ev)


def test_aedat4_backward_steps_warn_with_the_count(tmp_path, rng):
    ev = _events(rng, D346, 1000)
    arr = ev.t.copy()
    t = np.concatenate([arr[500:], arr[:500]])  # one packet after another, second goes back
    a = EventArray.from_arrays(ev.x[:500], ev.y[:500], t[:500], ev.p[:500], D346)
    b = EventArray.from_arrays(ev.x[500:], ev.y[500:], t[500:], ev.p[500:], D346)
    p1, p2 = tmp_path / "p1.aedat4", tmp_path / "p2.aedat4"
    s1, e1 = _write_a4(p1, a, "none")
    s2, e2 = _write_a4(p2, b, "none")
    head, pk1, _ = _seed(tmp_path, rng, "none")
    body = p1.read_bytes()[s1:e1] + p2.read_bytes()[s2:e2]
    path = tmp_path / "back.aedat4"
    path.write_bytes(head + body)
    with (
        Aedat4Recording(path) as rec,
        pytest.warns(ReaderWarning, match=r"back\.aedat4: 500 events .*re-sorted"),
    ):
        got = EventArray.concat(list(rec.events(chunk_size=10_000)))
    assert np.all(np.diff(got.t) >= 0)
    del pk1


def _ecd(tmp_path: Path, lines: list[str], name: str = "events.txt") -> Path:
    d = tmp_path / "seq"
    d.mkdir(exist_ok=True)
    (d / name).write_text("\n".join(lines) + "\n")
    return d / name


def test_ecd_backward_steps_warn_with_the_count(tmp_path):
    path = _ecd(tmp_path, ["0.000010 1 2 1", "0.000030 3 4 0", "0.000020 5 6 1", "0.000040 7 8 0"])
    with (
        EcdRecording(path) as rec,
        pytest.warns(ReaderWarning, match=r"events\.txt: 1 events .*re-sorted"),
    ):
        ev = rec.read_events()
    assert ev.t.tolist() == [10, 20, 30, 40]
    assert ev.x.tolist() == [1, 5, 3, 7]


def test_ecd_images_out_of_order_warn(tmp_path):
    import cv2

    d = tmp_path / "seq"
    (d / "images").mkdir(parents=True)
    for k in range(3):
        cv2.imwrite(str(d / "images" / f"f{k}.png"), np.full((180, 240), 10 * k, np.uint8))
    (d / "images.txt").write_text("0.2 images/f2.png\n0.0 images/f0.png\n0.1 images/f1.png\n")
    with (
        EcdRecording(d) as rec,
        pytest.warns(ReaderWarning, match=r"images\.txt: frame timestamps are not monotonic"),
    ):
        fr = rec.read_frames()
    assert fr.t.tolist() == [0, 100_000, 200_000]
    assert [int(f[0, 0]) for f in fr.frames] == [0, 10, 20]


def test_clean_files_do_not_warn_about_order(tmp_path, rng):
    ev = _events(rng, D346, 3000)
    with Aedat4Writer(tmp_path / "a.aedat4", D346) as w:
        w.write_events(ev)
    path = _ecd(tmp_path, [f"{i * 1e-5:.6f} 1 2 {i % 2}" for i in range(1, 100)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with open_recording(tmp_path / "a.aedat4") as rec:
            list(rec.events(chunk_size=500))
        with open_recording(path) as rec:
            list(rec.events(chunk_size=7))


# ------------------------------------------------------------------ ECD absurd timestamps
@pytest.mark.parametrize("bad", ["1e300", "inf", "-1e13", "9.3e12"])
def test_ecd_unrepresentable_timestamp_is_one_line(tmp_path, bad, cli):
    lines = [f"{i * 1e-3:.6f} 1 2 1" for i in range(1, 20)]
    lines[12] = f"{bad} 1 2 1"
    path = _ecd(tmp_path, lines)
    with pytest.raises(ReaderError, match=r"events\.txt: line 13: timestamp") as err:
        EcdRecording(path).read_events()
    assert "\n" not in str(err.value)
    code, _, err_s = cli("convert", str(path), "-o", str(tmp_path / "o.aedat4"), "-q")
    assert code == 1
    assert "line 13" in err_s
    assert "Traceback" not in err_s


@pytest.mark.slow
@pytest.mark.parametrize("bad", ["1e300 1 2 1", "0.5 70000 2 1", "0.5 1 -3 1"])
def test_ecd_bad_values_under_the_memory_cap(tmp_path, run_capped, bad):
    lines = [f"{i * 1e-3:.6f} 1 2 1" for i in range(1, 3000)]
    lines.append(bad)
    path = _ecd(tmp_path, lines)
    for argv in (["inspect", path], ["convert", path, "-o", tmp_path / "o.h5", "-q"]):
        t = time.perf_counter()
        res = run_capped(argv=argv, timeout=60)
        assert time.perf_counter() - t < 10, res.stderr
        assert res.returncode == 1, res.stderr
        _assert_clean(res, path)
        assert "line 3000" in res.stderr


@pytest.mark.slow
@pytest.mark.parametrize("gap_s", [5e4, 1e6])
def test_ecd_sparse_timestamps_read_in_bounded_time(tmp_path, run_capped, gap_s):
    # 3000 events in 3 s, then one 5e4 s (or 1e6 s) later: the reader has no dense per-ms index
    lines = [f"{i * 1e-3:.6f} 1 2 1" for i in range(1, 3001)]
    lines.append(f"{gap_s:.6f} 3 4 0")
    path = _ecd(tmp_path, lines)
    outs = [tmp_path / "o.aedat4", tmp_path / "o.h5"]
    argvs = [["inspect", path]] + [["convert", path, "-o", out, "-q"] for out in outs]
    for argv in argvs:
        t = time.perf_counter()
        res = run_capped(argv=argv, timeout=60)
        assert time.perf_counter() - t < 10, res.stderr
        assert res.returncode == 0, res.stderr
        assert "Traceback" not in res.stderr
    # the HDF5 output leaves out a per-ms index that would dwarf its 3001 events
    assert outs[1].stat().st_size < 1_000_000
    for out in outs:
        with open_recording(out) as rec:
            ev = rec.read_events()
            assert len(ev) == 3001
            assert int(ev.t[-1]) == round(gap_s * 1e6)
            # time windows still work without the index (binary search on t)
            assert len(rec.read_events(start_us=2_000_000, stop_us=int(gap_s * 1e6))) == 1001


def test_ecd_polarity_values_other_than_0_or_1(tmp_path):
    # 7 is no polarity: read as ON with a counted warning; -1 (a ±1 convention) is OFF
    odd = _ecd(tmp_path, ["0.001 1 2 1", "0.002 3 4 7", "0.003 5 6 0", "0.004 5 6 -1"])
    with (
        pytest.warns(ReaderWarning, match=r"1 events with a polarity above 1"),
        open_recording(odd) as rec,
    ):
        ev = rec.read_events()
    assert ev.p.tolist() == [1, 1, 0, 0]
