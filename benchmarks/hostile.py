"""Hostile-input harness for nrtool (issue 9: every hostile input a clear line, bounded memory).

Builds small valid seed files of every format nrtool reads or writes (with nrtool's own writers
and simple generators, plus a few real recordings from ``../shared/realdata`` when present, read
in place and mutated only as copies in the temp folder), mutates each one deterministically
(seeded ``numpy.random.Generator``), and runs every case through ``python -m nrtool inspect``,
``convert`` and, for frame sources, ``emulate`` — each in its own subprocess under a 3 GiB
address-space limit and a wall timeout. Every outcome is classified:

clean:    ``ok`` (exit 0), ``warned`` (exit 0 with ``warning:`` lines), ``clean-error`` (exit 1
          or 2 with exactly one ``error:`` line naming the input, the output or an option)
unclean:  ``traceback``, ``crash`` (signal or an exit code other than 0/1/2), ``timeout``,
          ``memory`` (MemoryError, "out of memory", killed under the cap), ``multi-line`` (more
          than one error line, or stderr noise: HDF5-DIAG, "Exception ignored", Python warning
          source lines), ``unnamed-error`` (one error line that names neither the input nor an
          option), ``partial-left`` (a hidden ``.*.partial`` / ``.*.tmp*`` left in the output
          folder), ``silent-empty`` (exit 0 with 0 events written where the valid prefix of a
          truncated input had events), ``accepted`` (exit 0 on an input that must be refused:
          HDF5 external storage, virtual datasets, external links).

Usage::

    python benchmarks/hostile.py [--quick] [--json OUT] [--jobs N] [--only SUBSTR] [--keep DIR]

Exit code 1 when any outcome is unclean (so CI can gate on it). ``--keep DIR`` keeps the case
files there so that a printed reproduction can be rerun by hand.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import struct
import sys
import tempfile
import threading
import time
import zlib
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nrtool.core.frames import ColorOrder

REPO = Path(__file__).resolve().parent.parent
REALDATA = REPO.parent / "shared" / "realdata"
LOOMING = REPO / "datasets" / "synthetic" / "looming_box.mp4"
MEMORY_CAP = 3 * 1024**3
TIMEOUT_S = 60.0
BASE_SEED = 20260917

CLEAN = ("ok", "warned", "clean-error")
UNCLEAN = (
    "traceback",
    "crash",
    "timeout",
    "memory",
    "multi-line",
    "unnamed-error",
    "partial-left",
    "silent-empty",
    "accepted",
)

Bytes = bytes
Mutator = Callable[[bytes, np.random.Generator], bytes]


# ====================================================================== seeds


@dataclass
class Seed:
    """A valid input: a file, or a folder (ROS2 bag) whose ``target`` file is mutated."""

    name: str
    path: Path
    target: str = ""  # file inside a folder seed that the byte mutations apply to
    frames: bool = False  # a frame source: run `emulate` too
    real: bool = False
    header_len: int = 64  # bytes of header (for "truncate inside the header")
    events: int = -1  # events in the seed (filled in by count_events)
    quick: tuple[str, ...] = ("trunc-50%", "flip-body-0")


def _events(rng: np.random.Generator, n: int, w: int, h: int, t0: int = 1_000_000) -> Any:
    from nrtool.core.events import EventArray
    from nrtool.core.geometry import SensorGeometry

    return EventArray(
        x=rng.integers(0, w, n).astype(np.uint16),
        y=rng.integers(0, h, n).astype(np.uint16),
        t=(t0 + np.sort(rng.integers(0, 200_000, n))).astype(np.int64),
        p=rng.integers(0, 2, n).astype(np.uint8),
        sensor=SensorGeometry(w, h),
    )


def _frames(rng: np.random.Generator, n: int, w: int, h: int, color: ColorOrder = "bgr") -> Any:
    from nrtool.core.frames import FrameStream

    shape = (n, h, w, 3) if color != "gray" else (n, h, w)
    base = rng.integers(0, 255, shape, dtype=np.uint8)
    # a moving bright square so that emulation has something to see
    for k in range(n):
        base[k, 10:20, 4 * k : 4 * k + 10] = 250
    return FrameStream(
        frames=base, t=(1_000_000 + 33_000 * np.arange(n)).astype(np.int64), color=color
    )


def _ros_store(ros1: bool) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = get_types_from_msg("uint16 x\nuint16 y\ntime ts\nbool polarity\n", "dvs_msgs/msg/Event")
    types.update(
        get_types_from_msg(
            "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n",
            "dvs_msgs/msg/EventArray",
        )
    )
    ts.register(types)
    return ts


def _ros_msgs(ts: Any, rng: np.random.Generator, n_msgs: int = 6, per: int = 60) -> list[Any]:
    Event = ts.types["dvs_msgs/msg/Event"]
    Arr = ts.types["dvs_msgs/msg/EventArray"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    hkw = {"seq": 0} if "seq" in [f for f, _ in ts.fielddefs["std_msgs/msg/Header"][1]] else {}
    t = 1_600_000_000_000_000
    out = []
    for _ in range(n_msgs):
        tt = t + np.sort(rng.integers(0, 10_000, per))
        t += 10_000
        evs = [
            Event(
                x=int(a),
                y=int(b),
                ts=Time(sec=int(c) // 10**6, nanosec=int(c) % 10**6 * 1000),
                polarity=bool(d),
            )
            for a, b, c, d in zip(
                rng.integers(0, 346, per),
                rng.integers(0, 260, per),
                tt,
                rng.integers(0, 2, per),
                strict=True,
            )
        ]
        stamp = Time(sec=int(tt[0]) // 10**6, nanosec=int(tt[0]) % 10**6 * 1000)
        msg = Arr(
            header=Header(stamp=stamp, frame_id="dvs", **hkw), height=260, width=346, events=evs
        )
        out.append((int(tt[-1]) * 1000 + 500_000, msg))
    return out


def _evt2_bytes(rng: np.random.Generator, n: int = 4000, geometry: str = "640x480") -> bytes:
    w, h = (int(v) for v in geometry.split("x"))
    t = 1_000 + np.sort(rng.integers(0, 200_000, n)).astype(np.int64)
    x = rng.integers(0, w, n).astype(np.int64)
    y = rng.integers(0, h, n).astype(np.int64)
    p = rng.integers(0, 2, n).astype(np.int64)
    cd = (p << 28) | ((t & 63) << 22) | (x << 11) | y
    th = t >> 6
    change = np.flatnonzero(np.r_[True, th[1:] != th[:-1]])
    words = np.insert(cd, change, (0x8 << 28) | th[change]).astype("<u4")
    header = (
        "% Date 2026-09-17 10:00:00\n% evt 2.0\n% integrator_name Prophesee\n"
        f"% geometry {geometry}\n% plugin_name hal_plugin_gen3_fx3\n% serial_number 00000001\n"
    ).encode()
    return header + words.tobytes()


def _dat_bytes(rng: np.random.Generator, n: int = 3000) -> bytes:
    t = 1_000 + np.sort(rng.integers(0, 200_000, n)).astype(np.uint32)
    x = rng.integers(0, 640, n).astype(np.uint32)
    y = rng.integers(0, 480, n).astype(np.uint32)
    p = rng.integers(0, 2, n).astype(np.uint32)
    rec = np.empty(n, np.dtype([("t", "<u4"), ("a", "<u4")]))
    rec["t"], rec["a"] = t, x | (y << 14) | (p << 28)
    header = b"% Data file containing CD events.\n% Version 2\n% Width 640\n% Height 480\n"
    return header + bytes([0x0C, 8]) + rec.tobytes()


def _ecd_bytes(rng: np.random.Generator, n: int = 3000) -> bytes:
    t = np.sort(rng.integers(0, 200_000, n)) / 1e6 + 0.5
    x = rng.integers(0, 240, n)
    y = rng.integers(0, 180, n)
    p = rng.integers(0, 2, n)
    return "".join(f"{a:.9f} {b} {c} {d}\n" for a, b, c, d in zip(t, x, y, p, strict=True)).encode()


def build_seeds(root: Path, with_real: bool) -> list[Seed]:
    """Write the seed files under ``root/seeds`` (deterministic contents)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    from nrtool.core.geometry import SensorGeometry
    from nrtool.io.aedat import Aedat4Writer, write_aedat2
    from nrtool.io.hdf5 import Hdf5EventWriter
    from nrtool.io.ros.mcap_writer import McapEventWriter

    d = root / "seeds"
    d.mkdir(parents=True)
    rng = np.random.default_rng(BASE_SEED)
    seeds: list[Seed] = []

    ev = _events(rng, 5000, 346, 260)
    fr = _frames(rng, 8, 64, 48)
    p = d / "rec.h5"
    with Hdf5EventWriter(p, ev.sensor, {"source": "hostile-seed"}) as w:
        w.write_events(ev)
        w.write_frames(fr)
    seeds.append(
        Seed(
            "hdf5",
            p,
            frames=True,
            header_len=512,
            quick=(
                "trunc-50%",
                "flip-body-0",
                "h5-width-1e9",
                "h5-rows-1e12",
                "h5-t-float",
                "h5-external",
            ),
        )
    )

    p = d / "rec.aedat4"
    gray = _frames(rng, 3, 346, 260, color="gray")
    with Aedat4Writer(p, ev.sensor, frame_size=SensorGeometry(346, 260), packet_events=1500) as w:
        w.write_events(ev)
        w.write_frames(gray)
    seeds.append(
        Seed(
            "aedat4", p, header_len=200, quick=("trunc-50%", "flip-body-0", "a4-ioheader-len-huge")
        )
    )
    p = d / "zstd.aedat4"
    with Aedat4Writer(p, ev.sensor, compression="zstd", packet_events=1500) as w:
        w.write_events(ev)
    seeds.append(Seed("aedat4-zstd", p, header_len=200, quick=()))

    ev128 = _events(rng, 4000, 128, 128)
    seeds.append(
        Seed(
            "aedat2-dvs128",
            write_aedat2(d / "dvs128.aedat", ev128, chip="ch.unizh.ini.jaer.chip.retina.DVS128"),
            header_len=200,
        )
    )
    ev240 = _events(rng, 4000, 240, 180)
    seeds.append(
        Seed(
            "aedat2-davis",
            write_aedat2(d / "davis.aedat", ev240),
            header_len=200,
            quick=("trunc-50%",),
        )
    )

    p = d / "rec.mcap"
    with McapEventWriter(p, ev.sensor, events_per_message=1000) as w:
        w.write_events(ev)
    seeds.append(
        Seed("mcap", p, header_len=100, quick=("trunc-50%", "flip-body-0", "mcap-header-len-huge"))
    )

    (d / "ecd").mkdir()
    p = d / "ecd" / "events.txt"
    p.write_bytes(_ecd_bytes(rng))
    seeds.append(
        Seed("ecd", p, header_len=40, quick=("trunc-50%", "ecd-t-1e300", "ecd-t-jump-5e4s"))
    )

    p = d / "rec.raw"
    p.write_bytes(_evt2_bytes(rng))
    seeds.append(
        Seed("evt2", p, header_len=150, quick=("trunc-50%", "flip-body-0", "evt2-geometry-huge"))
    )
    p = d / "rec.dat"
    p.write_bytes(_dat_bytes(rng))
    seeds.append(Seed("dat", p, header_len=80, quick=("flip-body-0",)))

    p = d / "looming_box.mp4"
    shutil.copyfile(LOOMING, p)  # read-only source: mutations apply to copies
    seeds.append(Seed("mp4", p, frames=True, header_len=48, quick=("trunc-50%", "flip-body-0")))

    ts1 = _ros_store(ros1=True)
    p = d / "rec.bag"
    w1 = Writer1(p)
    w1.chunk_threshold = 8000  # several chunks
    with w1:
        c = w1.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=ts1)
        for t_ns, m in _ros_msgs(ts1, rng):
            w1.write(c, t_ns, ts1.serialize_ros1(m, "dvs_msgs/msg/EventArray"))
    seeds.append(Seed("rosbag1", p, header_len=300, quick=("trunc-50%", "flip-body-0")))

    ts2 = _ros_store(ros1=False)
    for storage, plugin in (("sqlite3", StoragePlugin.SQLITE3), ("mcap", StoragePlugin.MCAP)):
        p = d / f"bag2_{storage}"
        with Writer2(p, version=9, storage_plugin=plugin) as w2:
            c = w2.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=ts2)
            for t_ns, m in _ros_msgs(ts2, rng):
                w2.write(c, t_ns, ts2.serialize_cdr(m, "dvs_msgs/msg/EventArray"))
        target = next(q.name for q in p.iterdir() if q.suffix in (".db3", ".mcap"))
        seeds.append(
            Seed(
                f"rosbag2-{storage}",
                p,
                target=target,
                header_len=100,
                quick=("trunc-50%",) if storage == "sqlite3" else (),
            )
        )

    if with_real and REALDATA.is_dir():
        for name, rel, target in (
            ("real-aedat2-header", "aedat2/sample_aedat_header.aedat", ""),
            ("real-aedat4", "aedat4/sample.aedat4", ""),
            ("real-evt2", "prophesee/evt2_sample.raw", ""),
            ("real-ecd", "ecd_txt/shapes_rotation/events.txt", ""),
            ("real-mvsec-h5", "hdf5/mvsec_seq/000000.hdf5", ""),
            ("real-rosbag1", "ros1/example-unsorted-chunks.bag", ""),
            ("real-rosbag2", "ros2_sqlite3/test_data_mono_cd", "test_data_mono_cd_0.db3"),
        ):
            src = REALDATA / rel
            if src.exists():
                seeds.append(Seed(name, src, target=target, real=True, header_len=200, quick=()))
    return seeds


