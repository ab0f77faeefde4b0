"""``nrtool bench ingest``: reader throughput, each against a reference path in the same run.

Inputs are generated in a temporary folder by reference writers (dv-processing for AEDAT 4,
rosbags' ROS1 and ROS2 writers for ``dvs_msgs/EventArray`` bags, nrtool's HDF5 writer), then
read by nrtool and by the reference path:

===========  ===================================================  =================================
row          nrtool                                               reference (same file, same run)
===========  ===================================================  =================================
aedat4       :class:`~nrtool.io.aedat.Aedat4Recording`            dv-processing
                                                                  ``getNextEventBatch`` +
                                                                  conversion to ``EventArray``
rosbag1      :func:`~nrtool.io.ros.open_rosbag` (numpy views)  rosbags ``deserialize_ros1`` per
                                                                  message + building the arrays
rosbag2      same, sqlite3 storage, CDR                           rosbags ``deserialize_cdr`` per
                                                                  message + building the arrays
hdf5         :class:`~nrtool.io.hdf5.NrtoolHdf5Recording`          plain h5py read of the 4 columns
                                                                  (gzip file and uncompressed)
prophesee    :class:`~nrtool.io.prophesee.PropheseeRawRecording`  expelliarmus ``Wizard.read`` of
evt 2.0/3.0  (open + all chunks as ``EventArray`` s, checked in   the same ``.raw`` file (a
             the decoding pass)                                   structured array); the row says
                                                                  so when expelliarmus is missing
memory       peak traced memory while streaming a file many       the file size
             times the chunk size
===========  ===================================================  =================================

``ratio`` = reference time / nrtool time (> 1: nrtool is faster). Times are medians of the
repeats (the Prophesee rows interleave nrtool and reference repeats, so both see the same load
on a shared machine). Both Prophesee paths start from the file path (expelliarmus opens and
reads the file in C, nrtool opens the recording and reads it in blocks) and end with x, y, t, p
in memory; both are run once before the timed repeats, so the file is in the page cache for
both. ``--quick`` uses ~200 k events and fewer repeats.
"""

from __future__ import annotations

import datetime
import importlib
import shutil
import statistics
import struct
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from nrtool.core.events import EventArray
from nrtool.core.geometry import SensorGeometry
from nrtool.core.timing import median_seconds

__all__ = ["run"]

_SENSOR = SensorGeometry(346, 260)
_T0 = 1_600_000_000_000_000
_PER_MSG = 20_000


def _median_time(fn: Callable[[], int], repeats: int) -> tuple[float, int]:
    """(median seconds, the event count of the last call) of ``repeats`` calls of ``fn``."""
    return median_seconds(fn, repeats)


def _row(
    name: str, n: int, ours: float, ref_name: str, ref: float, goal: str, **extra: Any
) -> dict[str, Any]:
    return {
        "bench": name,
        "events": n,
        "nrtool_s": round(ours, 5),
        "nrtool_Mev_s": round(n / ours / 1e6, 2) if ours else None,
        "reference": ref_name,
        "reference_s": round(ref, 5),
        "reference_Mev_s": round(n / ref / 1e6, 2) if ref else None,
        "ratio": round(ref / ours, 2) if ours else None,
        "goal": goal,
        **extra,
    }


def _events(n: int, seed: int = 7) -> EventArray:
    rng = np.random.default_rng(seed)
    t = _T0 + np.cumsum(rng.integers(0, 3, n))
    return EventArray.from_arrays(
        rng.integers(0, _SENSOR.width, n),
        rng.integers(0, _SENSOR.height, n),
        t,
        rng.integers(0, 2, n),
        _SENSOR,
    )


# ------------------------------------------------------------------ AEDAT 4
def _write_dv_aedat4(path: Path, n: int) -> None:
    import dv_processing as dv

    cfg = dv.io.MonoCameraWriter.EventOnlyConfig("bench", (_SENSOR.width, _SENSOR.height))
    w = dv.io.MonoCameraWriter(str(path), cfg)
    per = 10_000
    for k in range(0, n, per):
        m = min(per, n - k)
        # one EventStore per packet (formats.md §11 writer pitfall)
        store = dv.data.generate.uniformEventsWithinTimeRange(
            _T0 + k * 10,
            datetime.timedelta(microseconds=m * 10),
            (_SENSOR.width, _SENSOR.height),
            m,
            k,
        )
        w.writeEvents(store)
    del w


def _bench_aedat4(tmp: Path, n: int, repeats: int) -> dict[str, Any]:
    import dv_processing as dv

    from nrtool.io.aedat import Aedat4Recording

    path = tmp / "bench.aedat4"
    _write_dv_aedat4(path, n)

    def ours() -> int:
        with Aedat4Recording(path) as rec:
            return sum(len(ev) for ev in rec.events())

    def ref() -> int:
        r = dv.io.MonoCameraRecording(str(path))
        total = 0
        while True:
            b = r.getNextEventBatch()
            if b is None:
                break
            a = b.numpy()
            ev = EventArray(
                a["x"].astype(np.uint16),
                a["y"].astype(np.uint16),
                np.ascontiguousarray(a["timestamp"]),
                a["polarity"].astype(np.uint8),
                _SENSOR,
            )
            total += len(ev)
        return total

    ref()  # warm caches for both
    t_ours, n1 = _median_time(ours, repeats)
    t_ref, n2 = _median_time(ref, repeats)
    if n1 != n2:  # pragma: no cover - a reader disagreement is a bug worth shouting about
        msg = f"AEDAT 4 readers disagree: nrtool {n1}, dv-processing {n2} events"
        raise RuntimeError(msg)
    return _row("aedat4", n1, t_ours, "dv-processing read + EventArray", t_ref, "ratio >= 0.7")


# ------------------------------------------------------------------ bags
_DVS_EVENT = "uint16 x\nuint16 y\ntime ts\nbool polarity\n"
_DVS_ARRAY = "std_msgs/Header header\nuint32 height\nuint32 width\ndvs_msgs/Event[] events\n"


def _typestore(ros1: bool = False) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    # ROS1 bags need ROS1's Header (with seq) in the stored definition and md5
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(_DVS_EVENT, "dvs_msgs/msg/Event"))
    types.update(get_types_from_msg(_DVS_ARRAY, "dvs_msgs/msg/EventArray"))
    ts.register(types)
    return ts


def _ros1_bytes(ev: EventArray, seq: int) -> bytes:
    """ROS1 bytes of a dvs_msgs/EventArray (packed 13-byte events), vectorised."""
    n = len(ev)
    sec, nsec = divmod(int(ev.t[0]) * 1000, 1_000_000_000)
    head = struct.pack("<IIII", seq, sec, nsec, 0) + struct.pack(
        "<III", _SENSOR.height, _SENSOR.width, n
    )
    rec = np.zeros(
        n,
        np.dtype(
            {
                "names": ["x", "y", "sec", "nsec", "p"],
                "formats": ["<u2", "<u2", "<u4", "<u4", "u1"],
                "offsets": [0, 2, 4, 8, 12],
                "itemsize": 13,
            }
        ),
    )
    rec["x"], rec["y"], rec["p"] = ev.x, ev.y, ev.p
    rec["sec"] = ev.t // 1_000_000
    rec["nsec"] = (ev.t % 1_000_000) * 1000
    return head + rec.tobytes()


def _write_bags(tmp: Path, ev: EventArray) -> tuple[Path, Path]:
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2

    from nrtool.io.ros.events import serialize_event_array_cdr

    b1 = tmp / "bench.bag"
    with Writer1(b1) as w:
        c = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=_typestore(True))
        for k, a in enumerate(range(0, len(ev), _PER_MSG)):
            part = ev[a : a + _PER_MSG]
            w.write(c, int(part.t[-1]) * 1000, _ros1_bytes(part, k))
    b2 = tmp / "bench_ros2"
    with Writer2(b2, version=9) as w:
        c = w.add_connection("/dvs/events", "dvs_msgs/msg/EventArray", typestore=_typestore())
        for a in range(0, len(ev), _PER_MSG):
            part = ev[a : a + _PER_MSG]
            w.write(c, int(part.t[-1]) * 1000, serialize_event_array_cdr(part))
    return b1, b2