def count_events(seed: Seed) -> int:
    """Events in the seed's event streams (0 where it has none or does not open)."""
    from nrtool.io import open_recording

    try:
        with open_recording(seed.path) as rec:
            return int(sum(max(0, s.count or 0) for s in rec.streams if s.kind == "events"))
    except Exception:
        return 0


# ====================================================================== mutations


def _trunc(frac: float | None = None, at: int | None = None, back: int | None = None) -> Mutator:
    def m(b: bytes, rng: np.random.Generator) -> bytes:
        if back is not None:
            return b[: max(0, len(b) - back)]
        if at is not None:
            return b[: min(at, max(0, len(b) - 1))]
        return b[: int(len(b) * (frac or 0.0))]

    return m


def _flip(k: int, lo: float = 0.0, hi: float = 1.0) -> Mutator:
    def m(b: bytes, rng: np.random.Generator) -> bytes:
        a = bytearray(b)
        if not a:
            return b
        pos = rng.integers(int(lo * len(a)), max(int(lo * len(a)) + 1, int(hi * len(a))), k)
        for q in pos:
            a[int(q)] ^= int(rng.integers(1, 256))
        return bytes(a)

    return m


def _fill(value: int, frac: float = 0.05) -> Mutator:
    def m(b: bytes, rng: np.random.Generator) -> bytes:
        n = max(64, int(len(b) * frac))
        start = int(rng.integers(0, max(1, len(b) - n)))
        return b[:start] + bytes([value]) * min(n, len(b) - start) + b[start + n :]

    return m