def _generic_read(path: Path) -> int:
    """Rosbags' generic path: deserialise every message, build arrays from the objects."""
    from rosbags.highlevel import AnyReader

    total = 0
    with AnyReader([path], default_typestore=None if path.is_file() else _typestore()) as r:
        for con, _ts, raw in r.messages():
            msg: Any = r.deserialize(raw, con.msgtype)
            evs = msg.events
            n = len(evs)
            x = np.fromiter((e.x for e in evs), np.uint16, n)
            y = np.fromiter((e.y for e in evs), np.uint16, n)
            t = np.fromiter((e.ts.sec * 1_000_000 + e.ts.nanosec // 1000 for e in evs), np.int64, n)
            p = np.fromiter((e.polarity for e in evs), np.uint8, n)
            total += len(EventArray(x, y, t, p, _SENSOR))
    return total


def _bench_bags(tmp: Path, n: int, repeats: int) -> list[dict[str, Any]]:
    from nrtool.io.ros.rosbag import open_rosbag

    ev = _events(n)
    b1, b2 = _write_bags(tmp, ev)
    rows = []
    for name, path in (("rosbag1", b1), ("rosbag2", b2)):

        def ours(path: Path = path) -> int:
            with open_rosbag(path) as rec:
                return sum(len(c) for c in rec.events("/dvs/events"))

        ours()
        t_ours, n1 = _median_time(ours, repeats)

        def ref(path: Path = path) -> int:
            return _generic_read(path)

        t_ref, n2 = _median_time(ref, max(1, repeats // 3))
        if n1 != n2:  # pragma: no cover
            msg = f"{name}: readers disagree: nrtool {n1}, rosbags {n2} events"
            raise RuntimeError(msg)
        rows.append(
            _row(
                name,
                n1,
                t_ours,
                "rosbags generic deserialise + arrays",
                t_ref,
                ">= 10 Mev/s and ratio >= 20",
            )
        )
    return rows


# ------------------------------------------------------------------ HDF5
def _bench_hdf5(tmp: Path, n: int, repeats: int) -> list[dict[str, Any]]:
    import h5py

    from nrtool.io.hdf5 import Hdf5EventWriter, NrtoolHdf5Recording

    ev = _events(n)
    rows = []
    for label, comp in (
        ("hdf5 (blosc-lz4, default)", "blosc-lz4"),
        ("hdf5 (gzip)", "gzip"),
        ("hdf5 (uncompressed)", None),
    ):
        path = tmp / f"bench_{comp}.h5"
        with Hdf5EventWriter(path, _SENSOR, compression=comp) as w:
            for a in range(0, n, 1_000_000):
                w.write_events(ev[a : a + 1_000_000])

        def ours(path: Path = path) -> int:
            with NrtoolHdf5Recording(path) as rec:
                return sum(len(c) for c in rec.events())

        def ref(path: Path = path) -> int:
            with h5py.File(path, "r") as h5:
                g = h5["events"]
                cols = [g[k][()] for k in ("x", "y", "t", "p")]
            return len(cols[2])

        ours()
        t_ours, n1 = _median_time(ours, repeats)
        t_ref, _ = _median_time(ref, repeats)
        rows.append(_row(label, n1, t_ours, "h5py full read", t_ref, ">= 50 Mev/s"))
    return rows


# ------------------------------------------------------------------ Prophesee RAW
_PROPHESEE = SensorGeometry(640, 480)


def _prophesee_events(n: int, seed: int = 11) -> tuple[Any, Any, Any, Any]:
    """x, y, t (µs from 0, < 16.7 s: no EVT 3.0 wrap for the reference), p of ``n`` events."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, 3, n), dtype=np.int64)
    return (
        rng.integers(0, _PROPHESEE.width, n),
        rng.integers(0, _PROPHESEE.height, n),
        t,
        rng.integers(0, 2, n),
    )


def _raw_header(evt: str) -> bytes:
    fmt = "EVT2" if evt == "2.0" else "EVT3"
    w, h = _PROPHESEE.width, _PROPHESEE.height
    return (
        f"% evt {evt}\n% format {fmt};height={h};width={w}\n% geometry {w}x{h}\n"
        "% serial_number 00bench0\n% end\n"
    ).encode()


def encode_evt2(x: Any, y: Any, t: Any, p: Any) -> bytes:
    """EVT 2.0 words of time-ordered events: a TIME_HIGH word whenever ``t >> 6`` changes."""
    t = np.asarray(t, np.int64)
    th = t >> 6
    change = np.ones(len(t), np.bool_)
    change[1:] = th[1:] != th[:-1]
    shift = np.cumsum(change)
    idx = np.arange(len(t)) + shift
    out = np.empty(len(t) + int(shift[-1]) if len(t) else 0, "<u4")
    out[idx] = (
        (np.asarray(p, np.uint32) << 28)
        | ((t & 0x3F).astype(np.uint32) << 22)
        | (np.asarray(x, np.uint32) << 11)
        | np.asarray(y, np.uint32)
    )
    out[idx[change] - 1] = (0x8 << 28) | (th[change] & 0xFFFFFFF).astype(np.uint32)
    return out.tobytes()


def encode_evt3(x: Any, y: Any, t: Any, p: Any) -> bytes:
    """EVT 3.0 words of time-ordered events (TIME_HIGH, TIME_LOW, ADDR_Y on change, ADDR_X)."""
    t = np.asarray(t, np.int64)
    y = np.asarray(y, np.int64)
    n = len(t)
    th, tl = (t >> 12) & 0xFFF, t & 0xFFF
    c_th = np.ones(n, np.bool_)
    c_th[1:] = (t[1:] >> 12) != (t[:-1] >> 12)
    c_tl = np.ones(n, np.bool_)
    c_tl[1:] = t[1:] != t[:-1]
    c_y = np.ones(n, np.bool_)
    c_y[1:] = y[1:] != y[:-1]
    per = c_th.astype(np.int64) + c_tl + c_y + 1
    end = np.cumsum(per)
    out = np.empty(int(end[-1]) if n else 0, "<u2")
    pos = end - 1  # ADDR_X is the last word of each event
    out[pos] = (0x2 << 12) | (np.asarray(p, np.int64) << 11) | np.asarray(x, np.int64)
    pos_y = pos - 1
    out[pos_y[c_y]] = y[c_y]  # ADDR_Y: type 0x0
    pos_tl = pos - 1 - c_y
    out[pos_tl[c_tl]] = (0x6 << 12) | tl[c_tl]
    pos_th = pos_tl - 1
    out[pos_th[c_th]] = (0x8 << 12) | th[c_th]
    return out.tobytes()


def _bench_prophesee(tmp: Path, n: int, repeats: int) -> list[dict[str, Any]]:
    from nrtool.io.prophesee.raw import PropheseeRawRecording

    try:  # untyped, and optional outside the dev extra: imported as a module object
        Wizard: Any = importlib.import_module("expelliarmus").Wizard
    except ImportError:
        Wizard = None  # the dev extra is absent: the rows say so
    x, y, t, p = _prophesee_events(n)
    rows = []
    for evt, enc in (("2.0", encode_evt2), ("3.0", encode_evt3)):
        path = tmp / f"bench_evt{evt[0]}.raw"
        path.write_bytes(_raw_header(evt) + enc(x, y, t, p))
        name = f"prophesee evt {evt}"

        def ours(path: Path = path) -> int:
            with PropheseeRawRecording(path) as rec:
                return sum(len(c) for c in rec.events())

        ours()  # compile / load the numba kernels
        if Wizard is None:
            t_ours, n1 = _median_time(ours, repeats)
            rows.append(
                {
                    "bench": name,
                    "events": n1,
                    "nrtool_s": round(t_ours, 5),
                    "nrtool_Mev_s": round(n1 / t_ours / 1e6, 2),
                    "reference": "expelliarmus not installed (pip install -e '.[dev]')",
                    "ratio": None,
                    "goal": "ratio >= 1",
                }
            )
            continue
        wiz = Wizard(encoding=f"evt{evt[0]}")

        def ref(path: Path = path, wiz: Any = wiz) -> Any:
            return wiz.read(path)

        def ref_len(ref: Callable[[], Any] = ref) -> int:
            return len(ref())

        # once, untimed (this also warms the page cache for both): nrtool must return the
        # encoded events exactly, expelliarmus the same x, y, p. Its EVT 3.0 t is off by
        # multiples of 4096 µs here (expelliarmus 1.1.12 also adds 4096 µs when TIME_LOW
        # decreases right after a TIME_HIGH); the row says whether its t matched.
        got = ref()
        with PropheseeRawRecording(path) as rec:
            parts = list(rec.events())
        ref_t_ok = True
        for col, want in zip("xytp", (x, y, t, p), strict=True):
            mine = np.concatenate([getattr(c, col) for c in parts]).astype(np.int64)
            theirs = got[col].astype(np.int64)
            if not np.array_equal(mine, np.asarray(want, np.int64)):
                msg = f"{name}: nrtool's {col} differs from the encoded events"
                raise RuntimeError(msg)
            if col == "t":
                ref_t_ok = bool(np.array_equal(mine, theirs))
            elif not np.array_equal(mine, theirs):
                msg = f"{name}: nrtool and expelliarmus disagree on {col}"
                raise RuntimeError(msg)
        del parts, got
        # interleave the repeats: on a shared machine both see the same load
        t_a, t_b, n1, n2 = [], [], 0, 0
        for _ in range(repeats):
            ta, n1 = _median_time(ours, 1)
            tb, n2 = _median_time(ref_len, 1)
            t_a.append(ta)
            t_b.append(tb)
        if n1 != n2:  # pragma: no cover - a reader disagreement is a bug worth shouting about
            msg = f"{name}: readers disagree: nrtool {n1}, expelliarmus {n2} events"
            raise RuntimeError(msg)
        rows.append(
            _row(
                name,
                n1,
                statistics.median(t_a),
                "expelliarmus Wizard.read (structured array)",
                statistics.median(t_b),
                "ratio >= 1",
                repeats=repeats,
                timed="file path to x, y, t, p arrays, both; page cache warm",
                reference_t_matches=ref_t_ok,
            )
        )
    return rows


# ------------------------------------------------------------------ memory
def _bench_memory(tmp: Path, n: int) -> dict[str, Any]:
    from nrtool.io.aedat import Aedat4Recording, Aedat4Writer

    path = tmp / "memory.aedat4"
    chunk = 100_000
    with Aedat4Writer(path, _SENSOR) as w:
        for a in range(0, n, 500_000):
            part = _events(min(500_000, n - a), seed=a)
            # shift each block behind the previous one (3 µs per event at most)
            w.write_events(EventArray(part.x, part.y, part.t + 3 * a, part.p, _SENSOR))
    size = path.stat().st_size
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    t = time.perf_counter()
    with Aedat4Recording(path) as rec:
        total = sum(len(c) for c in rec.events(chunk_size=chunk))
    dt = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    return {
        "bench": "memory (aedat4 stream)",
        "events": total,
        "nrtool_s": round(dt, 4),
        "file_MB": round(size / 1e6, 1),
        "decoded_MB": round(total * 13 / 1e6, 1),
        "chunk_events": chunk,
        "peak_traced_MB": round(peak / 1e6, 1),
        "ratio": round(total * 13 / max(peak, 1), 1),
        "goal": "peak bounded by the chunk, not the file",
    }


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Run the ingest benchmarks; one row per configuration (see the module docstring)."""
    n = 200_000 if quick else 2_000_000
    repeats = 3 if quick else 5
    tmp = Path(tempfile.mkdtemp(prefix="nrtool-bench-ingest-"))
    try:
        rows = [_bench_aedat4(tmp, n, repeats)]
        rows += _bench_bags(tmp, n, repeats)
        rows += _bench_hdf5(tmp, n if quick else 5 * n, repeats)
        rows += _bench_prophesee(tmp, n, repeats if quick else 3 * repeats)
        rows.append(_bench_memory(tmp, 1_000_000 if quick else 10_000_000))
        return rows
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