def _block(op: str, frac: float = 0.08) -> Mutator:
    def m(b: bytes, rng: np.random.Generator) -> bytes:
        n = max(64, int(len(b) * frac))
        start = int(rng.integers(len(b) // 8, max(len(b) // 8 + 1, len(b) - n)))
        blk = b[start : start + n]
        return b[: start + n] + blk + b[start + n :] if op == "dup" else b[:start] + b[start + n :]

    return m


def _header_trunc(seed: Seed) -> Mutator:
    return _trunc(at=seed.header_len)


GENERIC: list[tuple[str, Callable[[Seed], Mutator], bool]] = [
    # (name, factory, keeps a valid prefix with events: a 0-event exit 0 is "silent-empty")
    ("as-is", lambda s: lambda b, r: b, False),
    ("trunc-16", lambda s: _trunc(at=16), False),
    ("trunc-header", _header_trunc, False),
    ("trunc-50%", lambda s: _trunc(frac=0.5), True),
    ("trunc-90%", lambda s: _trunc(frac=0.9), True),
    ("trunc-last-7", lambda s: _trunc(back=7), True),
    ("flip-header", lambda s: _flip(6, 0.0, min(1.0, s.header_len / max(1, _size(s)))), False),
    ("flip-body-0", lambda s: _flip(8, 0.1, 1.0), False),
    ("flip-body-1", lambda s: _flip(64, 0.1, 1.0), False),
    ("zero-range", lambda s: _fill(0x00), False),
    ("ff-range", lambda s: _fill(0xFF), False),
    ("dup-block", lambda s: _block("dup"), False),
    ("remove-block", lambda s: _block("remove"), False),
]
REAL_GENERIC = (
    "as-is",
    "trunc-50%",
    "trunc-last-7",
    "flip-body-0",
    "zero-range",
    "dup-block",
)


def _size(seed: Seed) -> int:
    return (seed.path / seed.target).stat().st_size if seed.target else seed.path.stat().st_size


# ---------------------------------------------------------------- format-specific size fields


def _put(b: bytes, off: int, fmt: str, value: int) -> bytes:
    n = struct.calcsize(fmt)
    if off < 0 or off + n > len(b):
        return b
    return b[:off] + struct.pack(fmt, value) + b[off + n :]


def _a4_ioheader_len(value: int) -> Mutator:
    return lambda b, r: _put(b, 14, "<I", value)


def _a4_first_packet_size(b: bytes, r: np.random.Generator) -> bytes:
    (hl,) = struct.unpack_from("<I", b, 14)
    return _put(b, 18 + hl + 4, "<i", 0x7FFFFFF0)


def _a4_table_pos(value: int) -> Mutator:
    return lambda b, r: _put(b, 14 + 4 + 28, "<q", value)  # IOHeader table field (writer layout)


def _a4_bomb(kind: str, size: int) -> Mutator:
    """Insert a packet of ``size`` inflated bytes (zeros) right after the IOHeader; no table."""

    def m(b: bytes, r: np.random.Generator) -> bytes:
        (hl,) = struct.unpack_from("<I", b, 14)
        head_end = 18 + hl
        (table_pos,) = struct.unpack_from("<q", b, 14 + 4 + 28)
        chunk = bytes(64 << 20)
        if kind == "zstd":
            import zstandard

            c = zstandard.ZstdCompressor(level=1).compressobj()
            parts = [c.compress(chunk) for _ in range(size // len(chunk))] + [c.flush()]
        else:
            import lz4.frame  # type: ignore[import-untyped]

            lc = lz4.frame.LZ4FrameCompressor()
            parts = [lc.begin()] + [lc.compress(chunk) for _ in range(size // len(chunk))]
            parts.append(lc.flush())
        body = b"".join(parts)
        end = table_pos if 0 < table_pos <= len(b) else len(b)
        head = _put(b[:head_end], 14 + 4 + 28, "<q", -1)
        return head + struct.pack("<ii", 0, len(body)) + body + b[head_end:end]

    return m


def _replace(old: bytes, new: bytes) -> Mutator:
    return lambda b, r: b.replace(old, new)


def _mcap_header_len(b: bytes, r: np.random.Generator) -> bytes:
    return _put(b, 9, "<Q", 1 << 62)


def _mcap_summary_start(b: bytes, r: np.random.Generator) -> bytes:
    # Footer: opcode 0x02, u64 length 20, u64 summary_start, u64 summary_offset_start, u32 crc;
    # then the 8-byte magic
    return _put(b, len(b) - 8 - 20, "<Q", (1 << 63) - 1)


def _mcap_chunk_len(b: bytes, r: np.random.Generator) -> bytes:
    off = 8
    while off + 9 <= len(b):
        op = b[off]
        (n,) = struct.unpack_from("<Q", b, off + 1)
        if op == 0x06:  # Chunk
            return _put(b, off + 1, "<Q", (1 << 40))
        off += 9 + n
    return b


def _bag1_fields(which: str) -> Mutator:
    def m(b: bytes, r: np.random.Generator) -> bytes:
        off = 13  # after "#ROSBAG V2.0\n": records of u32 header_len, header, u32 data_len, data
        (hl,) = struct.unpack_from("<I", b, off)
        if which == "bag-header-len":
            return _put(b, off, "<I", 0xFFFFFFF0)
        (dl,) = struct.unpack_from("<I", b, off + 4 + hl)
        if which == "bag-data-len":
            return _put(b, off + 4 + hl, "<I", 0xFFFFFFF0)
        off2 = off + 8 + hl + dl  # the first chunk record
        if off2 + 4 > len(b):
            return b
        (hl2,) = struct.unpack_from("<I", b, off2)
        if which == "chunk-header-len":
            return _put(b, off2, "<I", 0x7FFFFFF0)
        return _put(b, off2 + 4 + hl2, "<I", 0x7FFFFFF0)  # chunk-data-len

    return m


def _bag1_chunk_size_field(b: bytes, r: np.random.Generator) -> bytes:
    # the chunk header's "size=" field (u32 uncompressed size) → 0xFFFFFFF0
    i = b.find(b"size=", 13 + 4096)
    return _put(b, i + 5, "<I", 0xFFFFFFF0) if i > 0 else b


def _header_end(b: bytes, prefix: bytes) -> int:
    """Byte offset just past the leading text lines that start with ``prefix`` (the header)."""
    off = 0
    while b.startswith(prefix, off):
        nl = b.find(b"\n", off)
        if nl < 0:
            return len(b)
        off = nl + 1
    return off


def _evt2_header(line: bytes) -> Mutator:
    def m(b: bytes, r: np.random.Generator) -> bytes:
        i = b.find(b"% geometry")
        j = b.find(b"\n", i) + 1
        return b[:i] + line + b[j:] if i >= 0 else line + b

    return m


def _evt2_time_jump(b: bytes, r: np.random.Generator) -> bytes:
    # an EVT_TIME_HIGH of the largest time (2**34 µs, 4.77 h) in the middle of the stream
    start = _header_end(b, b"%")
    mid = start + ((len(b) - start) // 8) * 4
    return b[:mid] + struct.pack("<I", (0x8 << 28) | 0x0FFFFFFF) + b[mid:]


def _evt2_only_headers(b: bytes, r: np.random.Generator) -> bytes:
    return b[: _header_end(b, b"%")]


def _ecd_lines(kind: str) -> Mutator:
    def m(b: bytes, r: np.random.Generator) -> bytes:
        lines = b.split(b"\n")
        mid = len(lines) // 2
        bad = {
            "ecd-t-1e300": b"1e300 1 1 1",
            "ecd-t-jump-5e4s": b"50000.0 1 1 1",
            "ecd-t-negative": b"-1.0 1 1 1",
            "ecd-x-70000": lines[mid].rsplit(b" ", 3)[0] + b" 70000 1 1",
            "ecd-p-7": lines[mid].rsplit(b" ", 3)[0] + b" 1 1 7",
            "ecd-nan": b"nan 1 1 1",
            "ecd-text-line": b"hello world this is not an event",
            "ecd-backwards": b"0.000001 1 1 1",
        }[kind]
        if kind in ("ecd-t-1e300", "ecd-t-jump-5e4s"):
            return b.rstrip(b"\n") + b"\n" + bad + b"\n"
        return b"\n".join([*lines[:mid], bad, *lines[mid:]])

    return m


def _ecd_long_line(b: bytes, r: np.random.Generator) -> bytes:
    return b + b"1" * (8 << 20)  # 8 MB line without a newline


def _aedat2_backwards(b: bytes, r: np.random.Generator) -> bytes:
    # swap the timestamps of two halves: time goes backwards in the middle (a wrap or damage)
    start = _header_end(b, b"#")
    body = np.frombuffer(b[start:], ">u4").copy()
    n = len(body) // 2
    t = body[1::2]
    t[: n // 2] = t[: n // 2][::-1]
    body[1::2] = t
    return b[:start] + body.tobytes()


def _aedat2_no_chip(b: bytes, r: np.random.Generator) -> bytes:
    i = b.find(b"# AEChip:")
    j = b.find(b"\n", i) + 1
    return b[:i] + b[j:] if i >= 0 else b


def _yaml_replace(old: str, new: str) -> Mutator:
    return lambda b, r: b.replace(old.encode(), new.encode())


def _yaml_bomb(b: bytes, r: np.random.Generator) -> bytes:
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for k in range(1, 10):
        prev = chr(ord("a") + k - 1)
        cur = chr(ord("a") + k)
        lines.append(f"{cur}: &{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    return b + ("\nbomb:\n  " + "\n  ".join(lines) + "\n").encode()


@dataclass
class Special:
    name: str
    mutate: Mutator | None = None  # byte mutation of the seed's (target) file
    h5: Callable[[Path, Path], None] | None = None  # in-place h5py edit (file, scratch dir)
    target: str = ""  # folder seeds: mutate this file instead of the default target
    must_fail: bool = False
    keeps_prefix: bool = False


# ---------------------------------------------------------------- HDF5 edits (h5py)


def _h5_attr(key: str, value: Any) -> Callable[[Path, Path], None]:
    def edit(p: Path, scratch: Path) -> None:
        import h5py

        with h5py.File(p, "r+") as f:
            f.attrs[key] = value

    return edit


def _h5_column(name: str, make: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path, Path], None]:
    def edit(p: Path, scratch: Path) -> None:
        import h5py
        import hdf5plugin  # noqa: F401 - the seed's Blosc filter

        with h5py.File(p, "r+") as f:
            old = f[f"events/{name}"][()]
            del f[f"events/{name}"]
            f.create_dataset(f"events/{name}", data=make(old))

    return edit


def _h5_delete(name: str) -> Callable[[Path, Path], None]:
    def edit(p: Path, scratch: Path) -> None:
        import h5py

        with h5py.File(p, "r+") as f:
            del f[name]

    return edit


def _h5_huge_rows(p: Path, scratch: Path) -> None:
    import h5py

    with h5py.File(p, "r+") as f:
        for name, dt in (("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")):
            del f[f"events/{name}"]
            f.create_dataset(f"events/{name}", shape=(10**12,), dtype=dt, chunks=(1 << 16,))
        if "events/ms_to_idx" in f:
            del f["events/ms_to_idx"]


def _h5_external(p: Path, scratch: Path) -> None:
    import h5py

    secret = scratch / "secret.bin"
    if not secret.exists():
        secret.write_bytes(np.arange(5000, dtype="<i8").tobytes())
    with h5py.File(p, "r+") as f:
        n = f["events/t"].shape[0]
        del f["events/t"]
        f.create_dataset("events/t", shape=(n,), dtype="<i8", external=[(str(secret), 0, 8 * n)])


def _h5_virtual(p: Path, scratch: Path) -> None:
    import h5py

    src = scratch / "vsrc.h5"
    if not src.exists():
        with h5py.File(src, "w") as g:
            g.create_dataset("t", data=np.arange(5000, dtype="<i8"))
    with h5py.File(p, "r+") as f:
        n = f["events/t"].shape[0]
        del f["events/t"]
        lay = h5py.VirtualLayout(shape=(n,), dtype="<i8")
        lay[:] = h5py.VirtualSource(str(src), "t", shape=(5000,))[:n]
        f.create_virtual_dataset("events/t", lay)


def _h5_extlink(p: Path, scratch: Path) -> None:
    import h5py

    src = scratch / "linked.h5"
    if not src.exists():
        with h5py.File(src, "w") as g:
            g.create_dataset("t", data=np.arange(5000, dtype="<i8"))
    with h5py.File(p, "r+") as f:
        del f["events/t"]
        f["events/t"] = h5py.ExternalLink(str(src), "t")


SPECIALS: dict[str, list[Special]] = {
    "hdf5": [
        Special("h5-width-1e9", h5=_h5_attr("width", 10**9)),
        Special("h5-height-0", h5=_h5_attr("height", 0)),
        Special("h5-width-str", h5=_h5_attr("width", "wide")),
        Special("h5-width-float", h5=_h5_attr("width", 346.5)),
        Special("h5-version-str", h5=_h5_attr("format_version", "one")),
        Special("h5-version-99", h5=_h5_attr("format_version", 99)),
        Special("h5-t-missing", h5=_h5_delete("events/t")),
        Special("h5-frames-t-missing", h5=_h5_delete("frames/t")),
        Special("h5-t-float", h5=_h5_column("t", lambda a: a.astype(np.float64))),
        Special("h5-x-2d", h5=_h5_column("x", lambda a: np.stack([a, a], 1))),
        Special("h5-p-short", h5=_h5_column("p", lambda a: a[: len(a) // 2])),
        Special(
            "h5-p-7",
            h5=_h5_column("p", lambda a: np.where(np.arange(len(a)) == 7, 7, a).astype(np.uint8)),
        ),
        Special("h5-x-outside", h5=_h5_column("x", lambda a: (a + 1000).astype(np.uint16))),
        Special("h5-t-backwards", h5=_h5_column("t", lambda a: a[::-1].copy())),
        Special("h5-ms-zero", h5=_h5_column("ms_to_idx", lambda a: np.zeros_like(a))),
        Special("h5-rows-1e12", h5=_h5_huge_rows),
        Special("h5-external", h5=_h5_external, must_fail=True),
        Special("h5-virtual", h5=_h5_virtual, must_fail=True),
        Special("h5-extlink", h5=_h5_extlink, must_fail=True),
    ],
    "aedat4": [
        Special("a4-ioheader-len-huge", _a4_ioheader_len(0xFFFFFFF0)),
        Special("a4-ioheader-len-0", _a4_ioheader_len(0)),
        Special("a4-packet-size-huge", _a4_first_packet_size),
        Special("a4-table-pos-huge", _a4_table_pos(1 << 62)),
        Special("a4-table-pos-neg", _a4_table_pos(-12345)),
        Special("a4-no-sizeX", _replace(b'key="sizeX"', b'key="sizeQ"')),
        Special(
            "a4-sizeX-0", _replace(b'key="sizeX" type="int">346<', b'key="sizeX" type="int">000<')
        ),
        Special("a4-lz4-bomb-1GiB", _a4_bomb("lz4", 1 << 30)),
    ],
    "aedat4-zstd": [
        Special("a4-zstd-bomb-2.4GB", _a4_bomb("zstd", 36 * (64 << 20))),
    ],
    "aedat2-dvs128": [
        Special("a2-time-backwards", _aedat2_backwards),
        Special("a2-no-chip", _aedat2_no_chip),
    ],
    "aedat2-davis": [
        Special("a2-time-backwards", _aedat2_backwards),
        Special("a2-header-only", lambda b, r: b[: _header_end(b, b"#")], keeps_prefix=False),
    ],
    "mcap": [
        Special("mcap-header-len-huge", _mcap_header_len),
        Special("mcap-summary-start-huge", _mcap_summary_start),
        Special("mcap-chunk-len-huge", _mcap_chunk_len),
    ],
    "ecd": [
        Special(k, _ecd_lines(k))
        for k in (
            "ecd-t-1e300",
            "ecd-t-jump-5e4s",
            "ecd-t-negative",
            "ecd-x-70000",
            "ecd-p-7",
            "ecd-nan",
            "ecd-text-line",
            "ecd-backwards",
        )
    ]
    + [Special("ecd-long-line", _ecd_long_line)],
    "evt2": [
        Special("evt2-geometry-huge", _evt2_header(b"% geometry 1000000000x1000000000\n")),
        Special(
            "evt2-format-huge", _evt2_header(b"% format EVT2;height=4000000000;width=4000000000\n")
        ),
        Special("evt2-geometry-0", _evt2_header(b"% geometry 0x0\n")),
        Special("evt2-evt21", _replace(b"% evt 2.0", b"% evt 2.1")),
        Special("evt2-time-jump-max", _evt2_time_jump),
        Special("evt2-header-only", _evt2_only_headers),
        Special("evt2-header-1MiB", lambda b, r: (b"% x " + b"y" * 200 + b"\n") * 6000 + b),
    ],
    "dat": [
        Special("dat-width-huge", _replace(b"% Width 640", b"% Width 99999999")),
        Special("dat-type-0e", lambda b, r: b.replace(bytes([0x0C, 8]), bytes([0x0E, 8]), 1)),
        Special("dat-size-0", lambda b, r: b.replace(bytes([0x0C, 8]), bytes([0x0C, 0]), 1)),
    ],
    "rosbag1": [
        Special("bag-header-len", _bag1_fields("bag-header-len")),
        Special("bag-data-len", _bag1_fields("bag-data-len")),
        Special("chunk-header-len", _bag1_fields("chunk-header-len")),
        Special("chunk-data-len", _bag1_fields("chunk-data-len")),
        Special("chunk-size-field", _bag1_chunk_size_field),
    ],
    "rosbag2-sqlite3": [
        Special(
            "yaml-message-count-huge",
            _yaml_replace("message_count: 6", "message_count: 99999999999999999999"),
            target="metadata.yaml",
        ),
        Special("yaml-trunc-50%", _trunc(frac=0.5), target="metadata.yaml"),
        Special("yaml-flip", _flip(8), target="metadata.yaml"),
        Special("yaml-alias-bomb", _yaml_bomb, target="metadata.yaml"),
        Special(
            "yaml-version-99", _yaml_replace("version: 9", "version: 99"), target="metadata.yaml"
        ),
    ],
    "rosbag2-mcap": [
        Special("yaml-trunc-50%", _trunc(frac=0.5), target="metadata.yaml"),
    ],
}

#: Files that are nothing but an extension (empty) or random bytes behind an extension or magic.
EXTENSIONS = (
    ".h5",
    ".aedat4",
    ".aedat",
    ".mcap",
    ".bag",
    ".db3",
    ".txt",
    ".raw",
    ".dat",
    ".mp4",
)
MAGICS = {
    "hdf5": (b"\x89HDF\r\n\x1a\n", ".h5"),
    "aedat4": (b"#!AER-DAT4.0\r\n", ".aedat4"),
    "aedat3": (b"#!AER-DAT3.1\r\n", ".aedat"),
    "aedat2": (b"#!AER-DAT2.0\r\n", ".aedat"),
    "mcap": (b"\x89MCAP0\r\n", ".mcap"),
    "rosbag1": (b"#ROSBAG V2.0\n", ".bag"),
    "sqlite": (b"SQLite format 3\x00", ".db3"),
    "evt2": (b"% evt 2.0\n", ".raw"),
    "evt3": (b"% evt 3.0\n", ".raw"),
    "evt3-format": (b"% format EVT3;height=720;width=1280\n% end\n", ".raw"),
    "dat": (b"% Data file containing CD events.\n% Version 2\n", ".dat"),
}
QUICK_BLANK = {
    "empty.h5",
    "random.aedat4",
    "random.raw",
    "random.txt",
    "empty.mcap",
    "magic-hdf5",
    "magic-aedat4",
    "magic-evt3",
}


# ====================================================================== cases


@dataclass
class Case:
    id: str
    format: str
    mutation: str
    path: Path
    commands: tuple[str, ...]
    seed_events: int = 0
    keeps_prefix: bool = False
    must_fail: bool = False
    quick: bool = False


def _rng(*key: str) -> np.random.Generator:
    return np.random.default_rng([BASE_SEED, *(zlib.crc32(k.encode()) for k in key)])


def _place(seed: Seed, cdir: Path) -> tuple[Path, Path]:
    """Copy the seed into ``cdir``; return (case path, default mutation target file)."""
    cdir.mkdir(parents=True)
    if seed.path.is_dir():
        dst = cdir / seed.path.name
        shutil.copytree(seed.path, dst)
        for q in dst.rglob("*"):
            q.chmod(0o644 if q.is_file() else 0o755)
        dst.chmod(0o755)
        return dst, dst / seed.target
    dst = cdir / seed.path.name
    shutil.copyfile(seed.path, dst)
    dst.chmod(0o644)
    return dst, dst


def _commands(frames: bool) -> tuple[str, ...]:
    return ("inspect", "convert", "emulate") if frames else ("inspect", "convert")


def build_cases(root: Path, seeds: list[Seed], quick: bool) -> list[Case]:
    """Write every case under ``root/cases``; ``quick`` keeps the flagged ~40 only."""
    cases: list[Case] = []
    croot = root / "cases"
    scratch = root / "scratch"  # files referenced by external storage / links (outside the case)
    scratch.mkdir(exist_ok=True)

    def add(
        seed: Seed,
        mutation: str,
        *,
        mutate: Mutator | None = None,
        h5: Callable[[Path, Path], None] | None = None,
        target: str = "",
        keeps_prefix: bool = False,
        must_fail: bool = False,
    ) -> None:
        is_quick = mutation in seed.quick
        if quick and not is_quick:
            return
        cid = f"{seed.name}.{mutation}"
        path, tgt = _place(seed, croot / cid)
        if target:
            tgt = path / target
        if mutate is not None:
            tgt.write_bytes(mutate(tgt.read_bytes(), _rng(seed.name, mutation)))
        if h5 is not None:
            h5(tgt, scratch)
        cases.append(
            Case(
                cid,
                seed.name,
                mutation,
                path,
                _commands(seed.frames),
                seed.events,
                keeps_prefix and seed.events > 0,
                must_fail,
                is_quick,
            )
        )

    for seed in seeds:
        for name, factory, keeps in GENERIC:
            if seed.real and name not in REAL_GENERIC:
                continue
            add(seed, name, mutate=factory(seed), keeps_prefix=keeps)
        for sp in [] if seed.real else SPECIALS.get(seed.name, []):
            add(
                seed,
                sp.name,
                mutate=sp.mutate,
                h5=sp.h5,
                target=sp.target,
                keeps_prefix=sp.keeps_prefix,
                must_fail=sp.must_fail,
            )

    blanks: list[tuple[str, str, bytes, str]] = []
    for ext in EXTENSIONS:
        blanks.append((f"empty{ext}", "empty", b"", ext))
        blanks.append(
            (
                f"random{ext}",
                "random-bytes",
                _rng("random", ext).integers(0, 256, 4096, dtype=np.uint8).tobytes(),
                ext,
            )
        )
    for name, (magic, ext) in MAGICS.items():
        body = _rng("magic", name).integers(0, 256, 4096, dtype=np.uint8).tobytes()
        blanks.append((f"magic-{name}", "magic+random", magic + body, ext))
    for cid, mutation, data, ext in blanks:
        is_quick = cid in QUICK_BLANK
        if quick and not is_quick:
            continue
        cdir = croot / cid
        cdir.mkdir(parents=True)
        p = cdir / f"case{ext}"
        p.write_bytes(data)
        fmt = f"blank{ext}"
        cases.append(Case(cid, fmt, mutation, p, _commands(ext in (".mp4", ".h5")), quick=is_quick))
    return cases


# ====================================================================== running


@dataclass
class Outcome:
    id: str
    format: str
    mutation: str
    command: str
    cls: str
    exit: int | None
    first_line: str
    stderr_head: list[str]
    wall_s: float
    peak_rss_mb: float
    partials: list[str] = field(default_factory=list)
    out_events: int | None = None
    repro: str = ""


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
#: The launcher: a small process that forks the capped ``python -m nrtool`` child and records
#: its exit status and peak RSS (``wait4``). Forking nrtool from this harness directly would
#: report the harness's own RSS as every child's peak (Linux carries ``maxrss`` across exec).
_LAUNCHER = """
import os, resource, sys
pid = os.fork()
if pid == 0:
    resource.setrlimit(resource.RLIMIT_AS, ({cap}, {cap}))
    os.execv(sys.executable, [sys.executable, "-m", "nrtool"] + sys.argv[2:])
_, status, ru = os.wait4(pid, 0)
with open(sys.argv[1], "w") as f:
    f.write(f"{{os.waitstatus_to_exitcode(status)}} {{ru.ru_maxrss}}")
"""


def _argv(case: Case, command: str, out: Path) -> list[str]:
    if command == "inspect":
        return ["inspect", str(case.path)]
    return [command, str(case.path), "-o", str(out / "OUT.h5"), "-q"]


def _names_input(line: str, case: Case, out: Path) -> bool:
    keys = [str(case.path), case.path.name, str(out), "--", " -o", "option"]
    return any(k in line for k in keys)


def _out_events(path: Path) -> int | None:
    if not path.is_file():
        return None
    try:
        import h5py
        import hdf5plugin  # noqa: F401

        with h5py.File(path, "r") as f:
            return int(f["events/t"].shape[0]) if "events/t" in f else 0
    except Exception:
        return None


def classify(
    case: Case,
    command: str,
    rc: int | None,
    timed_out: bool,
    err: str,
    partials: list[str],
    out_events: int | None,
    out: Path,
) -> str:
    """The outcome class of one run (see the module docstring)."""
    lines = [ln for ln in (_ANSI.sub("", x).rstrip() for x in err.splitlines()) if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    others = [ln for ln in lines if not ln.startswith(("error:", "warning:"))]
    if timed_out:
        return "timeout"
    if (
        "MemoryError" in err
        or "std::bad_alloc" in err
        or any("out of memory" in ln for ln in errors)
    ):
        return "memory"
    if rc is not None and rc < 0:
        return "memory" if rc == -signal.SIGKILL else "crash"
    if "Traceback" in err:
        return "traceback"
    if rc not in (0, 1, 2):
        return "crash"
    if partials:
        return "partial-left"
    if rc == 0:
        # nrtool's own stderr at exit 0: warning lines and the "wrote ..." summary; anything
        # else (FFmpeg/OpenCV/HDF5 messages, Python warnings) is noise the user cannot act on
        if errors or any(not ln.startswith("wrote ") for ln in others):
            return "multi-line"
        if case.must_fail and command == "convert":
            return "accepted"
        if command == "convert" and case.keeps_prefix and out_events == 0:
            return "silent-empty"
        return "warned" if any(ln.startswith("warning:") for ln in lines) else "ok"
    if len(errors) != 1 or others:
        return "multi-line"
    if not _names_input(errors[0], case, out):
        return "unnamed-error"
    return "clean-error"


def run_one(case: Case, command: str, workdir: Path) -> Outcome:
    out = workdir / f"{case.id}.out-{command}"
    out.mkdir(parents=True, exist_ok=True)
    argv = _argv(case, command, out)
    status_file = out.parent / f"{case.id}.{command}.status"
    cmd = [sys.executable, "-c", _LAUNCHER.format(cap=MEMORY_CAP), str(status_file), *argv]
    env = dict(
        os.environ, MPLBACKEND="Agg", NO_COLOR="1", TERM="dumb", COLUMNS="200", PYTHONWARNINGS=""
    )
    import subprocess

    so = (out.parent / f"{case.id}.{command}.stdout").open("w+b")
    se = (out.parent / f"{case.id}.{command}.stderr").open("w+b")
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        stdout=so,
        stderr=se,
        stdin=subprocess.DEVNULL,
        env=env,
        cwd=workdir,
        start_new_session=True,
    )
    timed_out = threading.Event()

    def _kill() -> None:
        timed_out.set()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)

    timer = threading.Timer(TIMEOUT_S, _kill)
    timer.start()
    try:
        proc.wait()
    finally:
        timer.cancel()
    wall = time.perf_counter() - t0
    try:
        rc_text, rss_text = status_file.read_text().split()
        with_signal: int | None = int(rc_text)
        rss_kib = int(rss_text)
    except (OSError, ValueError):  # the launcher itself was killed (timeout)
        with_signal, rss_kib = proc.returncode, 0
    se.seek(0)
    err = se.read().decode(errors="replace")
    so.close()
    se.close()
    partials = sorted(
        q.name
        for q in out.iterdir()
        if q.name.startswith(".") and (".partial" in q.name or ".tmp" in q.name)
    )
    partials += sorted(
        str(q.relative_to(case.path.parent))
        for q in case.path.parent.rglob(".*")
        if ".partial" in q.name or ".tmp" in q.name
    )
    n_out = _out_events(out / "OUT.h5") if command == "convert" else None
    cls = classify(case, command, with_signal, timed_out.is_set(), err, partials, n_out, out)
    lines = [ln for ln in (_ANSI.sub("", x).rstrip() for x in err.splitlines()) if ln.strip()]
    first = next((ln for ln in lines if ln.startswith("error:")), lines[0] if lines else "")
    repro = "(ulimit -v 3145728; python -m nrtool " + " ".join(argv) + ")"
    shutil.rmtree(out, ignore_errors=True) if cls in CLEAN else None
    return Outcome(
        case.id,
        case.format,
        case.mutation,
        command,
        cls,
        with_signal,
        first[:300],
        [ln[:300] for ln in lines[:6]],
        round(wall, 3),
        round(rss_kib / 1024, 1),
        partials,
        n_out,
        repro,
    )


# ====================================================================== report


def summary(outcomes: list[Outcome]) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    con = Console(width=200)
    classes = [c for c in (*CLEAN, *UNCLEAN) if any(o.cls == c for o in outcomes)] or list(CLEAN)
    for by in ("command", "format"):
        tab = Table(title=f"outcomes per {by}")
        tab.add_column(by)
        for c in classes:
            tab.add_column(c, justify="right", style="red" if c in UNCLEAN else "")
        tab.add_column("total", justify="right")
        groups = sorted({getattr(o, by) for o in outcomes})
        for g in [*groups, "ALL"]:
            sel = [o for o in outcomes if g == "ALL" or getattr(o, by) == g]
            cnt = Counter(o.cls for o in sel)
            tab.add_row(
                g,
                *(str(cnt.get(c, 0) or "") for c in classes),
                str(len(sel)),
                style="bold" if g == "ALL" else "",
            )
        con.print(tab)
    bad = [o for o in outcomes if o.cls in UNCLEAN]
    if bad:
        tab = Table(title=f"{len(bad)} unclean outcomes")
        for col in ("case", "command", "class", "exit", "first stderr line"):
            tab.add_column(col, overflow="fold")
        for o in bad:
            tab.add_row(escape(o.id), o.command, o.cls, str(o.exit), escape(o.first_line[:160]))
        con.print(tab)
    total = len(outcomes)
    con.print(f"{total - len(bad)} of {total} outcomes clean ({len(bad)} unclean)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the ~40-case subset")
    ap.add_argument("--json", type=Path, help="write every outcome to this JSON file")
    ap.add_argument("--jobs", type=int, default=2, help="parallel subprocesses (default 2)")
    ap.add_argument("--only", default="", help="run only the cases whose id contains this")
    ap.add_argument("--keep", type=Path, help="build the cases in this folder and keep them")
    ap.add_argument("--no-real", action="store_true", help="leave out ../shared/realdata seeds")
    args = ap.parse_args(argv)

    t_start = time.perf_counter()
    root = Path(tempfile.mkdtemp(prefix="nrtool-hostile-")) if args.keep is None else args.keep
    if args.keep is not None:
        shutil.rmtree(root, ignore_errors=True)
        root.mkdir(parents=True)
    try:
        seeds = build_seeds(root, with_real=not (args.quick or args.no_real))
        for s in seeds:
            s.events = count_events(s)
        cases = build_cases(root, seeds, args.quick)
        if args.only:
            cases = [c for c in cases if args.only in c.id]
        tasks = [(c, cmd) for c in cases for cmd in c.commands]
        print(
            f"{len(seeds)} seeds, {len(cases)} cases, {len(tasks)} runs, {args.jobs} jobs "
            f"(cases in {root})",
            flush=True,
        )
        work = root / "runs"
        work.mkdir(exist_ok=True)
        done = 0
        lock = threading.Lock()

        def go(task: tuple[Case, str]) -> Outcome:
            nonlocal done
            o = run_one(task[0], task[1], work)
            with lock:
                done += 1
                if o.cls in UNCLEAN:
                    head = f"  [{done}/{len(tasks)}] {o.cls}: {o.id} {o.command}"
                    print(f"{head}: {o.first_line[:110]}", flush=True)
            return o

        with ThreadPoolExecutor(max(1, args.jobs)) as pool:
            outcomes = list(pool.map(go, tasks))
        summary(outcomes)
        wall = time.perf_counter() - t_start
        print(f"wall {wall:.0f} s; peak RSS of a run {max(o.peak_rss_mb for o in outcomes):.0f} MB")
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(
                json.dumps(
                    {
                        "cases": len(cases),
                        "runs": len(tasks),
                        "wall_s": round(wall, 1),
                        "memory_cap_bytes": MEMORY_CAP,
                        "timeout_s": TIMEOUT_S,
                        "counts": Counter(o.cls for o in outcomes),
                        "outcomes": [asdict(o) for o in outcomes],
                    },
                    indent=1,
                )
            )
        return 1 if any(o.cls in UNCLEAN for o in outcomes) else 0
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
